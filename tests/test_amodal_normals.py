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


@pytest.fixture(scope="module")
def built(sample_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("amodal_normals") / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workers, "WORKER", FAKE_WORKER)
        rc = main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                   "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "80x60",
                   "--views-per-house", "3", "--amodal-normals"])
    assert rc == 0
    return out


def test_the_build_validates_and_names_the_file(built):
    assert main(["validate", str(built)]) == 0
    ds = Layout.pinned(built)
    im = json.loads(ds.annotations("instances", "train").read_text())["images"][0]
    assert "amodal_normals" in (im.get("files") or {}), im.get("files")


def test_normals_are_the_box_faces_and_cover_what_is_hidden(built):
    """Back in the model frame (the transpose of object_to_camera's linear part, the inverse of how normals
    go), every normal is a model axis; and some thing's hidden pixels carry normals."""
    hidden = 0
    for rec in FrontPanoptic3D(built, "train"):
        arr = rec.read("amodal_normals")
        assert arr.shape == (len(rec.instances), rec.height, rec.width, 3)
        for n, inst in zip(arr, rec.instances, strict=True):
            full = inst.amodal_mask().astype(bool)
            on = np.abs(n).any(-1)
            assert np.array_equal(on, full)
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
