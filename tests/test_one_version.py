"""A dataset is one immutable, checksummed version: readers and exports pinned to it, nothing of a user's
deleted. Each test is named after a failure it prevents (issue 36's items); the barriers are files
(tests/paused.py), never sleeps. The pure tier: the dataset is tests/fake_worker.py's build."""

import json
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import numpy as np
import pytest

from front_render.cli import main
from front_render.consume import coco_stream
from front_render.consume.dataset import FrontPanoptic3D, iter_split
from front_render.core import outputs
from front_render.core.atomic import write_json
from front_render.core.errors import InputError
from front_render.core.lock import OutLock
from front_render.core.paths import SPLITS, Layout
from front_render.core.raw_contract import file_record

PY = sys.executable
CLI = [str(Path(PY).parent / "front-render")]
PAUSED = [PY, str(Path(__file__).parent / "paused.py")]
OTHER_SET = ["--min-visible-px", "40"]  # other iscrowd values: another annotation set of the same renders


def _copy(ds: Layout, dst: Path) -> Path:
    shutil.copytree(ds.root, dst, symlinks=True)
    return dst


def _wait_for(cond, what: str, proc=None, limit_s: float = 600.0) -> None:
    """A barrier on a file or process condition (the limit only ends a hung test)."""
    t0 = time.monotonic()
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process ended (rc {proc.returncode}) before {what}: {proc.stderr.read()[-2000:]}")
        assert time.monotonic() - t0 < limit_s, f"gave up waiting for {what}"
        time.sleep(0.01)


def _paused(spec: str, nth: int, tmp: Path, *command: str) -> tuple[subprocess.Popen, Path, Path]:
    paused, resume = tmp / f"paused-{spec.replace(':', '.')}", tmp / f"resume-{spec.replace(':', '.')}"
    p = subprocess.Popen([*PAUSED, spec, str(nth), str(paused), str(resume), *command], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    _wait_for(paused.exists, f"{spec} call {nth}", p)
    return p, paused, resume


def _iscrowd(out: Path, kind: str = "instances", splits: tuple[str, ...] = SPLITS) -> dict[int, int]:
    ds = Layout.pinned(out)
    return {a["id"]: a["iscrowd"] for sp in splits for a in ds.load(kind, sp)["annotations"]}


def _version(out: Path) -> str:
    return os.readlink(out / ".published" / "current")


@pytest.fixture
def ds(fake_built, tmp_path) -> Path:
    out = _copy(fake_built, tmp_path / "ds")
    assert main(["post", str(out), *OTHER_SET]) == 0
    assert main(["post", str(out)]) == 0  # two versions made: the copy's own, the first one current
    return out


# 1. readers never mix two sets

def test_a_reader_paused_between_its_files_while_post_publishes_reads_one_version(ds, tmp_path, monkeypatch):
    old = _iscrowd(ds, splits=("train",))
    (ds / "annotations" / "mine.json").write_text("{}")
    opened = []
    items = coco_stream.items

    def slow_items(path, key):  # the amodal file opens only after a post published another set
        if path.name.startswith("amodal") and not opened:
            opened.append(path)
            assert subprocess.run([*CLI, "post", str(ds), *OTHER_SET], capture_output=True).returncode == 0
        return items(path, key)

    monkeypatch.setattr(coco_stream, "items", slow_items)
    things = checked = 0
    for rec in iter_split(ds, "train"):
        for inst in rec.instances:
            things += 1
            checked += inst.iscrowd == old[inst.id]
    assert opened and things == checked == len(old)
    assert _iscrowd(ds, splits=("train",)) != old  # the post did publish another set beside the reader
    assert (ds / "annotations" / "mine.json").read_text() == "{}"  # a user's file moved on to it, read or not
    assert len(list((ds / ".published").glob("v-*"))) == 2  # the reader's version stayed while it read ...
    assert main(["post", str(ds), *OTHER_SET]) == 0
    assert len(list((ds / ".published").glob("v-*"))) == 1  # ... and went with the next post
    assert main(["validate", str(ds)]) == 0


# 2. exports describe the set they name; two at once never leave a half manifest

def _started(cmd: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(log, "w"), text=True)


def _webdataset_matches(out: Path) -> bool:
    """The shards (where a post has not dropped them) hold exactly what the version their manifest names says."""
    if not (out / "webdataset" / "manifest.json").exists():
        return True
    manifest = json.loads((out / "webdataset" / "manifest.json").read_text())
    assert manifest["version"] == _version(out)
    want = _iscrowd(out)
    tars = [f for f in manifest["files"] if f.endswith(".tar")]
    assert sorted(tars) == sorted(p.name for p in (out / "webdataset").glob("*.tar"))  # no half manifest
    for t in tars:
        with tarfile.open(out / "webdataset" / t) as tar:
            for m in (m for m in tar.getmembers() if m.name.endswith(".json")):
                for inst in json.loads(tar.extractfile(m).read())["instances"]:
                    assert inst["iscrowd"] == want[inst["id"]]
    return True


def test_a_post_and_a_second_export_started_during_an_export_wait_and_no_export_describes_another_set(ds, tmp_path):
    before = _iscrowd(ds)
    export, _, resume = _paused("front_render.export.webdataset_export:_sample", 2, tmp_path, "export", "--format",
                                "webdataset", str(ds), "--samples-per-shard", "2")
    post = _started([*CLI, "post", str(ds), *OTHER_SET], tmp_path / "post.err")
    second = _started([*CLI, "export", "--format", "webdataset", str(ds)], tmp_path / "second.err")
    for name, p in (("post", post), ("second", second)):  # both wait on the paused export (a file barrier)
        _wait_for(lambda name=name: "waiting for the export that holds it" in (tmp_path / f"{name}.err").read_text(),
                  f"the {name} to wait", p)
    assert _iscrowd(ds) == before  # nothing published while the export reads
    resume.touch()
    assert export.wait() == 0 and post.wait() == 0 and second.wait() == 0, (tmp_path / "second.err").read_text()
    assert _iscrowd(ds) != before  # the post published the other set after the first export
    assert _webdataset_matches(ds)


def test_an_export_started_while_post_publishes_waits_and_reads_the_new_set(ds, tmp_path):
    post, _, resume = _paused("front_render.post.merge:publish", 1, tmp_path, "post", str(ds), *OTHER_SET)
    export = subprocess.Popen([*CLI, "export", "--format", "cocoa", str(ds)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: export.poll() is not None or (ds / ".front-render.lock").exists(), "the export to start")
    resume.touch()
    assert post.wait() == 0 and export.wait() == 0
    cocoa = json.loads((Layout.pinned(ds).annotations("cocoa", "train")).read_text())
    new = _iscrowd(ds, "amodal")
    assert cocoa["annotations"] and all(r["instance_id"] in new for a in cocoa["annotations"] for r in a["regions"])
    assert (ds / ".published" / _version(ds) / "annotations" / "cocoa_train.json").is_file()


# 3. a version covers the pixels users read

def _rerender(out: Path, house: str) -> None:
    """What `build --rerender-changed` leaves after a texture edit: other beauty pixels, certified by DONE."""
    import OpenEXR

    raw = Layout(out).raw(house)
    done = json.loads(raw.done.read_text())
    for name in [n for n in done["files"] if n.startswith("beauty_")]:
        with OpenEXR.File(str(raw.root / name), separate_channels=True) as f:
            header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
            chans = {k: c.pixels.copy() for k, c in f.channels().items()}
        for k, c in chans.items():
            if ".Combined." in k and not k.endswith(".A"):
                c[:, : c.shape[1] // 2] *= 0.25  # darker on the left: no exposure undoes it
        with OpenEXR.File(header, chans) as f:
            f.write(str(raw.root / name))
        done["files"][name] = file_record(raw.root / name)
    write_json(raw.done, done)


def test_new_pixels_are_a_new_version_and_the_old_export_is_not_presented_as_current(ds):
    assert main(["export", "--format", "webdataset", str(ds)]) == 0
    before, jpg = _version(ds), sorted((ds / "images" / "test").glob("*.jpg"))[0]
    old_pixels = jpg.read_bytes()
    house = json.loads((ds / "splits.json").read_text())["test"][0]
    _rerender(ds, house)
    assert main(["post", str(ds)]) == 0
    assert jpg.read_bytes() != old_pixels and _version(ds) != before  # annotations equal, pixels not
    assert not list((ds / "webdataset").glob("*.tar")), "the old pixels' shards survived"
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["views"][str(jpg.relative_to(ds))] == file_record(jpg)
    assert main(["validate", str(ds)]) == 0


# 4. a damaged published set is never kept; validate sees hand edits

@pytest.mark.parametrize("field", ["z_center", "scale", "depth_extent", "truncated"])
def test_a_hand_edited_annotation_is_a_finding_and_the_next_post_rebuilds_it(ds, field, capsys):
    p = Layout.pinned(ds).annotations("instances", "train")
    good = p.read_bytes()
    doc = json.loads(good)
    a = doc["annotations"][0]
    if field == "scale":
        a["scale"] = [s * 1.1 for s in a["scale"]]
    elif field != "truncated":
        a[field] += 0.5
    text = json.dumps(doc)
    p.write_text(text[:len(text) // 2] if field == "truncated" else text)
    assert main(["validate", str(ds)]) == 1
    out = capsys.readouterr().out
    assert "instances_train.json: differs from manifest.json" in out
    if field != "truncated":  # the manifest rewritten to match: the shard still says what post derived
        m = json.loads((ds / "manifest.json").read_text())
        m["set"]["annotations/instances_train.json"] = file_record(p)
        (ds / "manifest.json").write_text(json.dumps(m))
        assert main(["validate", str(ds)]) == 1
        assert f"{field} differ from what post derived" in capsys.readouterr().out
    assert main(["post", str(ds)]) == 0
    assert p.read_bytes() == good
    assert main(["validate", str(ds)]) == 0


# 5. same-size damage to a per-view file is found and healed

def test_one_flipped_byte_in_a_jpeg_fails_validate_and_a_plain_rerun_heals_it(ds, capsys):
    jpg = sorted((ds / "images" / "train").glob("*.jpg"))[1]
    good = bytearray(jpg.read_bytes())
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 0x01
    jpg.write_bytes(bad)
    assert main(["validate", str(ds)]) == 1
    assert f"{jpg.name}: differs from manifest.json (same size, other content)" in capsys.readouterr().out
    assert main(["post", str(ds)]) == 0
    assert jpg.read_bytes() == good
    assert main(["validate", str(ds)]) == 0


# 6. post deletes only its own files

def test_a_post_publishing_another_set_keeps_every_file_a_user_put_in_the_dataset(ds, tmp_path):
    assert main(["report", str(ds)]) == 0
    assert main(["export", "--format", "cocoa", str(ds)]) == 0
    assert main(["export-3d", str(ds), "--all"]) == 0
    mine = {"report/my_notes.txt": "n", "export3d/keep.txt": "k", "annotations/my_predictions_test.json": "[]",
            ".published/README.txt": "r", "images/train/notes.txt": "i"}
    for rel, text in mine.items():
        (ds / rel).write_text(text)
    reader = FrontPanoptic3D(ds, "test")  # holds the old version: its own files stay, the user's move on
    assert main(["post", str(ds), *OTHER_SET]) == 0
    for rel, text in mine.items():
        assert (ds / rel).read_text() == text, rel
    assert reader[0].read("panoptic") is not None and len(list((ds / ".published").glob("v-*"))) == 2
    del reader
    assert not list((ds / "export3d").rglob("*.glb")) and not (ds / "report" / "index.html").exists()
    assert not (ds / "annotations" / "cocoa_train.json").exists()  # the old set's export went with it
    assert main(["export-3d", str(ds), "--all"]) == 0  # its folder again, the user's file still there
    assert (ds / "export3d" / "keep.txt").read_text() == "k" and list((ds / "export3d").rglob("*.glb"))


def test_a_copy_that_resolved_the_links_keeps_the_users_files_on_its_next_post(ds, tmp_path):
    copy = tmp_path / "copy"
    assert subprocess.run(["cp", "-rL", str(ds), str(copy)]).returncode == 0
    assert not (copy / "annotations").is_symlink()
    (copy / "annotations" / "my_eval_results.json").write_text('{"ap": 1}')
    assert main(["validate", str(copy)]) == 0  # an unversioned copy reads its real folders
    assert main(["post", str(copy), *OTHER_SET]) == 0
    assert (copy / "annotations").is_symlink()
    assert (copy / "annotations" / "my_eval_results.json").read_text() == '{"ap": 1}'
    assert not list((copy / ".published").glob("*old-*"))
    assert main(["validate", str(copy)]) == 0


# 7. kill -9 at any instant of post

@pytest.fixture
def with_amodal(ds) -> Path:
    assert main(["post", str(ds), "--amodal-depth"]) == 0
    return ds


@pytest.mark.parametrize("instant", ["front_render.post.convert:_shard_ok:2", "front_render.post.merge:publish:1",
                                     "front_render.post.publish:_link:2", "front_render.post.publish:_retire:1",
                                     "front_render.core.paths:Layout.sweep_view_files:1"])
def test_kill_9_of_a_post_that_drops_an_output_leaves_a_whole_version_and_the_next_post_heals(with_amodal, tmp_path,
                                                                                              instant):
    out = with_amodal
    spec, nth = instant.rsplit(":", 1)
    p, _, _ = _paused(spec, int(nth), tmp_path, "post", str(out), "--post-workers", "1")
    (out / "images" / "train" / ".t_0.x.jpg.tmp").write_bytes(b"half")  # what a writer killed mid-file leaves
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert main(["validate", str(out)]) == 0, f"killed at {instant}: the published version is not whole"
    for rec in iter_split(out, "train"):  # the reader reads whatever version is published, whole
        for kind in [k for k in rec.files if outputs.BY_KIND[k].decoder]:
            rec.read(kind)
    assert main(["post", str(out), "--post-workers", "1"]) == 0
    assert not (out / "images" / "train" / ".t_0.x.jpg.tmp").exists()
    assert not list((out / "amodal_depth").rglob("*.npz")) and main(["validate", str(out)]) == 0


# 8. bounded readers; a missing link or file is one line

def _deep(out: Path) -> None:
    p = Layout.pinned(out).annotations("instances", "train")
    p.write_text(p.read_text().replace('"images": [', '"images": [' + "[" * 200_000 + "]" * 200_000 + ", ", 1))


def _limited(cmd: list[str]) -> subprocess.CompletedProcess:
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))

    return subprocess.run(cmd, capture_output=True, text=True, preexec_fn=limit)


def test_json_nested_200000_deep_is_one_line_in_a_bounded_memory(ds):
    _deep(ds)
    code = f"from front_render.consume.dataset import FrontPanoptic3D; FrontPanoptic3D({str(ds)!r})"
    for cmd in ([*CLI, "stats", str(ds)], [*CLI, "export", "--format", "webdataset", str(ds)],
                [PY, "-c", code]):
        r = _limited(cmd)
        assert r.returncode != 0 and "MemoryError" not in r.stderr, cmd
        assert "nested deeper than 64 levels" in r.stderr and "instances_train.json" in r.stderr, cmd


def test_a_manifest_nested_200000_deep_is_one_line_for_readers_and_a_finding_for_validate(ds, capsys):
    m = ds / "manifest.json"
    m.write_text(m.read_text().replace('"views":{', '"views":{"x":' + "[" * 200_000 + "]" * 200_000 + ",", 1))
    r = _limited([*CLI, "stats", str(ds)])
    assert r.returncode == 2 and "manifest.json: $: nested deeper than 64 levels" in r.stderr
    assert main(["validate", str(ds)]) == 1
    assert "manifest.json: unreadable" in capsys.readouterr().out


def test_a_removed_annotations_link_still_reads_the_published_set_and_a_missing_file_is_one_line(ds, capsys):
    assert main(["stats", str(ds), "--json"]) == 0
    full = capsys.readouterr().out
    (ds / "annotations").unlink()
    assert main(["stats", str(ds), "--json"]) == 0
    assert capsys.readouterr().out == full and json.loads(full)["test"]["images"] > 0
    assert main(["export", "--format", "webdataset", str(ds)]) == 0
    (Layout.pinned(ds).annotations("instances", "test")).unlink()
    for cmd in (["stats", str(ds)], ["report", str(ds)], ["export", "--format", "webdataset", str(ds)]):
        r = subprocess.run([*CLI, *cmd], capture_output=True, text=True)
        assert r.returncode == 2 and "instances_test.json: $: file not found" in r.stderr, cmd


# 9. damaged optional outputs are one line naming the file

@pytest.fixture
def optional(ds) -> Path:
    assert main(["post", str(ds), "--amodal-depth", "--volume", "--volume-size", "16"]) == 0
    return ds


def _damage_npz(p: Path, how: str) -> None:
    if how == "truncated":
        p.write_bytes(p.read_bytes()[:100])
        return
    with np.load(p) as z:
        arrays = dict(z)
    if how == "nan":
        key = "values" if "values" in arrays else "unit"
        arrays[key] = np.full_like(arrays[key], np.nan, dtype=np.float32 if key == "values" else np.float64)
    elif how == "negative":
        arrays["values"] = -np.abs(arrays["values"]) - 1
    elif how == "huge":
        key = "size"
        arrays[key] = np.array([1 << 20, 1 << 20]) if arrays[key].ndim else np.int64(4 * int(arrays[key]))
    with open(p, "wb") as f:
        np.savez(f, **arrays)


@pytest.mark.parametrize(("kind", "how"), [("amodal_depth", "truncated"), ("amodal_depth", "nan"),
                                           ("amodal_depth", "negative"), ("amodal_depth", "huge"),
                                           ("volume", "truncated"), ("volume", "nan"), ("volume", "huge")])
def test_a_damaged_optional_output_is_one_line_naming_the_file_in_every_reader(optional, kind, how, capsys):
    rec = next(r for r in iter_split(optional, "train") if r.instances)
    p = optional / kind / "train" / f"{rec.house_uid}_{rec.view_index}.npz"
    _damage_npz(p, how)
    with pytest.raises(InputError, match=str(p)):
        rec.read(kind) if kind == "amodal_depth" else rec.volume()
    fields = ("image", kind)
    view = FrontPanoptic3D(optional, "train", fields=fields).torch()
    index = next(i for i in range(len(view)) if view.base[i].id == rec.id)
    with pytest.raises(InputError, match=str(p)):
        view[index]
    r = subprocess.run([*CLI, "export", "--format", "webdataset", str(optional)], capture_output=True, text=True)
    if kind == "amodal_depth":  # a WebDataset sample carries the amodal depth (the volume it does not)
        assert r.returncode == 2 and str(p) in r.stderr and "Traceback" not in r.stderr
        assert not list((optional / "webdataset").glob("*.tar")), "a refused export left shards"
    assert main(["validate", str(optional)]) == 1
    assert str(p) in capsys.readouterr().out


# 10. evaluate refuses poisoned meshes and absurd counts in one line

@pytest.mark.parametrize("mesh", ["nan", "1e300", "no faces", "nul"])
def test_evaluate_refuses_a_poisoned_predicted_mesh_in_one_line(ds, tmp_path, mesh, caplog):
    d = Layout.pinned(ds)
    future = d.future_root()
    preds = [{"image_id": a["image_id"], "category_id": a["category_id"], "score": 0.9, "bbox": a["bbox"],
              "segmentation": a["segmentation"], "object_to_camera": a["object_to_camera"], "model": a["model"]}
             for a in d.load("instances", "test")["annotations"]]
    obj = tmp_path / "m.obj"
    src = (future / preds[0]["model"]).read_text()
    obj.write_text({"nan": src.replace("v ", "v nan 0 0\nv ", 1), "1e300": src.replace("v ", "v 1e300 0 0\nv ", 1),
                    "no faces": "\n".join(x for x in src.splitlines() if not x.startswith("f ")), "nul": src}[mesh])
    preds[0]["model"] = str(obj) + ("\0x" if mesh == "nul" else "")
    f = tmp_path / "p.json"
    f.write_text(json.dumps(preds))
    assert main(["evaluate", str(ds), str(f), "--models", str(tmp_path)]) == 2
    assert "$[0].model" in caplog.text and str(f) in caplog.text


def test_an_absurd_count_is_a_usage_error_not_a_traceback(ds):
    r = subprocess.run([*CLI, "export", "--format", "webdataset", str(ds), "--samples-per-shard", "100000000000000000000"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "must be between 1 and" in r.stderr and "Traceback" not in r.stderr


# the soak: readers, two exports and a post looping beside each other

def test_soak_readers_two_exports_and_posts_for_60_s_every_record_from_one_version(ds, tmp_path):
    sets = {}
    for args in ([], OTHER_SET):
        assert main(["post", str(ds), *args]) == 0
        sets[_version(ds)] = {sp: _iscrowd(ds, splits=(sp,)) for sp in SPLITS}
    assert len(sets) == 2 and len({json.dumps(s, sort_keys=True) for s in sets.values()}) == 2
    reader = tmp_path / "reader.py"
    reader.write_text(_SOAK)
    t0, procs, counts = time.monotonic(), [], {"reads": 0, "checks": 0, "exports": 0, "posts": 0, "posts_refused": 0}
    flip = 0
    while time.monotonic() - t0 < 60 or not all(counts[k] for k in ("reads", "exports", "posts")):
        assert time.monotonic() - t0 < 600, counts
        if len([p for p in procs if p[0] == "reader" and p[1].poll() is None]) < 2:
            procs.append(("reader", subprocess.Popen([PY, str(reader), str(ds)], stdout=subprocess.PIPE,
                                                     stderr=subprocess.PIPE, text=True)))
        for fmt in ("webdataset", "cocoa"):
            if not [p for p in procs if p[0] == fmt and p[1].poll() is None]:
                procs.append((fmt, subprocess.Popen([*CLI, "export", "--format", fmt, str(ds)],
                                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
        if not [p for p in procs if p[0] == "post" and p[1].poll() is None]:
            flip ^= 1
            procs.append(("post", subprocess.Popen([*CLI, "post", str(ds), *(OTHER_SET if flip else [])],
                                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
        for entry in [p for p in procs if p[1].poll() is not None]:
            procs.remove(entry)
            _soak_result(ds, sets, *entry, counts)
        time.sleep(0.05)
    for entry in procs:
        entry[1].wait()
        _soak_result(ds, sets, *entry, counts)
    print(f"soak: {counts}")  # the note's figures (pytest -s)
    assert counts["checks"] > 0 and counts["posts"] >= 1 and counts["exports"] >= 2, counts
    assert main(["validate", str(ds)]) == 0


_SOAK = """
import json, sys
from front_render.consume.dataset import iter_split

for split in ("train", "test"):  # each split one pass of the reader: one pinned version
    for rec in iter_split(sys.argv[1], split):
        by_ann = {s["instance_id"]: s["iscrowd"] for s in rec.segments if "instance_id" in s}
        for inst in rec.instances:
            print(json.dumps([split, inst.id, inst.iscrowd, by_ann.get(inst.id)]))
"""


def _soak_result(out: Path, sets: dict, what: str, p: subprocess.Popen, counts: dict) -> None:
    stdout, stderr = p.communicate()
    if what == "post":
        if p.returncode == 2 and "another front-render is writing this OUT" in stderr:
            counts["posts_refused"] += 1  # an export held OUT: a one-line refusal, never a mix
            return
        assert p.returncode == 0, stderr[-2000:]
        counts["posts"] += 1
        return
    assert p.returncode == 0, f"{what}: {stderr[-2000:]}"
    if what == "reader":
        rows = [json.loads(line) for line in stdout.splitlines()]
        assert all(r[2] == r[3] for r in rows), "instances and panoptic iscrowd from two sets"
        for sp in SPLITS:
            things = {r[1]: r[2] for r in rows if r[0] == sp}
            assert any(things == s[sp] for s in sets.values()), f"a reader's {sp} records came from two versions"
        counts["reads"] += 1
        counts["checks"] += 2 * len(rows)
        return
    counts["exports"] += 1
    if what == "webdataset":
        with OutLock(out, export=True):  # no post drops the shards while they are checked
            if not (out / "webdataset" / "manifest.json").exists():
                return  # a post published another set after it: its shards went with the old version
            manifest = json.loads((out / "webdataset" / "manifest.json").read_text())
            want = {k: v for s in sets[manifest["version"]].values() for k, v in s.items()}
            for t in [f for f in manifest["files"] if f.endswith(".tar")]:
                with tarfile.open(out / "webdataset" / t) as tar:
                    for m in tar.getmembers():
                        if m.name.endswith(".json"):
                            for inst in json.loads(tar.extractfile(m).read())["instances"]:
                                assert inst["iscrowd"] == want[inst["id"]], "an export mixes two versions"
                                counts["checks"] += 1
