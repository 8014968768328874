"""validate passes on a good dataset and fails, naming the check, on each kind of corruption;
stats agree with an independent count."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from front_render.cli import main
from front_render.consume.stats import compute
from front_render.consume.validate import validate
from front_render.core import masks, outputs
from front_render.core.exrio import read_depth, read_vectors, write_depth, write_vectors
from front_render.core.image_files import rgb_to_id, save_panoptic


@pytest.fixture(params=["fake", pytest.param("blender", marks=pytest.mark.render)])
def good(request):
    """The pure tier's build (tests/fake_worker.py) and Blender's."""
    return request.getfixturevalue("fake_built" if request.param == "fake" else "built_dataset")


def test_good_dataset_is_valid(good):
    rep = validate(good.root)
    assert rep.ok, rep.as_dict()
    info = json.loads((good.root / "dataset_info.json").read_text())
    asked = outputs.asked(info["config"], info["post"])
    for name, c in rep.checks.items():  # an optional output's check runs exactly when the build asked for it
        assert (c.checked > 0) == (name not in outputs.OPTIONAL or name in asked), (name, c.checked, asked)
    assert main(["validate", str(good.root)]) == 0


def _edit_json(ds, kind, fn):
    p = ds / "annotations" / f"{kind}_test.json"
    d = json.loads(p.read_text())
    fn(d)
    p.write_text(json.dumps(d))


def _first_ann(d):
    return d["annotations"][0]


def _shift_pose(d):
    _first_ann(d)["object_to_camera"][0][3] += 1.0


def _wrong_area(d):
    _first_ann(d)["area"] += 7


def _dup_id(d):
    d["annotations"][1]["id"] = d["annotations"][0]["id"]


def _drop_field(d):
    del _first_ann(d)["bbox3d"]


def _shrink_amodal(d):
    a = _first_ann(d)
    m = masks.decode(a["segmentation"])
    ys, xs = np.nonzero(m)
    m[ys[: len(ys) // 2], xs[: len(xs) // 2]] = False
    a["segmentation"], a["area"], a["bbox"] = masks.encode(m), int(m.sum()), masks.bbox(m)


def _swap_instance_masks(d):
    img = next(i for i in {x["image_id"] for x in d["annotations"]}
               if sum(x["image_id"] == i for x in d["annotations"]) >= 2)
    a, b = [x for x in d["annotations"] if x["image_id"] == img][:2]
    for k in ("segmentation", "area", "bbox"):
        a[k], b[k] = b[k], a[k]


def _bad_category(d):
    _first_ann(d)["category_id"] = 36


def _corrupt_png(ds):
    p = next((ds / "panoptic" / "test").glob("*.png"))
    ids = rgb_to_id(np.array(Image.open(p)))
    ids[0, 0] = 999
    save_panoptic(ids, p)


def _nan_depth(ds):
    p = next((ds / "depth" / "test").glob("*.exr"))
    d = read_depth(p)
    d[3, 3] = np.nan
    write_depth(p, d)


def _layout_in_front(ds):
    p = next((ds / "layout_depth" / "test").glob("*.exr"))
    d = read_depth(p)
    write_depth(p, d * 0.5)


def _missing_image(ds):
    next((ds / "images" / "test").glob("*.jpg")).unlink()


def _flip_normals(ds):
    p = next((ds / "normals" / "test").glob("*.exr"))
    write_vectors(p, -read_vectors(p))


def _black_albedo(ds):
    p = next((ds / "albedo" / "test").glob("*.png"))
    Image.fromarray(np.zeros_like(np.asarray(Image.open(p)))).save(p)


def _unnamed_normals(d):
    d["images"][0].pop("normal_file")


def _unasked_file(d):
    d["images"][0]["files"] = {"amodal_depth": "amodal_depth/test/x.npz"}


@pytest.mark.parametrize("corrupt, check", [
    (lambda ds: _edit_json(ds, "instances", _shift_pose), "pose_reprojection"),
    (lambda ds: _edit_json(ds, "instances", _wrong_area), "rle"),
    (lambda ds: _edit_json(ds, "instances", _dup_id), "id_links"),
    (lambda ds: _edit_json(ds, "instances", _drop_field), "json_fields"),
    (lambda ds: _edit_json(ds, "amodal", _shrink_amodal), "modal_in_amodal"),
    (lambda ds: _edit_json(ds, "instances", _swap_instance_masks), "thing_segments"),
    (lambda ds: _edit_json(ds, "instances", _bad_category), "categories"),
    (_corrupt_png, "panoptic"),
    (_nan_depth, "depth"),
    (_layout_in_front, "layout_vs_depth"),
    (_missing_image, "files"),
    (_flip_normals, "normals"),
    (_black_albedo, "albedo"),
    (lambda ds: [_edit_json(ds, k, _unnamed_normals) for k in ("instances", "amodal", "panoptic")], "json_fields"),
    (lambda ds: [_edit_json(ds, k, _unnamed_normals) for k in ("instances", "amodal", "panoptic")], "orphans"),
    (lambda ds: [_edit_json(ds, k, _unasked_file) for k in ("instances", "amodal", "panoptic")], "json_fields"),
])
def test_each_corruption_is_caught_by_its_check(fake_built, tmp_path, corrupt, check):
    ds = tmp_path / "ds"
    shutil.copytree(fake_built.root, ds, ignore=shutil.ignore_patterns("raw", "shards"))
    corrupt(ds)
    rep = validate(ds)
    assert not rep.ok
    assert rep.checks[check].failures, rep.as_dict()
    assert main(["validate", str(ds)]) == 1


def _any(ds, kind, split="test", ext="*"):
    return next((ds / kind / split).glob(ext))


def _set(kind, fn):
    return lambda ds: _edit_json(ds, kind, fn)


def _resize(kind, ext):
    def go(ds):
        p = _any(ds, kind, ext=ext)
        Image.open(p).resize((10, 10)).save(p)
    return go


def _black_jpeg(ds):
    p = _any(ds, "images")
    w, h = Image.open(p).size
    Image.new("RGB", (w, h)).save(p)


def _small_layout(ds):
    p = _any(ds, "layout_depth")
    write_depth(p, read_depth(p)[:10, :10])


def _zero_depth(ds):
    p = _any(ds, "depth")
    write_depth(p, read_depth(p) * 0)


def _int_counts(d):
    _first_ann(d)["segmentation"]["counts"] = [1, 2, 3]


def _stuff_as_thing(d):
    seg = next(s for a in d["annotations"] for s in a["segments_info"] if "instance_id" not in s)
    seg["category_id"] = 5


def _flip_valid(d):
    a = _first_ann(d)
    a["valid_3d"] = not a["valid_3d"]


def _wrong_splits(ds):
    p = ds / "splits.json"
    d = json.loads(p.read_text())
    d["test"] = []
    p.write_text(json.dumps(d))


def _orphan(ds):
    shutil.copy(_any(ds, "images"), ds / "images" / "test" / "zz-stale_0.jpg")


def _other_categories(d):
    d["categories"][0]["id"] = 99


# Each is a malformed input that once gave a traceback or passed unnoticed.
MALFORMED = [
    (lambda ds: _any(ds, "depth").unlink(), "files"),
    (_set("instances", lambda d: d.pop("images")), "structure"),
    (_set("amodal", lambda d: d.__setitem__("annotations", None)), "structure"),
    (_set("instances", lambda d: d["annotations"].__setitem__(0, 7)), "structure"),
    (_set("instances", _int_counts), "rle"),
    (_small_layout, "image_sizes"),
    (_resize("images", "*.jpg"), "image_sizes"),
    (_black_jpeg, "files"),
    (_resize("depth_mm", "*.png"), "image_sizes"),
    (_resize("panoptic_stuff", "*.png"), "image_sizes"),
    (_zero_depth, "depth"),
    (_set("amodal", _other_categories), "categories"),
    (_set("panoptic", _stuff_as_thing), "categories"),
    (_set("instances", lambda d: _first_ann(d).__setitem__("model", "other/raw_model.obj")), "json_fields"),
    (_set("instances", _flip_valid), "splits"),
    (_orphan, "orphans"),
    (_wrong_splits, "splits"),
    (lambda ds: (ds / "dataset_info.json").write_text("{"), "files"),
]


@pytest.mark.parametrize("corrupt, check", MALFORMED)
def test_malformed_input_is_a_named_failure_never_a_traceback(fake_built, tmp_path, corrupt, check):
    ds = tmp_path / "ds"
    shutil.copytree(fake_built.root, ds, ignore=shutil.ignore_patterns("raw", "shards"))
    corrupt(ds)
    rep = validate(ds)  # must not raise
    assert rep.checks[check].failures, rep.as_dict()
    assert main(["validate", str(ds)]) == 1


def test_stats_agree_with_an_independent_count(fake_built):
    s = compute(fake_built.root)
    for split in ("train", "test"):
        inst = json.loads((fake_built.root / "annotations" / f"instances_{split}.json").read_text())
        pan = json.loads((fake_built.root / "annotations" / f"panoptic_{split}.json").read_text())
        n_png_segments = 0
        for a in pan["annotations"]:
            ids = rgb_to_id(np.array(Image.open(fake_built.root / "panoptic" / split / a["file_name"])))
            n_png_segments += len(set(np.unique(ids).tolist()) - {0})
        assert s[split]["panoptic_segments"] == n_png_segments
        assert s[split]["images"] == len(list((fake_built.root / "images" / split).glob("*.jpg")))
        usable = [a for a in inst["annotations"] if a["valid_3d"] and not a["boundary"]]
        assert s[split]["usable_for_shape"] == len(usable)
        assert s[split]["unique_models"] == len({a["jid"] for a in inst["annotations"]})
        assert sum(s[split]["per_category"].values()) == len(inst["annotations"])
        assert sum(s[split]["occlusion_histogram"]["counts"]) == len(inst["annotations"])
