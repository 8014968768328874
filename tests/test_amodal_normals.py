"""`--amodal-normals`, the output that is one plug-in module (front_render/plugins/amodal_normals.py): a
fake-worker build with it validates, its normals are the faces of the known models (the sample models are
boxes: every normal, taken back to the model frame, is a model axis), they cover hidden pixels, and the
reader, the preview and the WebDataset export see it."""

from __future__ import annotations

import json
import tarfile

import numpy as np
import pytest

from front_render.cli import main
from front_render.consume.dataset import FrontPanoptic3D
from front_render.core.paths import Layout
from front_render.render import workers

from .conftest import FAKE_WORKER


def _build(sample_data, out, *extra: str):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workers, "WORKER", FAKE_WORKER)
        rc = main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                   "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "80x60",
                   "--views-per-house", "3", *extra])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def built(sample_data, tmp_path_factory):
    return _build(sample_data, tmp_path_factory.mktemp("amodal_normals") / "out", "--amodal-normals")


def test_the_build_validates_and_names_the_file(built):
    assert main(["validate", str(built)]) == 0
    ds = Layout.pinned(built)
    im = json.loads(ds.annotations("instances", "train").read_text())["images"][0]
    assert "amodal_normals" in (im.get("files") or {}), im.get("files")


def test_normals_are_the_box_faces_and_cover_what_is_hidden(built):
    """Back in the model frame (the transpose of object_to_camera's linear part, the inverse of how normals
    go), every normal is a model axis; and some thing's hidden pixels carry normals. (The reader's records
    carry every 3D field of their annotation.)"""
    hidden = 0
    by_id = {a["id"]: a for a in json.loads(Layout.pinned(built).annotations("instances", "train").read_text())[
        "annotations"]}
    for rec in FrontPanoptic3D(built, "train"):
        arr = rec.read("amodal_normals")
        assert arr.shape == (len(rec.instances), rec.height, rec.width, 3)
        for n, inst in zip(arr, rec.instances, strict=True):
            full = inst.amodal_mask().astype(bool)
            on = np.abs(n).any(-1)
            assert np.array_equal(on, full)
            ann = by_id[inst.id]
            assert inst.bbox3d.shape == (8, 3) and np.array_equal(inst.bbox3d, np.array(ann["bbox3d"]))
            assert (inst.scale, inst.depth_extent) == (ann["scale"], ann["depth_extent"])
            m = n[on] @ inst.object_to_camera[:3, :3]
            m /= np.linalg.norm(m, axis=1, keepdims=True)
            assert np.abs(m).max(axis=1).min() > 0.999, inst.jid
            hidden += int((full & ~inst.mask().astype(bool)).sum())
    assert hidden > 0


def test_a_damaged_file_fails_validate_naming_it(built, tmp_path):
    import shutil

    from front_render.consume.validate import validate

    out = tmp_path / "out"
    shutil.copytree(built, out, symlinks=True)
    ds = Layout.pinned(out)
    p = next(ds.root.glob("**/amodal_normals/train/*.npz")).resolve()
    p.chmod(0o644)
    with np.load(p) as z:
        arrays = dict(z)
    arrays["values"] = -arrays["values"]  # every normal turned away from the camera
    with open(p, "wb") as f:
        np.savez_compressed(f, **arrays)
    rep = validate(out)
    failures = rep.checks["amodal_normals"].failures
    assert failures and any("face away" in f for f in failures), failures


def test_preview_and_webdataset_show_it(built, tmp_path):
    assert main(["preview", str(built), "--max", "1"]) == 0
    assert main(["export", "--format", "webdataset", str(built)]) == 0
    tars = sorted((built / "webdataset").glob("**/*.tar"))
    with tarfile.open(tars[0]) as t:
        assert any(n.endswith(".amodal_normals.npy") for n in t.getnames())


def test_the_object_frame_setting_gives_the_model_axes_the_camera_file_turned_back(built, sample_data, tmp_path):
    """`--amodal-normals-frame object`, the plug-in's one setting: recorded in dataset_info, validated, and
    each normal is the camera build's normal taken back by the pose (both unit, the same pixels)."""
    obj = _build(sample_data, tmp_path / "obj", "--amodal-normals", "--amodal-normals-frame", "object")
    assert main(["validate", str(obj)]) == 0
    post = lambda out: json.loads(Layout.pinned(out).dataset_info.read_text())["post"]  # noqa: E731
    assert post(obj)["amodal_normals"] == {"frame": "object"} and post(built)["amodal_normals"] == {"frame": "camera"}
    compared = 0
    for cam, mod in zip(FrontPanoptic3D(built, "train"), FrontPanoptic3D(obj, "train"), strict=True):
        for n_cam, n_obj, inst in zip(cam.read("amodal_normals"), mod.read("amodal_normals"), cam.instances,
                                      strict=True):
            on = np.abs(n_cam).any(-1)
            assert np.array_equal(on, np.abs(n_obj).any(-1))
            assert np.abs(n_obj[on]).max(axis=1).min() > 0.999  # the box models' own axes, no pose applied
            back = n_obj[on] @ np.linalg.inv(inst.object_to_camera[:3, :3])
            back /= np.linalg.norm(back, axis=1, keepdims=True)
            assert np.abs(back - n_cam[on]).max() < 1e-4
            compared += int(on.sum())
    assert compared > 0


def test_a_plug_in_setting_without_its_output_is_refused_and_an_unasked_plug_in_is_not_recorded(sample_data, tmp_path,
                                                                                                  caplog):
    assert main(["post", str(tmp_path), "--amodal-normals-frame", "object"]) == 2
    assert "--amodal-normals-frame: only with --amodal-normals" in caplog.text
    plain = _build(sample_data, tmp_path / "plain", "--views-per-house", "1")
    post = json.loads(Layout.pinned(plain).dataset_info.read_text())["post"]
    assert "amodal_normals" not in post and post["volume"] is None  # a built-in output says it was not asked


def test_validate_parses_each_record_once_and_checks_see_records(built, monkeypatch):
    """The per-image checks (a plug-in's among them) get the image's typed records, and validate builds each
    record of the annotation files exactly once."""
    from front_render.consume import plugins
    from front_render.consume.validate import validate
    from front_render.core import records, shard

    seen, built_of = [], {}
    monkeypatch.setitem(plugins.OUTPUT_CHECKS, "amodal_normals", lambda ctx, c: seen.append(ctx))
    real = records.from_json

    def counting(cls, d):
        built_of[cls] = built_of.get(cls, 0) + 1
        return real(cls, d)

    monkeypatch.setattr(records, "from_json", counting)
    assert validate(built).ok
    ds = Layout.pinned(built)
    files = {k: [json.loads(ds.annotations(k, s).read_text()) for s in ("train", "test")]
             for k in ("instances", "amodal", "panoptic")}
    built_of.pop(shard.Shard)  # the shards post derived the annotations from, read to compare with (one a house)
    assert built_of == {records.ImageEntry: sum(len(d["images"]) for d in files["instances"]),
                        records.ThingAnnotation: sum(len(d["annotations"]) for d in files["instances"]),
                        records.AmodalAnnotation: sum(len(d["annotations"]) for d in files["amodal"]),
                        records.PanopticEntry: sum(len(d["annotations"]) for d in files["panoptic"])}
    assert len(seen) == built_of[records.ImageEntry]
    for ctx in seen:
        assert isinstance(ctx.image, records.ImageEntry)
        assert all(isinstance(a, records.AmodalAnnotation) for a in ctx.got["amodal"])
        assert all(isinstance(a, records.ThingAnnotation) for a in ctx.got["instances"] + ctx.things)
        assert all(isinstance(p, records.PanopticEntry) for p in ctx.got["panoptic"])


def test_a_recorded_setting_that_is_none_of_its_values_fails_validate_naming_it(built, tmp_path):
    import shutil

    from front_render.consume.validate import validate

    out = tmp_path / "out"
    shutil.copytree(built, out, symlinks=True)
    p = Layout.pinned(out).dataset_info.resolve()
    info = json.loads(p.read_text())
    info["post"]["amodal_normals"] = {"frame": "sideways"}
    p.chmod(0o644)
    p.write_text(json.dumps(info))
    failures = validate(out).checks["structure"].failures
    assert any("post.amodal_normals.frame" in f and "sideways" in f for f in failures), failures
