"""`--amodal-depth`: every thing's own depth over its whole amodal mask, the first output added through
the registry (outputs.py): checked against an independent rasteriser, by validate, in the reader, the
torch view, the WebDataset export, and against Blender's depth where the thing is visible."""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest

from front_render.cli import main
from front_render.consume.dataset import FrontPanoptic3D
from front_render.consume.validate import validate
from front_render.core import masks, objio, outputs
from front_render.core.conventions import transform_points
from front_render.core.paths import SPLITS, Layout

from . import raster


def _post_amodal_depth(src: Layout, dst) -> Layout:
    shutil.copytree(src.root, dst, symlinks=True)
    assert main(["post", str(dst), "--amodal-depth"]) == 0
    return Layout(dst)


@pytest.fixture
def built(fake_built, tmp_path) -> Layout:
    return _post_amodal_depth(fake_built, tmp_path / "ds")


def _images(ds: Layout, split: str) -> tuple[list[dict], dict[int, list[dict]]]:
    doc = json.loads(ds.annotations("amodal", split).read_text())
    by_img: dict[int, list[dict]] = {}
    for a in doc["annotations"]:
        by_img.setdefault(a["image_id"], []).append(a)
    return doc["images"], by_img


def test_each_things_depth_is_its_own_surface_over_its_whole_amodal_mask(built):
    rep = validate(built.root)
    assert rep.ok and rep.checks["amodal_depth"].checked > 0, rep.as_dict()
    future, hidden_behind = built.future_root(), 0
    for split in SPLITS:
        images, by_img = _images(built, split)
        for im in images:
            arr = outputs.decode("amodal_depth", built.root / im["files"]["amodal_depth"])
            depth = outputs.decode("depth", built.root / im["depth_file"])
            assert arr.shape == (len(by_img[im["id"]]), im["height"], im["width"])
            for d, a in zip(arr, by_img[im["id"]], strict=True):
                full, vis = masks.decode(a["segmentation"]).astype(bool), masks.decode(a["visible_mask"]).astype(bool)
                assert np.array_equal(d > 0, full), a["id"]
                v, t = objio.read_mesh(future / a["model"])  # the model alone, rasterised independently
                z, _ = raster.zbuffer(transform_points(np.array(a["object_to_camera"]), v)[t], np.ones(len(t)),
                                      np.array(im["K"]), im["width"], im["height"], im["near"])
                both = full & (z > 0)
                assert both.sum() >= 0.98 * full.sum(), a["id"]
                assert np.allclose(d[both], z[both], rtol=1e-4, atol=1e-4), a["id"]
                hidden = full & ~vis
                hidden_behind += int((d[hidden] > depth[hidden] + 0.01).sum())
    assert hidden_behind > 100, "no occluded pixel lies behind what hides it: the occluded part is not covered"


def test_the_reader_torch_view_and_webdataset_carry_it(built):
    pytest.importorskip("torch")
    ds = FrontPanoptic3D(built.root, "train", fields=("image", "instances", "amodal_depth"))
    r = ds[0]
    arr = r.read("amodal_depth")
    assert arr.shape == (len(r.instances), r.height, r.width)
    assert np.array_equal(arr[0] > 0, r.instances[0].amodal_mask().astype(bool))
    sample = ds.torch()[0]
    assert np.array_equal(sample["amodal_depth"].numpy(), arr) and "depth" not in sample
    assert main(["export", "--format", "webdataset", str(built.root)]) == 0
    import tarfile

    with tarfile.open(built.webdataset_root / "train-000000.tar") as tar:
        member = tar.extractfile(f"{r.image_path.stem}.amodal_depth.npy")
        assert member is not None
        assert np.array_equal(np.load(io.BytesIO(member.read())), arr)


def _first_file(ds: Layout):
    images, _ = _images(ds, "test")
    return ds.root / images[0]["files"]["amodal_depth"]


def test_validate_finds_a_wrong_depth_and_a_missing_file(built):
    p = _first_file(built)
    with np.load(p) as z:
        parts = dict(z)
    np.savez_compressed(p, **(parts | {"values": parts["values"] * 0.5}))
    assert validate(built.root).checks["amodal_depth"].failures
    p.unlink()
    fails = validate(built.root).checks["amodal_depth"].failures
    assert fails and str(p) in fails[0]
    assert main(["validate", str(built.root)]) == 1


def test_post_without_it_removes_its_files_and_records(built):
    assert main(["post", str(built.root)]) == 0
    assert not list((built.root / "amodal_depth").rglob("*.npz"))
    images, _ = _images(built, "train")
    assert all("files" not in im for im in images)
    assert "outputs" not in json.loads(built.dataset_info.read_text())["post"]
    assert validate(built.root).ok


@pytest.mark.render
def test_it_agrees_with_blenders_depth_where_the_thing_is_visible(built_dataset, tmp_path):
    ds = _post_amodal_depth(built_dataset, tmp_path / "ds")
    rep = validate(ds.root)
    assert rep.ok and rep.checks["amodal_depth"].checked > 0, {k: v for k, v in rep.as_dict().items() if v["failed"]}
