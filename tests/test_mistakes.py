"""The mistakes users make, each ending in the right dataset or a non-zero exit with a one-line reason.

Real Cycles renders of the box house at 32x24, 1 spp. Each test is named after the failure it prevents.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from front_render.cli import main
from front_render.core.lock import LOCK_NAME
from front_render.core.paths import Layout

from . import scenes

CLI = [sys.executable, "-m", "front_render.cli"]


def _build(front, future, cams, out, *extra, cmd="build"):
    args = [cmd, "--front", str(front), "--future", str(future), "--out", str(out), "--resolution", "32x24",
            "--samples", "1", *extra]
    if cams is not None:
        args[5:5] = ["--cameras", str(cams)]
    return main(args)


@pytest.fixture
def box(tmp_path):
    return scenes.box_house(tmp_path / "in")


def _files(out):
    """Every file of OUT as a user sees it (the published set through its links)."""
    return {str((Path(d) / n).relative_to(out)): (Path(d) / n).stat().st_size
            for d, _, names in os.walk(out, followlinks=True) for n in names if ".published" not in Path(d).parts}


# 1. two writers, and a DONE that does not prove its contents

@pytest.mark.render
def test_second_writer_fails_at_once_naming_the_first(box, tmp_path, caplog):
    front, future, cams = box
    out = tmp_path / "out"
    args = ["build", "--front", str(front), "--future", str(future), "--cameras", str(cams), "--out", str(out),
            "--resolution", "32x24", "--samples", "64", "--no-denoise"]
    first = subprocess.Popen(CLI + args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while not (out / LOCK_NAME).exists() and time.time() < deadline:
            time.sleep(0.02)
        t = time.monotonic()
        second = subprocess.run(CLI + args, capture_output=True, text=True)
        assert second.returncode == 2 and time.monotonic() - t < 20
        assert f"pid {first.pid}" in second.stderr and "another front-render is writing" in second.stderr
        assert "Traceback" not in second.stderr
    finally:
        assert first.wait(120) == 0  # the first writer was not disturbed
    assert not (out / LOCK_NAME).exists()
    assert main(["validate", str(out)]) == 0


@pytest.mark.render
def test_stale_lock_of_a_dead_process_is_taken_over(box, tmp_path, caplog):
    front, future, cams = box
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen(["true"])
    dead.wait()
    (out / LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "host": os.uname().nodename, "started": "x",
                                             "command": "front-render build"}))
    assert _build(front, future, cams, out) == 0
    assert "stale lock" in caplog.text


@pytest.mark.render
def test_done_that_does_not_match_its_files_is_rendered_again(box, tmp_path, caplog):
    front, future, cams = box
    out = tmp_path / "out"
    assert _build(front, future, cams, out, cmd="render") == 0
    raw = Layout(out).raw("box-house")
    ids = raw.id_pass(0)
    ids.unlink()  # a file that DONE lists is gone (another writer, a disk problem, a hand clean-up)
    assert _build(front, future, cams, out, cmd="render") == 0
    assert "not complete" in caplog.text and ids.exists() and raw.verify() is None
    raw.done.write_text("ok\n")  # a DONE that proves nothing (an older run) is not trusted either
    caplog.clear()
    assert _build(front, future, cams, out) == 0
    assert "not complete" in caplog.text and raw.verify() is None


# 2. file names that could escape OUT/raw, and uids that do not match them

@pytest.mark.render
def test_house_file_named_dots_never_deletes_anything(box, tmp_path, capsys):
    front, future, cams = box
    out = tmp_path / "out"
    assert _build(front, future, cams, out) == 0
    before = _files(out)
    good = (front / "box-house.json").read_text()
    for name in ("..json", "...json", ".hidden.json"):
        (front / name).write_text(good)
    assert _build(front, future, cams, out) == 1
    after = _files(out)
    assert all(k in after for k in before), "a file of OUT was deleted"
    fails = [json.loads(line)["house"] for line in (out / "failures.jsonl").read_text().splitlines()]
    assert {"..json", "...json", ".hidden.json"} <= set(fails)
    assert "unsafe or malformed id" in capsys.readouterr().out


@pytest.mark.render
def test_uid_that_differs_from_its_file_name_is_an_error_naming_both(box, tmp_path):
    front, future, cams = box
    shutil.copy(front / "box-house.json", front / "copy-house.json")  # same $.uid in two files
    out = tmp_path / "out"
    assert _build(front, future, cams, out, "--houses", "box-house,copy-house") == 1
    (fail,) = [json.loads(line) for line in (out / "failures.jsonl").read_text().splitlines()]
    assert fail["house"] == "copy-house" and "'box-house'" in fail["reason"] and "'copy-house'" in fail["reason"]


def test_reset_refuses_a_symlinked_house_folder(tmp_path):
    ds = Layout(tmp_path / "out")
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("x")
    ds.raw_root.mkdir(parents=True)
    (ds.raw_root / "h").symlink_to(victim)
    with pytest.raises(ValueError, match="refusing"):
        ds.reset_raw("h")
    assert (victim / "keep.txt").exists()
    with pytest.raises(ValueError, match="unsafe house id"):
        ds.raw("..")


# 3. a mistyped --future

@pytest.mark.render
def test_mistyped_future_is_an_error_naming_the_path(box, tmp_path, caplog):
    front, future, cams = box
    assert _build(front, tmp_path / "no-such-dir", cams, tmp_path / "o1") == 2
    assert "no-such-dir: --future: not a directory" in caplog.text
    empty = tmp_path / "empty"
    empty.mkdir()
    caplog.clear()
    assert _build(front, empty, cams, tmp_path / "o2") == 1
    assert "2 of 2 furniture models" in caplog.text and str(empty) in caplog.text
    # explicitly allowed: it renders, but an empty dataset is still not a success
    assert _build(front, empty, cams, tmp_path / "o3", "--allow-missing-models") == 1


# 4. a rerun with other settings

@pytest.mark.render
def test_rerun_with_other_settings_refuses_then_rerenders_with_the_flag(box, tmp_path, caplog):
    front, future, cams = box
    out = tmp_path / "out"
    assert _build(front, future, cams, out) == 0
    before = _files(out)
    args = ["build", "--front", str(front), "--future", str(future), "--cameras", str(cams), "--out", str(out),
            "--resolution", "40x30", "--samples", "1"]
    assert main(args) == 2
    assert "render.width: 32 -> 40" in caplog.text and "--rerender-changed" in caplog.text
    assert _files(out) == before  # refused before touching anything
    assert main(args + ["--rerender-changed"]) == 0
    info = json.loads((out / "dataset_info.json").read_text())
    assert info["config"]["width"] == 40
    assert info["settings_fingerprint"] == json.loads((out / "settings.json").read_text())["fingerprint"]
    for p in (out / "images").rglob("*.jpg"):
        assert Image.open(p).size == (40, 30)
    # an edited house file is a changed input too
    (front / "box-house.json").write_text((front / "box-house.json").read_text() + " ")
    assert main(args) == 2


@pytest.mark.render
def test_post_refuses_to_merge_houses_made_with_different_settings(box, tmp_path, caplog):
    front, future, cams = box
    shutil.copy(front / "box-house.json", front / "box-two.json")
    d = json.loads((front / "box-two.json").read_text())
    d["uid"] = "box-two"
    (front / "box-two.json").write_text(json.dumps(d))
    c = json.loads(cams.read_text())
    c["box-two_0.jpg"] = c["box-house_0.jpg"]
    cams.write_text(json.dumps(c))
    out = tmp_path / "out"
    assert _build(front, future, cams, out, "--houses", "box-house", cmd="render") == 0
    assert _build(front, future, cams, out, "--houses", "box-two", "--samples", "2", "--rerender-changed",
                  cmd="render") == 0
    assert "keeps its older settings" in caplog.text
    assert main(["post", str(out)]) == 2
    assert "box-house" in caplog.text and "other settings than the rest" in caplog.text


# 5. a worker killed (as the OOM killer does), then a plain rerun

@pytest.mark.render
def test_killed_worker_stays_a_failure_on_a_plain_rerun(box, tmp_path, capsys):
    front, future, cams = box
    out = tmp_path / "out"
    assert _build(front, future, cams, out, "--timeout", "0.3") == 1  # the worker gets SIGKILL
    capsys.readouterr()
    assert _build(front, future, cams, out) == 1
    text = capsys.readouterr().out
    assert "1 failed (1 in an earlier run)" in text and "--retry-failed" in text
    assert "MISSING box-house" in text
    assert _build(front, future, cams, out, "--retry-failed") == 0


def test_a_missing_house_does_not_reshuffle_the_splits(tmp_path):
    from front_render.post.post import _universe
    from front_render.post.splits import SplitOptions, assign_splits

    ds = Layout(tmp_path)
    ds.raw_root.mkdir(parents=True)
    ds.settings.write_text(json.dumps({"fingerprint": "x", "houses": ["a", "b", "c", "d"]}))
    houses, _, _ = _universe(ds)
    assert assign_splits(houses, SplitOptions(test_houses=1)) == {"a": "train", "b": "train", "c": "train", "d": "test"}


# 6. a texture that is not an image

@pytest.mark.render
def test_texture_that_is_not_an_image_falls_back_with_a_reported_warning(box, tmp_path, capsys):
    front, future, cams = box
    (future / scenes.BOX_JID / "texture.png").write_text("this is not a png")
    out = tmp_path / "out"
    assert _build(front, future, cams, out, "--resolution", "64x48", "--samples", "4") == 0
    assert "render warnings" in capsys.readouterr().out
    report = json.loads((out / "run_report.json").read_text())
    assert any(scenes.BOX_JID in w and "not a readable image" in w for w in report["warnings"])
    img = np.asarray(Image.open(next((out / "images").rglob("*.jpg"))).convert("RGB")).astype(int)
    magenta = (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] > 200)
    assert magenta.sum() == 0


# 7. one bad camera entry

@pytest.mark.render
def test_bad_camera_entry_fails_its_own_house_only(box, tmp_path):
    front, future, cams = box
    c = json.loads(cams.read_text())
    shutil.copy(front / "box-house.json", front / "other.json")
    d = json.loads((front / "other.json").read_text())
    d["uid"] = "other"
    (front / "other.json").write_text(json.dumps(d))
    c["other_0.jpg"] = {"camera": dict(c["box-house_0.jpg"]["camera"], near="abc")}
    c["other_1.jpg"] = {"camera": dict(c["box-house_0.jpg"]["camera"], pos=[0, float("nan"), 1])}
    cams.write_text(json.dumps(c))
    out = tmp_path / "out"
    assert _build(front, future, cams, out, "--houses", "box-house") == 0  # not selected: not read
    assert _build(front, future, cams, out) == 1
    (fail,) = [json.loads(line) for line in (out / "failures.jsonl").read_text().splitlines()]
    assert fail["house"] == "other" and str(cams) in fail["reason"]
    assert "$['other_0.jpg'].camera.near: expected a finite number, got 'abc'" in fail["reason"]


def test_two_camera_keys_for_one_view_index_are_an_error(tmp_path):
    from front_render.core.errors import InputError
    from front_render.load.cameras import CameraFile

    cam = {"pos": [0, 1, 0], "target": [0, 1, 1], "up": [0, 1, 0], "fov": 60}
    p = tmp_path / "cams.json"
    p.write_text(json.dumps({"h_7.jpg": {"camera": cam}, "h_007.jpg": {"camera": cam}, "g_0.jpg": {"camera": cam}}))
    cf = CameraFile(p)
    assert len(cf.views("g")) == 1
    with pytest.raises(InputError, match="view index 7 of house h is also given by"):
        cf.views("h")


# 8. --splits and the split counts

@pytest.mark.render
def test_split_counts_are_checked_against_the_houses(box, tmp_path, caplog):
    front, future, cams = box
    out = tmp_path / "out"
    assert _build(front, future, cams, out) == 0
    assert main(["post", str(out), "--train-houses", "5"]) == 2
    assert "--train-houses: must be in 0..1" in caplog.text
    with pytest.raises(SystemExit) as e:
        main(["post", str(out), "--test-houses", "-1"])
    assert e.value.code == 2


@pytest.mark.render
def test_splits_subset_removes_the_unlisted_houses_files(box, tmp_path):
    front, future, cams = box
    out = tmp_path / "out"
    assert _build(front, future, cams, out) == 0
    assert list((out / "images").rglob("box-house_*.jpg"))
    f = tmp_path / "splits.json"
    f.write_text(json.dumps({"train": [], "test": []}))
    assert main(["post", str(out), "--splits", str(f)]) == 2  # box-house is rendered but not listed
    assert main(["post", str(out), "--splits", str(f), "--splits-subset"]) == 1  # empty dataset: not a success
    assert not list((out / "images").rglob("*.jpg")) and not list((out / "panoptic").rglob("*.png"))


# 10. arguments

@pytest.mark.parametrize("args, option", [
    (["--workers", "0"], "--workers"), (["--views-per-house", "0"], "--views-per-house"),
    (["--resolution", "100000x100000"], "--resolution"), (["--camera-height", "abc"], "--camera-height"),
    (["--camera-height", "2,1"], "--camera-height"), (["--samples", "0"], "--samples"),
    (["--timeout", "-1"], "--timeout"), (["--threads", "x"], "--threads"),
])
def test_bad_arguments_are_named(tmp_path, capsys, args, option):
    with pytest.raises(SystemExit) as e:
        main(["build", "--front", str(tmp_path), "--future", str(tmp_path), "--out", str(tmp_path / "o"), *args])
    assert e.value.code == 2
    assert f"argument {option}" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# 11. unbounded and unconfined inputs

@pytest.mark.render
def test_oversized_models_and_textures_are_refused_with_warnings(box, tmp_path):
    front, future, cams = box
    out = tmp_path / "out"
    assert _build(front, future, cams, out, "--max-model-faces", "20", "--max-texture-pixels", "100") == 0
    meta = json.loads(Layout(out).raw("box-house").meta.read_text())
    text = " ".join(meta["warnings"])
    assert f"model {scenes.SOFA_JID}" in text and "--max-model-faces" in text  # the sofa has > 20 faces
    assert "--max-texture-pixels" in text  # the 64x64 cube texture is over 100 pixels
    assert {i["jid"] for i in meta["instances"]} == {scenes.BOX_JID}


@pytest.mark.render
def test_obj_mtllib_and_symlinked_models_never_read_outside_the_root(box, tmp_path):
    front, future, cams = box
    secret = tmp_path / "secret.mtl"
    secret.write_text("newmtl SECRET-LINE-42\nKd 1 0 0\n")
    obj = future / scenes.BOX_JID / "raw_model.obj"
    obj.write_text(obj.read_text().replace("mtllib model.mtl", f"mtllib ../../../{secret.name}\nmtllib {secret}"))
    outside = tmp_path / "elsewhere" / scenes.SOFA_JID
    shutil.move(future / scenes.SOFA_JID, outside)
    (future / scenes.SOFA_JID).symlink_to(outside)
    out = tmp_path / "out"
    assert _build(front, future, cams, out, "--allow-missing-models") == 0
    for p in out.rglob("*"):
        if p.is_file() and p.suffix in (".json", ".log", ".jsonl", ""):
            assert "SECRET-LINE-42" not in p.read_text(errors="replace"), p
    meta = json.loads(Layout(out).raw("box-house").meta.read_text())
    assert {i["jid"] for i in meta["instances"]} == {scenes.BOX_JID}
    job = json.loads(Layout(out).raw("box-house").job.read_text())
    assert "inputs" in job["models"][scenes.BOX_JID]["obj"]  # imported from the copy without mtllib
    assert not (Layout(out).raw("box-house").root / "inputs").exists()  # and the copy is gone


# 12. reader commands on a mistyped OUT

@pytest.mark.parametrize("cmd", [["post"], ["stats"], ["preview"], ["export", "--format", "cocoa"],
                                 ["export-3d", "--all"]])
def test_reader_commands_on_a_folder_without_a_dataset_fail_clearly(tmp_path, caplog, cmd):
    missing = tmp_path / "typo"
    argv = cmd[:1] + [str(missing)] + cmd[1:]
    assert main(argv) == 2
    assert "not a front-render dataset" in caplog.text or "no render output here" in caplog.text
    assert not missing.exists()


def test_every_render_setting_can_be_set_from_the_cli(tmp_path):
    """`build --help` claims every setting: each RenderConfig field has an option that reaches it."""
    import argparse
    import dataclasses

    from front_render.cli import _config, _render_args
    from front_render.core.config import RenderConfig, option_name

    p = argparse.ArgumentParser()
    _render_args(p)
    base = ["--front", "f", "--future", "g", "--out", "o"]
    for f in dataclasses.fields(RenderConfig):
        if f.name in ("width", "height"):
            continue
        if isinstance(f.default, bool):
            argv = [f"--no-{option_name(f)}" if f.default else f"--{option_name(f)}"]
            want = not f.default
        elif f.metadata["flag"]:  # its default depends on other settings: both ways must reach it
            for want in (True, False):
                argv = [f"--{'' if want else 'no-'}{option_name(f)}"]
                assert getattr(_config(p.parse_args(base + argv)), f.name) is want, f.name
            continue
        elif f.metadata["choices"]:
            want = f.metadata["choices"][-1]
            argv = [f"--{option_name(f)}", want]
        else:
            want = 3 if f.default is None or isinstance(f.default, int) else 0.5
            argv = [f"--{option_name(f)}", str(want)]
        assert getattr(_config(p.parse_args(base + argv)), f.name) == want, f.name
    assert _config(p.parse_args(base + ["--resolution", "40x30"])).width == 40


def test_rendering_without_blender_says_what_to_install(tmp_path, caplog, monkeypatch):
    """A reader-only install (no bpy): render and build fail at once with the extra to install.
    (importlib's lookup of bpy is patched to fail: this machine has bpy.)"""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "bpy" else real(name, *a))
    assert main(["render", "--front", str(tmp_path), "--future", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert 'pip install "front-render[render]"' in caplog.text


def test_a_bug_keeps_its_traceback_and_a_user_error_is_one_line(tmp_path, monkeypatch, caplog):
    from front_render import cli
    from front_render.core.errors import UsageError

    def bug(a):
        raise ValueError("an internal bug")

    monkeypatch.setattr(cli, "cmd_stats", bug)
    with pytest.raises(ValueError, match="an internal bug"):  # not swallowed into "exit 2"
        main(["stats", str(tmp_path)])

    def mistake(a):
        raise UsageError("--thing: not like that")

    monkeypatch.setattr(cli, "cmd_stats", mistake)
    assert main(["stats", str(tmp_path)]) == 2 and "--thing: not like that" in caplog.text
