"""The dataset build CI relies on: sample houses end to end at tiny resolution, checked with the real
pycocotools and panopticapi."""

import copy
import json

import numpy as np
import pytest
from PIL import Image
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from front_render.cli import main
from front_render.core import masks, objio
from front_render.core.exrio import read_depth
from front_render.core.image_files import rgb_to_id
from front_render.core.paths import Layout

from . import raster, scenes


@pytest.fixture(scope="module", params=["fake", pytest.param("blender", marks=pytest.mark.render)])
def dataset(request):
    """Post's output from the fake worker's raw files (pure tier) and from Blender's (render tier)."""
    return request.getfixturevalue("fake_built" if request.param == "fake" else "built_dataset")


def _load(ds, kind, split):
    return json.loads(ds.annotations(kind, split).read_text())


@pytest.mark.parametrize("kind", ["instances", "amodal"])
def test_coco_loads_and_self_eval_is_perfect(dataset, kind):
    for split in ("train", "test"):
        gt = COCO(str(dataset.annotations(kind, split)))
        assert gt.getImgIds() and gt.getAnnIds()
        dets = [dict(a, score=1.0) for a in copy.deepcopy(gt.dataset["annotations"])]
        ev = COCOeval(gt, gt.loadRes(dets), "segm")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
        assert ev.stats[0] == pytest.approx(1.0)


def test_panoptic_png_matches_segments_and_instances(dataset):
    for split in ("train", "test"):
        pan = _load(dataset, "panoptic", split)
        inst = {a["id"]: a for a in _load(dataset, "instances", split)["annotations"]}
        assert {c["id"] for c in pan["categories"]} == set(range(1, 38))
        for ann in pan["annotations"]:
            ids = rgb_to_id(np.array(Image.open(dataset.root / "panoptic" / split / ann["file_name"])))
            segs = {s["id"]: s for s in ann["segments_info"]}
            assert set(np.unique(ids)) - {0} == set(segs)
            for sid, s in segs.items():
                assert (ids == sid).sum() == s["area"]
                if "instance_id" in s:
                    a = inst[s["instance_id"]]
                    assert a["image_id"] == ann["image_id"] and a["category_id"] == s["category_id"]
                    np.testing.assert_array_equal(masks.decode(a["segmentation"]), ids == sid)
            stuff = [s["category_id"] for s in segs.values() if s["category_id"] >= 35]
            assert len(stuff) == len(set(stuff))  # one segment per stuff class


def test_pq_of_ground_truth_is_one(dataset, tmp_path):
    from panopticapi.evaluation import pq_compute

    js = str(dataset.annotations("panoptic", "test"))
    res = pq_compute(js, js, str(dataset.root / "panoptic" / "test"), str(dataset.root / "panoptic" / "test"))
    assert res["All"]["pq"] == pytest.approx(1.0)


def test_ids_link_across_files_and_are_unique(dataset):
    img_ids, ann_ids = [], []
    for split in ("train", "test"):
        i, a, p = (_load(dataset, k, split) for k in ("instances", "amodal", "panoptic"))
        assert i["images"] == a["images"] == p["images"]
        assert [x["id"] for x in i["annotations"]] == [x["id"] for x in a["annotations"]]
        img_ids += [x["id"] for x in i["images"]]
        ann_ids += [x["id"] for x in i["annotations"]]
        for im in i["images"]:
            assert (dataset.root / "images" / split / im["file_name"]).exists()
            assert im["file_name"].count(".") == 1
            d = read_depth(dataset.root / im["depth_file"])
            lay = read_depth(dataset.root / im["layout_depth_file"])
            assert d.shape == (im["height"], im["width"]) and np.all(d >= 0) and np.all(np.isfinite(d))
            both = (d > 0) & (lay > 0)
            assert np.all(lay[both] >= d[both] - 1e-4)
            np.testing.assert_allclose(np.array(im["camera_to_world"]) @ np.array(im["world_to_camera"]), np.eye(4),
                                       atol=1e-6)
    assert min(img_ids) >= 1 and len(set(img_ids)) == len(img_ids)
    assert min(ann_ids) >= 1 and len(set(ann_ids)) == len(ann_ids)


def test_modal_inside_amodal_after_rle(dataset):
    for split in ("train", "test"):
        for a in _load(dataset, "amodal", split)["annotations"]:
            full, vis, inv = (masks.decode(a[k]) for k in ("segmentation", "visible_mask", "invisible_mask"))
            assert vis.any() and not (vis & ~full).any()
            np.testing.assert_array_equal(inv, full & ~vis)
            assert a["occlude_rate"] == pytest.approx(inv.sum() / full.sum(), abs=1e-6)


def test_shared_models_invalid_on_train_only(dataset):
    shared = set(json.loads(dataset.splits.read_text())["shared_models"])
    assert shared
    train = _load(dataset, "instances", "train")["annotations"]
    test = _load(dataset, "instances", "test")["annotations"]
    assert {a["jid"] for a in train} & {a["jid"] for a in test} == shared
    assert all(a["valid_3d"] is (a["jid"] not in shared) for a in train)
    assert all(a["valid_3d"] for a in test)


def test_projected_models_fill_amodal_masks(dataset, sample_data):
    ious = []
    for split in ("train", "test"):
        d = _load(dataset, "amodal", split)
        imgs = {i["id"]: i for i in d["images"]}
        for a in d["annotations"]:
            im = imgs[a["image_id"]]
            v, t = objio.read_mesh(sample_data / "3D-FUTURE-model" / a["model"])
            sil = raster.silhouette(v, t, np.array(a["object_to_camera"]), np.array(im["K"]), im["width"], im["height"])
            full = masks.decode(a["segmentation"])
            ious.append((sil & full).sum() / (sil | full).sum())
    assert len(ious) > 20 and min(ious) >= 0.9


def test_boundary_flags_match_projection(dataset, sample_data):
    n_boundary = 0
    for split in ("train", "test"):
        d = _load(dataset, "instances", split)
        imgs = {i["id"]: i for i in d["images"]}
        for a in d["annotations"]:
            im = imgs[a["image_id"]]
            v = objio.read_vertices(sample_data / "3D-FUTURE-model" / a["model"])
            pc = v @ np.array(a["object_to_camera"])[:3, :3].T + np.array(a["object_to_camera"])[:3, 3]
            uv = pc @ np.array(im["K"]).T
            uv = uv[:, :2] / uv[:, 2:]
            out = (pc[:, 2] < 0.1).any() or (uv < -0.5).any() or (uv[:, 0] > im["width"] - 0.5).any() or \
                (uv[:, 1] > im["height"] - 0.5).any()
            assert a["boundary"] is bool(out)
            m = masks.decode(a["segmentation"])
            if m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any():
                assert a["boundary"]  # touches the border: certainly cut
            n_boundary += a["boundary"]
    assert n_boundary > 0


@pytest.mark.render
def test_boundary_only_image_is_dropped_and_post_is_idempotent(tmp_path):
    front, future, cams = scenes.box_house(tmp_path / "in", close_up=True)
    out = tmp_path / "out"
    base = ["--front", str(front), "--future", str(future), "--cameras", str(cams), "--out", str(out),
            "--resolution", "64x48", "--samples", "1"]
    assert main(["build", *base, "--keep-empty"]) == 0
    ds = Layout(out)
    kept = _load(ds, "instances", "test")  # one house: the default split makes it the test house
    close = next(i for i in kept["images"] if i["view_index"] == 1)
    anns = [a for a in kept["annotations"] if a["image_id"] == close["id"]]
    assert anns and all(a["boundary"] for a in anns)
    assert main(["post", str(out)]) == 0
    dropped = _load(ds, "instances", "test")
    assert [i["view_index"] for i in dropped["images"]] == [0]
    assert not ds.path("images", "test", "box-house_1").exists()
    before = {p: p.read_bytes() for p in (out / "annotations").glob("*.json")}
    assert main(["post", str(out)]) == 0
    assert before == {p: p.read_bytes() for p in (out / "annotations").glob("*.json")}


def test_split_assignment():
    from front_render.post.splits import SplitOptions, assign_splits

    houses = [f"h{i:02d}" for i in range(20)]
    s = assign_splits(houses, SplitOptions())
    assert [h for h in houses if s[h] == "test"] == ["h18", "h19"]
    s = assign_splits(houses, SplitOptions(train_houses=5, test_houses=3))
    assert [h for h in houses if s.get(h) == "train"] == houses[:5]
    assert [h for h in houses if s.get(h) == "test"] == houses[-3:]
    assert assign_splits(["a"], SplitOptions()) == {"a": "test"}
    with pytest.raises(ValueError):
        assign_splits(houses, SplitOptions(train_houses=15, test_houses=10))


def test_splits_file(tmp_path):
    from front_render.core.errors import InputError
    from front_render.post.splits import SplitOptions, assign_splits

    f = tmp_path / "splits.json"
    f.write_text(json.dumps({"train": ["a", "b"], "test": ["c"]}))
    assert assign_splits(["a", "b", "c"], SplitOptions(splits_file=f)) == {"a": "train", "b": "train", "c": "test"}
    # a rendered house the file does not list is an error, unless a subset is asked for explicitly
    with pytest.raises(InputError, match="in no split.*--splits-subset"):
        assign_splits(["a", "b", "c", "d"], SplitOptions(splits_file=f))
    assert assign_splits(["a", "b", "c", "d"], SplitOptions(splits_file=f, subset=True)) == {
        "a": "train", "b": "train", "c": "test"}
    # a listed uid that OUT does not hold (a typo) is an error naming it
    with pytest.raises(InputError, match=r"\$\.test\[0\]: house 'c' is not in OUT"):
        assign_splits(["a", "b"], SplitOptions(splits_file=f, subset=True))
    f.write_text(json.dumps({"train": ["a"], "test": ["a"]}))
    with pytest.raises(InputError, match="two splits"):
        assign_splits(["a"], SplitOptions(splits_file=f))
    f.write_text(json.dumps({"train": "a"}))
    with pytest.raises(InputError, match=r"\$\.train"):
        assign_splits(["a"], SplitOptions(splits_file=f))


@pytest.mark.render
def test_slivers_below_the_minimums_are_ignored_and_recorded(sample_data, tmp_path):
    from front_render.cli import main

    out = tmp_path / "out"
    assert main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                 "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "96x72",
                 "--samples", "1", "--views-per-house", "4", "--min-visible-px", "150",
                 "--min-visible-fraction", "0.2"]) == 0
    info = json.loads((out / "dataset_info.json").read_text())
    assert info["post"]["min_visible_px"] == 150 and info["post"]["min_visible_fraction"] == 0.2
    ignored = 0
    for split in ("train", "test"):
        inst = json.loads((out / "annotations" / f"instances_{split}.json").read_text())
        amodal = {a["id"]: a for a in json.loads((out / "annotations" / f"amodal_{split}.json").read_text())["annotations"]}
        pan = json.loads((out / "annotations" / f"panoptic_{split}.json").read_text())
        crowd_segments = {s["instance_id"]: s["iscrowd"] for p in pan["annotations"] for s in p["segments_info"]
                          if "instance_id" in s}
        for a in inst["annotations"]:
            am = amodal[a["id"]]
            sliver = a["area"] < 150 or a["area"] < 0.2 * am["area"]  # the rule, restated
            assert a["iscrowd"] == am["iscrowd"] == crowd_segments[a["id"]] == int(sliver)
            ignored += a["iscrowd"]
        assert info["counts"][split]["usable_for_shape"] == sum(
            1 for a in inst["annotations"] if a["valid_3d"] and not a["boundary"] and not a["iscrowd"])
    assert ignored > 0 and ignored == sum(c["ignored"] for c in info["counts"].values())
    assert main(["validate", str(out)]) == 0
    for split in ("train", "test"):  # and validate notices an iscrowd that contradicts the recorded filter
        p = out / "annotations" / f"instances_{split}.json"
        d = json.loads(p.read_text())
        if d["annotations"]:
            d["annotations"][0]["iscrowd"] = 1 - d["annotations"][0]["iscrowd"]
            p.write_text(json.dumps(d))
            break
    assert main(["validate", str(out)]) == 1
