"""Never silently wrong, part 3: a deleted lock, a full disk, kept mtimes, a symlinked lock, empty splits,
post workers that outlive post, predictions and inputs that poison a run, readers of a damaged dataset.
Each test is named after the failure it prevents; renders are real Cycles at 32x24, 1 spp.
"""

import contextlib
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from front_render.cli import main
from front_render.core import masks
from front_render.core.errors import InputError
from front_render.core.fingerprint import file_digest
from front_render.core.lock import LOCK_NAME, LockedError, LockLostError, OutLock, ensure_held
from front_render.core.paths import Layout
from front_render.core.raw_contract import file_record
from front_render.load.house_inputs import InputDigests

from . import scenes
from .test_week_long_run import SMALL, _args, _two_houses

CLI = [str(Path(sys.executable).parent / "front-render")]


def _wait_for(cond, what: str, proc=None, limit_s: float = 600.0):
    """A barrier on a file-system or process condition (the limit only ends a hung test)."""
    t0 = time.monotonic()
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process ended (rc {proc.returncode}) before {what}")
        if time.monotonic() - t0 > limit_s:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.01)


def _copy(ds: Layout, dst: Path) -> Path:
    shutil.copytree(ds.root, dst, symlinks=True)
    return dst


# 1, 5. the lock cannot be lost silently, and is never written through a symlink

def test_a_removed_or_replaced_lock_file_stops_its_writer(tmp_path):
    out = tmp_path / "out"
    with OutLock(out):
        ensure_held(out)
        (out / LOCK_NAME).unlink()
        with pytest.raises(LockLostError, match="removed or replaced"):
            ensure_held(out)
        (out / LOCK_NAME).write_text("{}")  # a second writer's lock at the same path
        with pytest.raises(LockLostError):
            ensure_held(out)
    ensure_held(out)  # not held by this process: nothing to check


def test_a_symlinked_lock_file_is_refused_and_its_target_untouched(tmp_path, caplog):
    out = tmp_path / "out"
    (out / "raw").mkdir(parents=True)
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    (out / LOCK_NAME).symlink_to(precious)
    with pytest.raises(LockedError, match="symbolic link"):
        OutLock(out).acquire()
    assert main(["post", str(out)]) == 2 and "symbolic link" in caplog.text
    assert precious.read_text() == "keep me"


@pytest.mark.render
def test_a_deleted_lock_stops_the_first_build_before_it_certifies_more_and_the_next_build_is_whole(tmp_path):
    front, future, cams = _two_houses(tmp_path / "in")
    out = tmp_path / "out"
    p = subprocess.Popen(CLI + _args("build", front, future, cams, out, "--workers", "1"), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    _wait_for(lambda: any(f.stat().st_size for f in (out / "raw").glob("*/blender.log")), "Blender at work", p)
    os.kill(p.pid, signal.SIGSTOP)  # the build stands still (its Blender renders on) while the lock goes
    _wait_for(lambda: _state(p.pid) == "T", "the build to stop", p)
    (out / LOCK_NAME).unlink()
    os.kill(p.pid, signal.SIGCONT)
    _, err = p.communicate(timeout=600)
    assert p.returncode == 2, err
    assert "removed or replaced" in err and "Traceback" not in err
    assert not (out / "annotations").exists()  # it published nothing
    assert len(list((out / "raw").glob("*/DONE"))) <= 1  # at most the house it had already finished
    assert not list((out / "raw").glob("*/inputs*"))
    assert main(_args("build", front, future, cams, out)) == 0
    assert main(["validate", str(out)]) == 0
    ds = Layout(out)
    assert {im["house_uid"] for sp in ("train", "test") for im in ds.load("instances", sp)["images"]} == {
        "box-b", "box-house"}


# 2. DONE certifies only what decodes; a house post cannot read is rendered again

@pytest.mark.render
def test_a_render_cut_short_by_a_full_disk_gets_no_done_and_the_next_run_renders_it(tmp_path, monkeypatch, caplog):
    from front_render.render import render as render_mod

    front, future, cams = scenes.box_house(tmp_path / "in")
    out = tmp_path / "out"
    real = render_mod.certify

    def disk_full(raw, root):  # what the worker saw: a short write it recorded as written
        beauty = raw.beauty(0)
        beauty.write_bytes(beauty.read_bytes()[:4096])
        rec = json.loads(raw.rendered.read_text())
        rec["files"][beauty.name] = file_record(beauty)
        raw.rendered.write_text(json.dumps(rec))
        return real(raw, root)

    monkeypatch.setattr(render_mod, "certify", disk_full)
    assert main(_args("build", front, future, cams, out)) == 1
    assert "does not decode" in caplog.text
    raw = Layout(out).raw("box-house")
    assert not raw.done.exists() and raw.verify() == "not rendered"
    monkeypatch.setattr(render_mod, "certify", real)
    assert main(_args("build", front, future, cams, out)) == 0  # no option needed
    assert raw.verify() is None and main(["validate", str(out)]) == 0


@pytest.mark.render
def test_a_certified_house_post_cannot_read_is_rendered_again_by_retry_failed(tmp_path, capsys):
    from front_render.core.exrio import write_depth

    front, future, cams = scenes.box_house(tmp_path / "in")
    out = tmp_path / "out"
    assert main(_args("render", front, future, cams, out)) == 0
    raw = Layout(out).raw("box-house")
    write_depth(raw.beauty(0), np.zeros((24, 32), np.float32))  # decodes, but has no Combined pass
    done = json.loads(raw.done.read_text())
    done["files"][raw.beauty(0).name] = file_record(raw.beauty(0))  # an older run's DONE certified it
    raw.done.write_text(json.dumps(done))
    assert main(["post", str(out)]) == 1
    capsys.readouterr()
    assert main(_args("build", front, future, cams, out)) == 1  # still unreadable, and it says what to do
    assert "--retry-failed" in capsys.readouterr().out
    assert main(_args("build", front, future, cams, out, "--retry-failed")) == 0
    assert main(["validate", str(out)]) == 0


# 3. digests are not fooled by kept mtimes

def test_an_input_edited_in_place_with_size_and_mtime_kept_is_hashed_again(tmp_path):
    f = tmp_path / "texture.png"
    f.write_bytes(b"A" * 1000)
    cache = tmp_path / "digests.json"
    d = InputDigests(cache)
    before = d.file(f)
    d.save()
    st = f.stat()
    f.write_bytes(b"B" * 1000)  # same size
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))  # what cp -p / touch -r / tar -x do
    assert f.stat().st_mtime_ns == st.st_mtime_ns and f.stat().st_size == st.st_size
    again = InputDigests(cache)
    assert again.file(f) == file_digest(f) != before
    assert again.hashed_bytes == 1000
    untouched = InputDigests(cache)
    untouched.save()
    assert InputDigests(cache).file(f) == file_digest(f)


# 4. publication is all or nothing

def _published(out: Path) -> dict[str, bytes]:
    names = [p for p in (out / "annotations").glob("*.json")] + [out / "splits.json", out / "dataset_info.json"]
    return {p.name: p.read_bytes() for p in names}


def test_a_full_disk_while_post_publishes_leaves_the_old_set_or_the_new_one_never_a_mix(fake_built, tmp_path,
                                                                                      monkeypatch):
    from front_render.core import atomic
    from front_render.post import merge

    out = _copy(fake_built, tmp_path / "ds")
    assert main(["post", str(out), "--post-workers", "1"]) == 0  # the copy's own set, published once
    old = _published(out)
    new_args = ["post", str(out), "--post-workers", "1", "--min-visible-px", "40"]  # other iscrowd: another set
    k, calls = 0, []
    while True:
        calls.clear()

        def filling(path, k=k):
            calls.append(Path(path))
            if len(calls) == k + 1:
                raise OSError(errno.ENOSPC, "No space left on device", str(path))

        def full_json(path, data, indent=None):
            filling(path)
            return atomic.write_json(path, data, indent)

        @contextlib.contextmanager
        def full_stream(path):  # the annotation files, streamed
            filling(path)
            with atomic.atomic_path(path) as tmp:
                yield tmp

        monkeypatch.setattr(merge, "write_json", full_json)
        monkeypatch.setattr(merge, "atomic_path", full_stream)
        rc = main(new_args)
        if len(calls) <= k:  # every file of the set was written: the disk did not fill this time
            break
        assert rc == 3
        assert _published(out) == old, f"a full disk at file {k + 1} ({calls[-1].name}) left a mixed set"
        k += 1
    assert rc == 0 and k >= 9  # 3 kinds x 2 splits, panoptic_categories, splits, dataset_info
    assert _published(out) != old
    assert [p.name for p in (out / ".published").iterdir() if p.name != "current"] == [
        os.readlink(out / ".published" / "current")]
    assert main(["validate", str(out)]) == 0


# 6. an empty split is a failure unless asked for; validate fails a dataset with no image

@pytest.mark.render
def test_a_split_whose_houses_give_no_image_fails_unless_allowed(tmp_path, capsys):
    front, future, cams = _two_houses(tmp_path / "in")
    house = json.loads((front / "box-b.json").read_text())
    house["furniture"] = []  # its camera sees walls only: every view dropped
    (front / "box-b.json").write_text(json.dumps(house))
    out = tmp_path / "out"
    assert main(_args("build", front, future, cams, out, "--train-houses", "1", "--test-houses", "1")) == 1
    assert "split train has no image" in capsys.readouterr().out
    assert main(["post", str(out), "--train-houses", "1", "--test-houses", "1", "--allow-empty-split"]) == 0
    assert main(["validate", str(out)]) == 0


def test_validate_fails_a_dataset_without_images_and_a_flipped_panoptic_iscrowd(fake_built, tmp_path, capsys):
    out = _copy(fake_built, tmp_path / "ds")
    pan_path = Layout(out).annotations("panoptic", "test")
    pan = json.loads(pan_path.read_text())
    seg = next(s for e in pan["annotations"] for s in e["segments_info"] if "instance_id" in s)
    seg["iscrowd"] = 1 - seg["iscrowd"]
    pan_path.write_text(json.dumps(pan))
    assert main(["validate", str(out)]) == 1
    assert "panoptic segment iscrowd" in capsys.readouterr().out
    for sp in ("train", "test"):
        for kind in ("instances", "amodal", "panoptic"):
            p = Layout(out).annotations(kind, sp)
            p.write_text(json.dumps(json.loads(p.read_text()) | {"images": [], "annotations": []}))
    for d in ("images", "depth", "depth_mm", "layout_depth", "panoptic", "panoptic_stuff"):
        shutil.rmtree(out / d)
    assert main(["validate", str(out)]) == 1
    assert "the dataset has no image" in capsys.readouterr().out


# 7. post's workers die with post

def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                continue
    return out


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "X"


def _alive(pid: int) -> bool:
    return _state(pid) not in ("Z", "X")


def _tree(out: Path) -> dict[str, int]:
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}


def test_post_workers_die_with_a_killed_post_and_write_nothing_after(fake_built, tmp_path):
    out = _copy(fake_built, tmp_path / "ds")
    shutil.rmtree(out / "shards")  # every house is converted again: the workers have work
    for d in ("images", "depth", "panoptic"):
        shutil.rmtree(out / d)
    p = subprocess.Popen(CLI + ["post", str(out), "--post-workers", "2"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, start_new_session=True)
    _wait_for(lambda: len([c for c in _children(p.pid) if b"multiprocessing" in Path(f"/proc/{c}/cmdline")
                           .read_bytes() and b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]) >= 2
              and list((out / "images").rglob("*.jpg")), "two pool workers at work", p)
    workers = [c for c in _children(p.pid) if _alive(c)]
    for c in workers:
        os.kill(c, signal.SIGSTOP)  # frozen mid-house: without the death signal they would go on
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    after_kill = _tree(out)
    for c in workers:
        try:
            os.kill(c, signal.SIGCONT)
        except ProcessLookupError:
            pass
    _wait_for(lambda: not any(_alive(c) for c in workers), "the workers to end")
    assert _tree(out) == after_kill


# 8. evaluate trusts nothing in a predictions file

def _perfect(ds: Layout, split: str) -> list[dict]:
    return [{"image_id": a["image_id"], "category_id": a["category_id"], "score": 0.9, "bbox": a["bbox"],
             "segmentation": a["segmentation"], "object_to_camera": a["object_to_camera"], "model": a["model"]}
            for a in ds.load("instances", split)["annotations"]]


BAD_FIELDS = [
    ("score", "0.9"), ("score", None), ("image_id", [1]), ("bbox", [0, 0]), ("bbox", "0 0 1 1"),
    ("bbox", [float("nan"), 0, 1, 1]), ("category_id", "5"), ("segmentation", None),
    ("segmentation", {"size": [72, 96], "counts": 5}), ("segmentation", {"size": [1, 1], "counts": "0"}),
    ("segmentation", {"size": [72, 96], "counts": "zzzz!!"}), ("segmentation", {"size": [72, 96], "counts": "0a"}),
    ("object_to_camera", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), ("object_to_camera", [[float("nan")] * 4] * 4),
    ("model", 5), ("model", "/etc/passwd"), ("model", "/dev/zero"), ("model", "../../../etc/passwd"),
]


@pytest.mark.parametrize(("field", "value"), BAD_FIELDS, ids=[f"{f}={v!r}"[:40] for f, v in BAD_FIELDS])
def test_a_bad_prediction_field_is_one_error_naming_the_entry_and_field(fake_built, tmp_path, field, value,
                                                                         caplog):
    preds = _perfect(fake_built, "test")
    preds[1][field] = value
    f = tmp_path / "p.json"
    f.write_text(json.dumps(preds))
    assert main(["evaluate", str(fake_built.root), str(f)]) == 2
    assert f"$[1].{field}" in caplog.text and str(f) in caplog.text


def test_predicted_meshes_are_read_beside_the_predictions_or_under_models_only(fake_built, tmp_path, capsys):
    from front_render.evaluate.evaluate import evaluate

    preds = _perfect(fake_built, "test")
    future = fake_built.future_root()
    mine = tmp_path / "elsewhere"
    mine.mkdir()
    shutil.copy(future / preds[0]["model"], mine / "m.obj")
    preds[0]["model"] = str(mine / "m.obj")
    f = tmp_path / "preds" / "p.json"
    f.parent.mkdir()
    f.write_text(json.dumps(preds))
    assert main(["evaluate", str(fake_built.root), str(f)]) == 2
    assert main(["evaluate", str(fake_built.root), str(f), "--models", str(mine)]) == 0
    assert json.loads(capsys.readouterr().out)["mesh_ap50"] == 1.0
    assert evaluate(fake_built.root, preds, "test", models=mine)["mesh_ap50"] == 1.0


def test_a_predictions_file_nested_200000_deep_is_one_error(tmp_path, caplog):
    from front_render.evaluate.evaluate import load_predictions

    f = tmp_path / "p.json"
    f.write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(InputError, match="nested too deeply"):
        load_predictions(f)


def test_rle_validation_agrees_with_pycocotools_and_refuses_what_would_hang_it():
    from pycocotools import mask as mask_utils

    rng = np.random.default_rng(0)
    for _ in range(200):
        h, w = rng.integers(1, 50, 2)
        m = (rng.random((h, w)) < rng.random()).astype(np.uint8)
        counts = mask_utils.encode(np.asfortranarray(m))["counts"].decode()
        assert masks.rle_problem(counts, h, w) is None
        assert masks.rle_problem(counts, h, w + 1) is not None  # sums to another size
    for bad in ("zzzz!!", "0a", "o", "\x00", "1" * 20):
        assert masks.rle_problem(bad, 10, 10) is not None


# 9. readers of a damaged dataset end in one line naming the file and field

@pytest.mark.parametrize("damage", ["no annotations key", "no object_to_camera", "truncated"])
def test_readers_of_a_damaged_annotation_file_end_in_one_line(fake_built, tmp_path, damage, caplog):
    out = _copy(fake_built, tmp_path / "ds")
    preds = tmp_path / "p.json"
    preds.write_text(json.dumps(_perfect(fake_built, "test")))
    for kind in ("instances", "amodal"):
        p = Layout(out).annotations(kind, "test")
        doc = json.loads(p.read_text())
        if damage == "no annotations key":
            del doc["annotations"]
        elif damage == "no object_to_camera":
            del doc["annotations"][0]["object_to_camera"]
        text = json.dumps(doc)
        p.write_text(text[: len(text) // 2] if damage == "truncated" else text)
    field = {"no annotations key": "$.annotations", "no object_to_camera": "object_to_camera",
             "truncated": "malformed JSON"}[damage]
    for cmd in (["stats", str(out)], ["export", "--format", "meshrcnn", str(out)], ["export-3d", str(out), "--all"],
                ["evaluate", str(out), str(preds)]):
        caplog.clear()
        assert main(cmd) == 2, cmd
        assert field in caplog.text and ("instances_test.json" in caplog.text or "amodal_test.json" in caplog.text)


# 10. inputs fail alone

@pytest.mark.render
def test_junk_in_front_and_a_poisoned_model_cost_only_themselves(tmp_path, caplog, capsys):
    front, future, cams = _two_houses(tmp_path / "in")
    (front / "a-deep.json").write_text("[" * 100_000 + "]" * 100_000)  # a damaged house: fails alone
    (front / "dir.json").mkdir()
    (front / "empty.json").write_bytes(b"")
    (front / "dangling.json").symlink_to(tmp_path / "nowhere.json")
    obj = future / scenes.SOFA_JID / "raw_model.obj"
    obj.write_text(obj.read_text().replace("v  ", "v  1e300 0 0\nv  ", 1))
    out = tmp_path / "out"
    assert main(_args("build", front, future, cams, out)) == 1  # a-deep failed; the others are whole
    assert "a-deep" in caplog.text and "nested too deeply" in caplog.text
    for name in ("dir.json", "empty.json", "dangling.json"):
        assert name in caplog.text
    splits = json.loads((out / "splits.json").read_text())
    assert splits["test"] == ["box-house"] and "empty" not in splits["train"]
    ds = Layout(out)
    anns = ds.load("instances", "test")["annotations"] + ds.load("instances", "train")["annotations"]
    assert anns and all(np.abs(np.array(a["bbox3d"])).max() < 100 for a in anns)
    assert not [a for a in anns if scenes.SOFA_JID in a["model"]]
    printed = capsys.readouterr().out
    assert "bad geometry" in printed and "1e+300" in printed
    assert main(["validate", str(out)]) == 0


def test_out_equal_to_front_is_refused_before_anything_is_written(tmp_path, caplog):
    front, future, cams = scenes.box_house(tmp_path / "in")
    before = sorted(p.name for p in front.iterdir())
    assert main(["render", "--front", str(front), "--future", str(future), "--cameras", str(cams), "--out",
                 str(front), *SMALL]) == 2
    assert "is the --front folder" in caplog.text
    assert sorted(p.name for p in front.iterdir()) == before


@pytest.mark.render
def test_out_inside_front_renders(tmp_path):
    front, future, cams = scenes.box_house(tmp_path / "in")
    out = front / "dataset"
    assert main(_args("build", front, future, cams, out)) == 0
    assert main(_args("build", front, future, cams, out)) == 0  # and a rerun resumes
