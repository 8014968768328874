"""The synthetic houses of bench/scale.py (shards in the worker-to-post contract, per-view files written by
the product's writers): the streamed merge publishes exactly the documents json.dump would write, they
validate, pycocotools reads them, and the WebDataset export covers every image. No Blender."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from pycocotools.coco import COCO

from front_render.paths import SPLITS, Layout
from front_render.validate import validate

_spec = importlib.util.spec_from_file_location("scale", Path(__file__).resolve().parents[1] / "bench" / "scale.py")
scale = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scale)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> Layout:
    out = tmp_path_factory.mktemp("scale") / "ds"
    scale.make(out, 12)
    scale.post(out)
    return Layout(out)


def test_the_streamed_merge_writes_what_json_dump_of_the_whole_document_would(synthetic):
    for split in SPLITS:
        for kind in ("instances", "amodal", "panoptic"):
            raw = synthetic.annotations(kind, split).read_bytes()
            assert raw == json.dumps(json.loads(raw), ensure_ascii=False).encode(), f"{kind}_{split}"
    assert not list((synthetic.root / "annotations").glob(".*")), "part files left in the published set"


def test_synthetic_houses_at_the_real_counts_per_view_merge_validate_and_export(synthetic):
    rep = validate(synthetic.root)
    assert rep.ok, {k: v["examples"] for k, v in rep.as_dict().items() if v["failed"]}
    shards = [json.loads(p.read_text()) for p in synthetic.shards_root.glob("*.json")]
    jids = {sp: {i["jid"] for s in shards if s["split"] == sp for im in s["images"] for i in im["instances"]}
            for sp in SPLITS}
    shared = jids["train"] & jids["test"]
    assert shared == set(json.loads(synthetic.splits.read_text())["shared_models"]) and shared
    ann_ids: set[int] = set()
    images = 0
    for split in SPLITS:
        coco = COCO(str(synthetic.annotations("instances", split)))
        want = [im for s in shards if s["split"] == split for im in s["images"]]  # the bench keeps every view
        assert len(coco.getImgIds()) == len(want)
        assert len(coco.getAnnIds()) == sum(len(im["instances"]) for im in want)
        ids = set(coco.getAnnIds())
        assert not ids & ann_ids, "annotation ids repeat across splits"
        ann_ids |= ids
        per_view = len(coco.getAnnIds()) / len(coco.getImgIds())
        assert 9 <= per_view <= 15, per_view
        assert all(a["valid_3d"] == (split == "test" or a["jid"] not in shared) for a in coco.dataset["annotations"])
        images += len(want)
    scale.export(synthetic.root)
    manifest = json.loads(synthetic.webdataset_manifest.read_text())
    assert sum(m["samples"] for m in manifest["splits"].values()) == images
