"""`export --format webdataset`: tar shards read back with the `webdataset` package itself, every sample
equal to what pycocotools and the per-view files hold; shards never outlive the set they were made from."""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest
from braceexpand import braceexpand
from PIL import Image
from pycocotools.coco import COCO

from front_render.cli import main
from front_render.core.exrio import read_depth
from front_render.core.image_files import rgb_to_id
from front_render.core.paths import SPLITS, Layout

wds = pytest.importorskip("webdataset", reason="pip install webdataset==1.0.2 (the dev extra)")


@pytest.fixture
def dataset(fake_built, tmp_path) -> Layout:
    out = tmp_path / "ds"
    shutil.copytree(fake_built.root, out, symlinks=True)
    return Layout(out)


def _read(ds: Layout, split: str) -> list[dict]:
    manifest = json.loads(ds.webdataset_manifest.read_text())
    urls = [str(ds.webdataset_root / u) for u in braceexpand(manifest["splits"][split]["urls"])]
    raw = list(wds.WebDataset(urls, shardshuffle=False))  # bytes as stored, for the JPEG comparison
    decoded = list(wds.WebDataset(urls, shardshuffle=False).decode("rgb8"))
    for r, d in zip(raw, decoded, strict=True):
        d["jpg_bytes"] = r["jpg"]
    return decoded


def test_the_webdataset_export_reads_back_with_webdataset_equal_to_the_dataset(dataset):
    assert main(["export", "--format", "webdataset", str(dataset.root), "--samples-per-shard", "3"]) == 0
    for split in SPLITS:
        coco, amodal = (COCO(str(dataset.annotations(k, split))) for k in ("instances", "amodal"))
        panoptic = {a["image_id"]: a for a in json.loads(dataset.annotations("panoptic", split).read_text())["annotations"]}
        samples = _read(dataset, split)
        assert len(list(dataset.webdataset_root.glob(f"{split}-*.tar"))) == -(-len(coco.getImgIds()) // 3)
        assert sorted(s["__key__"] for s in samples) == sorted(im["file_name"][:-4] for im in coco.dataset["images"])
        for s in samples:
            rec = s["json"]
            im = coco.imgs[rec["id"]]
            assert {k: rec[k] for k in im} == im
            assert rec["instances"] == coco.loadAnns(coco.getAnnIds(imgIds=im["id"]))
            assert rec["amodal"] == amodal.loadAnns(amodal.getAnnIds(imgIds=im["id"]))
            assert rec["segments_info"] == panoptic[im["id"]]["segments_info"]
            assert np.array_equal(s["depth.npy"], read_depth(dataset.root / im["depth_file"]))
            assert np.array_equal(s["layout_depth.npy"], read_depth(dataset.root / im["layout_depth_file"]))
            ids = rgb_to_id(s["panoptic.png"])
            assert set(np.unique(ids)) - {0} == {seg["id"] for seg in rec["segments_info"]}
            for a in rec["instances"]:  # the modal mask in the RLE is the segment in the PNG
                seg = next(g for g in rec["segments_info"] if g.get("instance_id") == a["id"])
                assert np.array_equal(coco.annToMask(a).astype(bool), ids == seg["id"])
            jpg = dataset.root / "images" / split / im["file_name"]
            assert s["jpg_bytes"] == jpg.read_bytes()
            assert np.array_equal(s["jpg"], np.asarray(Image.open(io.BytesIO(jpg.read_bytes())).convert("RGB")))


def test_shards_of_an_earlier_export_or_another_set_do_not_survive(dataset):
    assert main(["export", "--format", "webdataset", str(dataset.root), "--samples-per-shard", "1"]) == 0
    many = sorted(p.name for p in dataset.webdataset_root.glob("*.tar"))
    assert main(["export", "--format", "webdataset", str(dataset.root)]) == 0
    assert sorted(p.name for p in dataset.webdataset_root.glob("*.tar")) == ["test-000000.tar", "train-000000.tar"]
    assert len(many) > 2
    assert main(["post", str(dataset.root)]) == 0  # the same set: the export still describes it
    assert dataset.webdataset_manifest.is_file()
    assert main(["post", str(dataset.root), "--min-visible-px", "40"]) == 0  # another set
    assert not dataset.webdataset_root.exists(), "shards of the old annotation set survived the new one"
