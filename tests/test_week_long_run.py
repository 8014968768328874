"""A week-long run on a shared cluster: nothing stale, nothing unreadable, nothing lost to one crash, no
false alarms. Real Cycles renders at 32x24, 1 spp (unless a test needs more pixels); each test is named
after the failure it prevents.
"""

import json
import os
import pwd
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from front_render.cli import main
from front_render.consume.checks import SEAM_FRACTION, seams_only
from front_render.consume.validate import validate
from front_render.core.config import RenderConfig
from front_render.core.exrio import read_depth, write_depth, write_vectors
from front_render.core.lock import LOCK_NAME, OutLock
from front_render.core.paths import Layout
from front_render.render import render as render_mod
from front_render.render import workers
from front_render.render.render import Execution, render_houses

from . import scenes
from .conftest import renders, reseal

CLI = [sys.executable, "-m", "front_render.cli"]
SMALL = ["--resolution", "32x24", "--samples", "1"]


def _args(cmd, front, future, cams, out, *extra):
    return [cmd, "--front", str(front), "--future", str(future), "--cameras", str(cams), "--out", str(out),
            *SMALL, *extra]


def _two_houses(root):
    """box-house (cube + sofa) and box-b (a cube of its own: no model shared, so train has a usable
    thing), with one camera each."""
    front, future, cams = scenes.box_house(root)
    own = "cube-b000"
    shutil.copytree(future / scenes.BOX_JID, future / own)
    info = json.loads((future / "model_info.json").read_text())
    (future / "model_info.json").write_text(json.dumps(info + [dict(info[0], model_id=own)]))
    house = json.loads((front / "box-house.json").read_text())
    house["uid"] = "box-b"
    house["furniture"] = [dict(f, jid=own) for f in house["furniture"] if f["jid"] == scenes.BOX_JID]
    (front / "box-b.json").write_text(json.dumps(house))
    c = json.loads(cams.read_text())
    c["box-b_0.jpg"] = c["box-house_0.jpg"]
    cams.write_text(json.dumps(c))
    return front, future, cams


def _done_mtimes(out):
    return {p.parent.name: p.stat().st_mtime_ns for p in (out / "raw").glob("*/DONE")}


# 1. validate: no false alarm on the seams of real layered meshes, still a failure on real corruption

def test_seam_rule_allows_isolated_pixels_and_nothing_else():
    bad = np.zeros((240, 320), bool)
    assert seams_only(bad, bad.size)
    bad[44, 302] = bad[100, 10] = True  # two seam pixels far apart (what the real house showed: one)
    assert seams_only(bad, bad.size)
    bad[45, 303] = True  # a neighbour: a region, not a seam
    assert not seams_only(bad, bad.size)
    spread = np.zeros((240, 320), bool)
    spread[::20, ::20] = True  # isolated but 192 of them: far beyond what seams produce
    assert spread.sum() > SEAM_FRACTION * spread.size and not seams_only(spread, spread.size)


@pytest.mark.render
def test_layered_non_watertight_ceiling_is_no_false_alarm(tmp_path):
    front, future, cams = scenes.seam_house(tmp_path / "in", n_views=24)
    out = tmp_path / "out"
    assert main(_args("build", front, future, cams, out, "--keep-empty", "--resolution", "160x120")) == 0
    rep = validate(out)
    assert rep.ok, rep.as_dict()
    assert rep.checks["layout_vs_depth"].checked == 24


@pytest.mark.render
def test_seam_pixels_pass_and_a_layout_region_in_front_fails(built_dataset, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(built_dataset.root, ds, ignore=shutil.ignore_patterns("raw", "shards"))
    p = next((ds / "layout_depth" / "test").glob("*.exr"))
    d = read_depth(ds / "depth" / "test" / p.name)
    lay = read_depth(p)
    vs, us = np.nonzero((d > 1.0) & (lay > 0))
    lay[vs[0], us[0]] = d[vs[0], us[0]] - 0.5  # one seam pixel: allowed, and reported as info
    write_depth(p, lay)
    reseal(ds, p)
    rep = validate(ds)
    assert rep.ok and rep.notes and p.name in rep.notes[0]
    lay[vs[0]:vs[0] + 2, us[0]:us[0] + 2] = 0.05  # a 2x2 region of layout in front: a corruption
    write_depth(p, lay)
    rep = validate(ds)
    assert rep.checks["layout_vs_depth"].failures and "worst" in rep.checks["layout_vs_depth"].failures[0]


# 2. outputs readable by the rest of the lab

@pytest.fixture
def shared_dir():
    """A folder others may enter (pytest's own tmp folders are private)."""
    d = Path(tempfile.mkdtemp(prefix="front-render-shared-"))
    d.chmod(0o755)
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.mark.render
def test_outputs_are_readable_by_other_users_under_umask_022(shared_dir):
    front, future, cams = scenes.box_house(shared_dir / "in")
    out = shared_dir / "out"
    old = os.umask(0o022)
    try:
        assert main(_args("build", front, future, cams, out)) == 0
    finally:
        os.umask(old)
    modes = {p: stat.S_IMODE(p.stat().st_mode) for p in out.rglob("*")}
    assert any(p.parent.name == "box-house" and p.suffix == ".exr" for p in modes)  # raw included
    wrong = {str(p.relative_to(out)): oct(m) for p, m in modes.items() if m != (0o755 if p.is_dir() else 0o644)}
    assert not wrong
    python = shutil.which("python3", path="/usr/bin:/bin")  # one another user may run
    if os.getuid() == 0 and python:  # read everything as another uid, as a teammate's training job would
        nobody = pwd.getpwnam("nobody")
        reader = ("import pathlib, sys; n = [len(p.read_bytes()) for p in pathlib.Path(sys.argv[1]).rglob('*') "
                  "if p.is_file()]; print(len(n))")
        r = subprocess.run([python, "-c", reader, str(out)], capture_output=True, text=True, user=nobody.pw_uid,
                           group=nobody.pw_gid, cwd="/")
        assert r.returncode == 0, r.stderr
        assert int(r.stdout) == sum(1 for p in out.rglob("*") if p.is_file())


# 3. inputs by content: a replaced model is noticed, moved inputs and unused settings are not changes

def _scale_obj(path, factor):
    lines = []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            lines.append("v " + " ".join(f"{float(x) * factor:.6f}" for x in line.split()[1:]))
        else:
            lines.append(line)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.render
def test_replaced_model_is_refused_by_name_then_rerenders_only_its_houses(tmp_path, caplog):
    front, future, cams = _two_houses(tmp_path / "in")
    out = tmp_path / "out"
    assert main(_args("build", front, future, cams, out)) == 0
    before = _done_mtimes(out)
    _scale_obj(future / scenes.SOFA_JID / "raw_model.obj", 1.5)
    caplog.clear()
    assert main(_args("build", front, future, cams, out)) == 2
    assert f"model {scenes.SOFA_JID}: raw_model.obj changed" in caplog.text and "--rerender-changed" in caplog.text
    assert main(_args("build", front, future, cams, out, "--rerender-changed")) == 0
    after = _done_mtimes(out)
    assert after["box-b"] == before["box-b"] and after["box-house"] != before["box-house"]  # only the sofa's house
    (future / scenes.BOX_JID / "texture.png").write_bytes(b"\x89PNG not really")
    caplog.clear()
    assert main(_args("render", front, future, cams, out)) == 2
    assert f"model {scenes.BOX_JID}: texture.png changed" in caplog.text


@pytest.mark.render
def test_moved_inputs_and_unused_settings_are_no_change(tmp_path):
    front, future, cams = _two_houses(tmp_path / "in")
    out = tmp_path / "out"
    assert main(_args("build", front, future, cams, out)) == 0
    before = _done_mtimes(out)
    shutil.move(tmp_path / "in", tmp_path / "moved")
    m = tmp_path / "moved"
    front, future, cams = m / front.name, m / future.name, m / cams.name
    assert main(_args("build", front, future, cams, out, "--sun-strength", "99", "--lamp-scale", "3")) == 0
    assert _done_mtimes(out) == before  # the same bytes at another place; settings camera light never reads
    info = json.loads((out / "dataset_info.json").read_text())
    assert info["config"]["future_root"] == str(future.resolve())
    assert main(["validate", str(out)]) == 0  # the models are read from where they are now
    assert main(_args("build", front, future, cams, out, "--light-energy", "90")) == 2  # this one it reads


# 4. a crash costs one house at most

def _track_servers(monkeypatch):
    started = []
    real = workers.Server.__init__

    def init(self, threads):
        real(self, threads)
        started.append(self)

    monkeypatch.setattr(workers.Server, "__init__", init)
    return started


@pytest.mark.render
def test_worker_process_dead_between_houses_costs_no_house(tmp_path, monkeypatch):
    front, future, cams = _two_houses(tmp_path / "in")
    started = _track_servers(monkeypatch)
    real_finished = render_mod.Run.finished

    def finished(self, res):  # the moment between two houses: kill the process that served the first
        real_finished(self, res)
        for s in started:
            s.proc.kill()
            s.proc.wait()

    monkeypatch.setattr(render_mod.Run, "finished", finished)
    res = render_houses(front, future, tmp_path / "out", RenderConfig(width=32, height=24, samples=1),
                        cameras=cams, execution=Execution(progress=False))
    assert [r.status for r in res] == ["ok", "ok"] and len(started) == 2
    assert not (tmp_path / "out" / "failures.jsonl").exists()


@pytest.mark.render
def test_worker_process_dead_at_start_up_costs_no_house(tmp_path, monkeypatch):
    front, future, cams = _two_houses(tmp_path / "in")
    started = _track_servers(monkeypatch)
    real = workers.Server.__init__

    def dies_at_once(self, threads):  # the first process dies while Blender starts
        real(self, threads)
        if len(started) == 1:
            self.proc.kill()
            self.proc.wait()

    monkeypatch.setattr(workers.Server, "__init__", dies_at_once)
    res = render_houses(front, future, tmp_path / "out", RenderConfig(width=32, height=24, samples=1),
                        cameras=cams, execution=Execution(progress=False))
    assert [r.status for r in res] == ["ok", "ok"] and len(started) >= 2


@pytest.mark.render
def test_worker_process_dead_mid_house_costs_that_house_only(tmp_path, monkeypatch):
    front, future, cams = _two_houses(tmp_path / "in")
    started = _track_servers(monkeypatch)
    real_new_views = workers._House.new_views

    def new_views(self):  # kill the process once it has begun box-b (it renders houses in uid order)
        n = real_new_views(self)
        if self.house == "box-b" and self.raw.log.exists() and self.raw.log.stat().st_size > 0:
            for s in started:
                if s.proc.poll() is None:
                    s.proc.kill()
        return n

    monkeypatch.setattr(workers._House, "new_views", new_views)
    res = {r.house: r for r in render_houses(front, future, tmp_path / "out", RenderConfig(width=32, height=24,
                                             samples=1), cameras=cams, execution=Execution(progress=False))}
    assert res["box-b"].status == "failed" and res["box-house"].status == "ok"
    (fail,) = map(json.loads, (tmp_path / "out" / "failures.jsonl").read_text().splitlines())
    assert fail["house"] == "box-b" and "killed by signal 9" in fail["reason"]


# 5. the house list is what the user asked for

@pytest.mark.render
def test_junk_json_takes_no_split_slot_and_a_vanished_house_names_the_option(tmp_path, caplog, capsys):
    front, future, cams = _two_houses(tmp_path / "in")
    (front / "notes.json").write_text(json.dumps({"todo": ["render everything"]}))
    (front / "old-copy.json").write_text((front / "box-b.json").read_text())  # a duplicate uid
    out = tmp_path / "out"
    assert main(_args("build", front, future, cams, out)) == 1  # the duplicate is a failure
    assert "notes.json: not a 3D-FRONT house" in capsys.readouterr().out
    settings = json.loads((out / "settings.json").read_text())
    assert settings["houses"] == ["box-b", "box-house"]
    splits = json.loads((out / "splits.json").read_text())
    assert splits["train"] == ["box-b"] and splits["test"] == ["box-house"]
    (front / "old-copy.json").unlink()
    (front / "box-b.json").unlink()
    caplog.clear()
    assert main(_args("build", front, future, cams, out)) == 2
    assert "box-b" in caplog.text and "--forget-missing" in caplog.text
    assert main(_args("build", front, future, cams, out, "--forget-missing", "--test-houses", "0")) == 0
    assert json.loads((out / "settings.json").read_text())["houses"] == ["box-house"]
    assert not (out / "raw" / "box-b").exists() and not list(out.rglob("box-b_*"))
    assert main(["validate", str(out)]) == 0


# 6. DONE proves content

@pytest.mark.render
def test_same_size_damage_in_a_raw_file_is_rendered_again(tmp_path, caplog):
    front, future, cams = scenes.box_house(tmp_path / "in")
    out = tmp_path / "out"
    assert main(_args("render", front, future, cams, out)) == 0
    raw = Layout(out).raw("box-house")
    data = bytearray(raw.beauty(0).read_bytes())
    data[len(data) // 2] ^= 0xFF  # bit rot: same size, other content
    raw.beauty(0).write_bytes(bytes(data))
    assert "damaged" in raw.verify()
    assert main(["post", str(out)]) == 1  # post never publishes it
    caplog.clear()
    assert main(_args("build", front, future, cams, out)) == 0
    assert "damaged" in caplog.text and raw.verify() is None


# 7. no stale outputs

@pytest.mark.render
def test_rerender_without_normals_leaves_no_stale_normals_and_a_truncated_jpg_is_rewritten(tmp_path):
    front, future, cams = scenes.box_house(tmp_path / "in")
    out = tmp_path / "out"
    assert main(_args("build", front, future, cams, out, "--normals", "--albedo")) == 0
    assert list((out / "normals").rglob("*.exr")) and list((out / "albedo").rglob("*.png"))
    assert main(_args("build", front, future, cams, out, "--rerender-changed")) == 0
    assert not list((out / "normals").rglob("*.exr")) and not list((out / "albedo").rglob("*.png"))
    jpg = next((out / "images").rglob("*.jpg"))
    whole = jpg.read_bytes()
    jpg.write_bytes(whole[: len(whole) // 2])
    assert main(_args("build", front, future, cams, out)) == 0
    assert jpg.read_bytes() == whole
    assert main(["validate", str(out)]) == 0


# 8. validate catches what it missed

def _cats_edited(ds):
    p = ds / "annotations" / "panoptic_categories.json"
    cats = json.loads(p.read_text())
    cats[0]["name"] = "Chair"
    p.write_text(json.dumps(cats))


def _first(ds, kind, pattern="*"):
    return next((ds / kind).rglob(pattern))


def _set_png(ds, kind, value):
    p = _first(ds, kind, "*.png")
    a = np.asarray(Image.open(p)).copy()
    a[...] = value
    Image.fromarray(a).save(p)


def _half_nan_normals(ds):
    from front_render.core.exrio import read_vectors

    p = _first(ds, "normals", "*.exr")
    n = read_vectors(p)
    n[: n.shape[0] // 2] = np.nan
    write_vectors(p, n)


def _zero_bbox3d(ds):
    for kind in ("instances", "amodal"):
        for p in (ds / "annotations").glob(f"{kind}_*.json"):
            d = json.loads(p.read_text())
            for a in d["annotations"]:
                a["bbox3d"] = [[0.0, 0.0, 0.0]] * 8
            p.write_text(json.dumps(d))


@pytest.mark.render
@pytest.mark.parametrize("corrupt, check", [
    (_cats_edited, "categories"),
    (lambda ds: (ds / "annotations" / "panoptic_categories.json").unlink(), "files"),
    (_half_nan_normals, "normals"),
    (lambda ds: _set_png(ds, "albedo", 0), "albedo"),
    (lambda ds: _set_png(ds, "depth_mm", 0), "depth"),
    (lambda ds: _set_png(ds, "panoptic_stuff", 255), "panoptic"),
    (_zero_bbox3d, "pose_reprojection"),
])
def test_validate_catches_the_corruptions_it_missed(normals_build, tmp_path, corrupt, check):
    ds = tmp_path / "ds"
    shutil.copytree(normals_build, ds, ignore=shutil.ignore_patterns("raw", "shards"))
    assert validate(ds).ok
    corrupt(ds)
    rep = validate(ds)
    assert rep.checks[check].failures, rep.as_dict()
    assert main(["validate", str(ds)]) == 1


# 9. the lock, interrupts, readers

_HOLD = """
import fcntl, json, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, json.dumps({"pid": 2 ** 40, "host": "h", "started": "s", "command": "front-render build"}).encode())
print("held", flush=True)
time.sleep(60)
"""

_RACE = """
import sys
from front_render.core.lock import OutLock, LockedError
print("ready", flush=True)
sys.stdin.readline()  # the barrier: both start their takeover at the parent's word
try:
    OutLock(sys.argv[1]).acquire()
    print("won", flush=True)
except LockedError:
    print("lost", flush=True)
sys.stdin.readline()  # the winner holds the lock until the parent has both answers
"""


def _stale_lock(out):
    dead = subprocess.Popen(["true"])
    dead.wait()
    (out / LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "host": os.uname().nodename, "started": "x",
                                             "command": "front-render post"}))


def test_two_writers_that_find_one_stale_lock_never_both_take_it(tmp_path):
    for trial in range(16):
        out = tmp_path / f"t{trial}"
        out.mkdir()
        _stale_lock(out)
        procs = [subprocess.Popen([sys.executable, "-c", _RACE, str(out)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True) for _ in range(2)]
        assert [p.stdout.readline().strip() for p in procs] == ["ready", "ready"]
        for p in procs:  # no clock: the two are released one write apart
            p.stdin.write("go\n")
            p.stdin.flush()
        results = sorted(p.stdout.readline().strip() for p in procs)
        for p in procs:
            p.communicate("done\n", timeout=60)
        assert results == ["lost", "won"], (trial, results)


def test_a_held_lock_with_an_absurd_pid_is_a_clear_error_and_readers_are_warned(tmp_path, capsys, caplog):
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out / LOCK_NAME)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(Exception) as e:
            OutLock(out).acquire()
        assert "another front-render is writing" in str(e.value) and "1099511627776" in str(e.value)
        assert main(["post", str(out / "nothing")]) == 2  # a reader on another OUT is not bothered
        caplog.clear()
        main(["validate", str(out)])
        assert "is being written right now" in caplog.text
    finally:
        holder.kill()
        holder.wait()
    (out / LOCK_NAME).write_text(json.dumps({"pid": 2 ** 40, "host": os.uname().nodename}))
    with OutLock(out):  # a stale lock with that pid: taken over, no OverflowError
        pass
    assert not (out / LOCK_NAME).exists()


@pytest.fixture(scope="module")
@renders
def rendered(sample_data, tmp_path_factory):
    """The sample houses' raw renders at 320x240: post takes long enough to be interrupted."""
    out = tmp_path_factory.mktemp("rendered") / "out"
    assert main(["render", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                 "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "320x240",
                 "--samples", "1", "--no-denoise"]) == 0
    return out


@pytest.mark.parametrize("when", ["while Python imports", "while pool workers start", "at the first image"])
def test_ctrl_c_during_post_exits_130_in_one_line_and_leaves_no_temporary_file(rendered, tmp_path, when):
    out = tmp_path / "out"
    shutil.copytree(rendered, out)
    command = str(Path(sys.executable).parent / "front-render")  # the installed command, as a user runs it
    p = subprocess.Popen([command, "post", str(out), "--post-workers", "2"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    if when == "while Python imports":  # past the interpreter's own start-up: numpy is being mapped in
        while p.poll() is None and "numpy" not in Path(f"/proc/{p.pid}/maps").read_text():
            time.sleep(0.002)
    elif when == "while pool workers start":
        while not (out / LOCK_NAME).exists() and p.poll() is None:
            time.sleep(0.002)
    else:
        while not list((out / "images").rglob("*.jpg")) and p.poll() is None:
            time.sleep(0.005)
    os.killpg(p.pid, signal.SIGINT)  # what a Ctrl-C in the terminal does: the whole process group
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert [line for line in err.splitlines() if "interrupted" in line]
    assert not [q for q in out.rglob("*") if ".tmp" in q.name]
    assert not (out / LOCK_NAME).exists()
    assert main(["post", str(out)]) == 0 and main(["validate", str(out)]) == 0  # and a rerun finishes it
