"""The synthetic houses of bench/scale.py (shards in the worker-to-post contract, per-view files written by
the product's writers): the streamed merge publishes exactly the documents json.dump would write, they
validate, pycocotools reads them, and the WebDataset export covers every image. No Blender."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
from pathlib import Path

import pytest
from pycocotools.coco import COCO

from front_render.consume.dataset import FrontPanoptic3D, iter_split
from front_render.consume.validate import validate
from front_render.core.errors import InputError
from front_render.core.paths import SPLITS, Layout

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


@pytest.fixture
def copy_of(synthetic, tmp_path) -> Layout:
    """The synthetic dataset with its own annotation files (per-view files hard-linked): a test may edit them."""
    out = tmp_path / "ds"
    shutil.copytree(synthetic.root, out, copy_function=os.link)
    for p in (out / "annotations").glob("*.json"):
        p.unlink()
        shutil.copy(synthetic.root / "annotations" / p.name, p)
    return Layout(out)


def test_the_streamed_reader_gives_what_the_whole_files_say(synthetic):
    for split in SPLITS:
        docs = {k: json.loads(synthetic.annotations(k, split).read_text()) for k in ("instances", "amodal", "panoptic")}
        recs = list(iter_split(synthetic.root, split))
        assert [r.id for r in recs] == [im["id"] for im in docs["instances"]["images"]]
        by_img = {}
        for a in docs["instances"]["annotations"]:
            by_img.setdefault(a["image_id"], []).append(a)
        amodal = {a["id"]: a for a in docs["amodal"]["annotations"]}
        segments = {p["image_id"]: p["segments_info"] for p in docs["panoptic"]["annotations"]}
        for r in recs:
            want = by_img.get(r.id, [])
            assert [(x.id, x.jid, x.bbox, x.amodal_bbox) for x in r.instances] == \
                [(a["id"], a["jid"], a["bbox"], amodal[a["id"]]["bbox"]) for a in want]
            assert r.segments == segments[r.id]
        assert len(FrontPanoptic3D(synthetic.root, split)) == len(recs)


def _edit(ds: Layout, kind: str, split: str, change) -> Path:
    path = ds.annotations(kind, split)
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    return path


def _failures(ds: Layout, check: str) -> list[str]:
    return validate(ds.root).checks[check].failures


def test_an_annotation_out_of_its_images_order_is_a_reader_error_and_one_validate_finding(copy_of):
    moved = {}

    def move_first_to_the_end(doc):
        moved.update(doc["annotations"].pop(0))
        doc["annotations"].append(moved)

    path = _edit(copy_of, "instances", "train", move_first_to_the_end)
    with pytest.raises(InputError, match=r"instances_train\.json.*annotations\[\d+\].*order"):
        list(iter_split(copy_of.root, "train"))
    stray = [f for f in _failures(copy_of, "id_links") if "order" in f]
    assert len(stray) == 1 and f"annotation {moved['id']}" in stray[0], stray
    assert path.exists()


def test_images_out_of_id_order_and_lists_that_differ_are_findings(copy_of):
    _edit(copy_of, "instances", "test", lambda d: d["images"].reverse())
    with pytest.raises(InputError, match=r"instances_test\.json: \$\.(images|annotations)\[\d+\].*order"):
        list(iter_split(copy_of.root, "test"))
    found = _failures(copy_of, "id_links")
    assert any("not in increasing id order" in f for f in found), found
    assert any("test: image lists differ between files" in f for f in found), found


@pytest.mark.parametrize("change, check, reader", [
    (lambda d: d.pop("annotations"), "structure", r"\$\.annotations: missing"),
    (lambda d: d.__setitem__("annotations", {}), "structure", r"\$\.annotations: is object, not a list"),
    (lambda d: d["annotations"].__setitem__(0, 7), "structure", r"\$\.annotations\[0\]"),
])
def test_a_broken_list_is_an_error_never_an_empty_split(copy_of, change, check, reader):
    _edit(copy_of, "amodal", "train", change)
    with pytest.raises(InputError, match=r"amodal_train\.json: " + reader):
        list(iter_split(copy_of.root, "train"))
    assert _failures(copy_of, check)


def test_a_file_cut_short_is_a_finding_not_a_traceback(copy_of):
    path = copy_of.annotations("panoptic", "test")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(InputError, match=r"panoptic_test\.json: \$: malformed JSON"):
        list(iter_split(copy_of.root, "test"))
    assert any("panoptic_test.json" in f and "malformed JSON" in f for f in _failures(copy_of, "files"))


def test_stats_and_the_report_streamed_count_what_pycocotools_counts(synthetic):
    from front_render.consume.dataset_report import gather
    from front_render.consume.stats import compute

    got, facts = compute(synthetic.root), gather(synthetic, depth_views=2)
    for split in SPLITS:
        coco = COCO(str(synthetic.annotations("instances", split)))
        anns = coco.dataset["annotations"]
        assert got[split]["images"] == facts[split].images == len(coco.getImgIds())
        assert got[split]["thing_instances"] == facts[split].things == len(anns)
        assert got[split]["unique_models"] == len(facts[split].models) == len({a["jid"] for a in anns})
        assert got[split]["houses"] == len({im["house_uid"] for im in coco.dataset["images"]})
        assert got[split]["boundary_fraction"] == round(sum(a["boundary"] for a in anns) / len(anns), 4)
        assert facts[split].per_image == [len(coco.getAnnIds(imgIds=[i])) for i in coco.getImgIds()]
        assert sum(got[split]["occlusion_histogram"]["counts"]) == len(anns)


def test_preview_streams_the_first_images_of_each_split(copy_of):
    from front_render.consume.preview import write_preview

    page = write_preview(copy_of.root, max_images=2).read_text()
    for split in SPLITS:
        first = [json.loads(copy_of.annotations("panoptic", split).read_text())["images"][i] for i in (0, 1)]
        for im in first:
            sheet = copy_of.root / "preview" / split / f"{Path(im['file_name']).stem}.png"
            assert sheet.is_file() and f"{split}/{sheet.name}" in page
    assert page.count("<img") == 2 * len(SPLITS)
