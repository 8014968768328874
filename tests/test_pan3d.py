"""PAN3D on real cameras: `--preset pan3d`, the panoptic-reconstruction export in their released files, read
the way their current `Front3D.__getitem__` reads them and placed by their model's grid construction (both
written here from lib/data/datasets/front3d.py, lib/structures/frustum.py and lib/modeling/projection of
xheon/panoptic-reconstruction, not imported), and PRQ / RSQ / RRQ on synthetic volumes.

Builds run through tests/fake_worker.py (the pure tier: an Embree ray cast in the worker's raw-file
contract) on the sample houses' official cameras (21 fovs) and on the trimmed real 3D-FRONT house."""

from __future__ import annotations

import logging
import math
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from pycocotools.coco import COCO

from front_render.cli import build_parser, main
from front_render.consume.stats import compute
from front_render.consume.validate import validate
from front_render.core.exrio import read_depth
from front_render.core.image_files import rgb_to_id
from front_render.core.paths import SPLITS, Layout
from front_render.core.presets import PRESETS
from front_render.core.volume_grid import SparseVolume
from front_render.evaluate.reconstruction_quality import ReconstructionQuality, segments
from front_render.export.pan3d_export import pan3d_class
from front_render.load.cameras import CameraFile
from front_render.post.volume import DISTANCE_BOUND
from front_render.render import workers

from .conftest import FAKE_WORKER

F = 277.1281435  # their config's MODEL.PROJECTION.INTRINSIC at 320x240, principal point (159.5, 119.5)


def _build(out: Path, front: Path, future: Path, cameras: Path, *extra: str) -> int:
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workers, "WORKER", FAKE_WORKER)
        return main(["build", "--front", str(front), "--future", str(future), "--cameras", str(cameras),
                     "--out", str(out), "--samples", "1", "--keep-empty", *extra])


@pytest.fixture(scope="module")
def pan3d_build(sample_data, tmp_path_factory) -> Layout:
    out = tmp_path_factory.mktemp("pan3d") / "ds"
    assert _build(out, sample_data / "3D-FRONT", sample_data / "3D-FUTURE-model", sample_data / "camera_data.json",
                  "--preset", "pan3d", "--views-per-house", "2") == 0
    return Layout(out)


# in-room views at wide and narrow official fovs: the living room's furniture, the bedroom's void bed
REAL_CAMERAS = [([0.0, 1.3, 2.5], [0.0, 0.8, -1.0], 82.0), ([1.5, 1.2, -3.3], [-0.5, 0.6, -0.8], 60.0),
                ([-1.5, 1.4, 1.5], [0.5, 0.8, -2.0], 42.1), ([4.8, 1.4, 1.5], [3.6, 1.0, -2.0], 60.0)]


@pytest.fixture(scope="module")
def real_pan3d(tmp_path_factory) -> Layout:
    """The trimmed real 3D-FRONT house (tests/scenes.py), official-style cameras at 42-82°, under the preset."""
    from .scenes import trimmed_real_house

    root = tmp_path_factory.mktemp("real_pan3d")
    front, future, cams = trimmed_real_house(root, REAL_CAMERAS)
    assert _build(root / "out", front, future, cams, "--preset", "pan3d",
                  "--train-houses", "1", "--test-houses", "0", "--allow-empty-split") == 0
    return Layout(root / "out")


def _images(ds: Layout):
    for sp in SPLITS:
        if ds.annotations("instances", sp).exists():
            coco = COCO(str(ds.annotations("instances", sp)))
            for im in coco.dataset["images"]:
                yield sp, im, coco


# the preset

def test_the_preset_fills_what_is_unset_and_refuses_what_is_set_otherwise(caplog):
    a = build_parser().parse_args(["build", "--front", "f", "--future", "m", "--out", "o", "--preset", "pan3d"])
    PRESETS["pan3d"].apply(a)
    assert a.resolution == (320, 240) and a.volume and a.volume_grid == "pan3d" and a.volume_unseen == "drop"
    assert math.isclose(F, 120 / math.tan(math.radians(a.fov) / 2))  # their focal length at 240 rows
    assert a.camera_height == (0.75, 0.75) and a.camera_pitch[1] <= 0
    assert main(["build", "--front", "f", "--future", "m", "--out", "o", "--preset", "pan3d",
                 "--resolution", "64x48"]) == 2
    assert "--preset pan3d sets --resolution to 320x240; got 64x48" in caplog.text
    assert main(["post", "o", "--preset", "pan3d", "--volume-unseen", "instance"]) == 2
    assert "--volume-unseen to drop" in caplog.text


def test_the_preset_renders_the_official_poses_at_their_camera_and_3d_instances_are_2d_ones(pan3d_build,
                                                                                          sample_data):
    cams = CameraFile(sample_data / "camera_data.json")
    fovs = {v.fov_y for h in cams.houses for v in cams.views(h)}
    assert len(fovs) > 3  # the official cameras' fovs are many; the renders have one
    for _, im, _ in _images(pan3d_build):
        assert (im["width"], im["height"]) == (320, 240)
        assert np.allclose(im["K"], [[F, 0, 159.5], [0, F, 119.5], [0, 0, 1]], atol=1e-6)
        view = {v.index: v for v in cams.views(im["house_uid"])}[im["view_index"]]
        assert np.allclose(im["world_to_camera"], view.world_to_camera, atol=1e-9)
        rec = im["volume"]
        assert rec["grid"] == "pan3d" and rec["unseen"] == "drop" and rec["frustum_outside"] == 0.0
        assert all(t["visible"] for t in rec["things"])  # no thing no pixel sees is a 3D instance
    assert validate(pan3d_build.root).ok


def _beyond_the_limits(ds: Layout) -> dict[str, int]:
    """Frames PAN3D's count rule drops with every visible thing in the grid: those with a thing seen only
    beyond the depth limits (through a door, 6 m away), counted here from the depth and the masks."""
    out = dict.fromkeys(SPLITS, 0)
    for sp, im, coco in _images(ds):
        depth = read_depth(ds.root / im["depth_file"])
        lo, hi = im["volume"]["depth_range"]
        out[sp] += any(not ((z >= lo) & (z <= hi)).any() for a in coco.loadAnns(coco.getAnnIds(imgIds=im["id"]))
                       for z in [depth[coco.annToMask(a).astype(bool)]])
    return out


def test_stats_counts_the_frames_their_rule_drops_and_the_real_house_loses_none(pan3d_build, real_pan3d):
    stats = compute(pan3d_build.root)
    far = _beyond_the_limits(pan3d_build)
    assert all(stats[sp]["pan3d_frames_dropped"] == far[sp] for sp in SPLITS)
    real = compute(real_pan3d.root)
    assert real["train"]["images"] == len(REAL_CAMERAS) and real["train"]["thing_instances"] >= 6
    assert real["train"]["pan3d_frames_dropped"] == 0
    assert validate(real_pan3d.root).ok


# the export, read as their current loader reads it

def _their_camera2frustum(width: int = 160, height: int = 120) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Their depth intrinsic (adjust_intrinsic of the 320x240 one to 160x120), their camera2frustum
    (frustum corners through pixel coordinates 0..160, 0..120 at 0.4 and 6 m, min / 0.03) and their
    padding ((256 - ceil(max - min)) // 2)."""
    K = np.array([[F * 160 / 320, 0, 159.5 * 159 / 319], [0, F * 120 / 240, 119.5 * 119 / 239], [0, 0, 1]])
    corners = np.array([np.linalg.inv(K) @ [u * z, v * z, z] for z in (0.4, 6.0) for u in (0, width)
                        for v in (0, height)]) / 0.03
    dims = np.ceil(corners.max(0) - corners.min(0))
    return K, -corners.min(0), (256 - dims) // 2


def _their_sample(root: Path, name: str) -> dict[str, np.ndarray]:
    """What their __getitem__ loads for one sample, before its torch transforms."""
    scene, key = name.split("/")
    d = root / scene
    seg3d = np.copy(np.flip(np.load(d / f"segmentation_{key}.mapped.npz")["data"], axis=[1, 2]))
    return {"color": np.array(Image.open(d / f"rgb_{key}.png", formats=["PNG"])),
            "depth": read_depth(d / f"depth_{key}.exr")[::-1, ::-1].copy(),
            "segmap": np.load(d / f"segmap_{key}.mapped.npz")["data"],
            "geometry": np.ascontiguousarray(np.flip(np.load(d / f"geometry_{key}.npz")["data"], axis=[0, 1])),
            "semantic3d": seg3d[0], "instance3d": seg3d[1],
            "weighting": np.copy(np.flip(np.load(d / f"weighting_{key}.npz")["data"], axis=[0, 1])),
            "frustum_mask": np.load(root / "frustum_mask.npz")["mask"]}


def test_the_export_reads_with_their_current_loader_and_lands_on_their_grid(pan3d_build, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(pan3d_build.root, out, symlinks=True)
    assert main(["export", "--format", "panoptic-reconstruction", str(out)]) == 0
    root = out / "panoptic_reconstruction"
    names = [n for sp in SPLITS for n in (root / f"{sp}.txt").read_text().split()]
    images = {f"{im['house_uid']}/{im['view_index']:04d}": (sp, im, coco) for sp, im, coco in _images(Layout(out))}
    assert sorted(names) == sorted(images) and len(names) >= 4
    Kd, offset, pad = _their_camera2frustum()
    assert np.allclose(offset, [114.7484, 85.8808, -13.3333], atol=1e-3)  # their issue 16
    far, points = 0, 0
    for name in names:
        sp, im, coco = images[name]
        s = _their_sample(root, name)
        stem = Path(im["file_name"]).stem
        assert s["color"].shape == (240, 320, 3) and s["segmap"].shape == (240, 320, 2)
        assert s["geometry"].shape == s["weighting"].shape == s["frustum_mask"].shape == (256, 256, 256)
        assert np.array_equal(s["depth"], read_depth(out / im["depth_file"]))
        assert s["weighting"].min() == 1.0 and s["frustum_mask"].dtype == bool
        # their projection: the depth at 160x120 (nearest), unprojected with their depth intrinsic, floor()ed
        small = np.array(Image.fromarray(s["depth"]).resize((160, 120), Image.NEAREST))
        ids = rgb_to_id(np.array(Image.open(out / "panoptic" / sp / f"{stem}.png").convert("RGB")))
        labelled = np.array(Image.fromarray(ids.astype(np.int32)).resize((160, 120), Image.NEAREST)) != 0
        rows, cols = np.nonzero((small >= 0.4 + 0.03) & (small <= 6.0 - 0.03) & labelled)  # void: not in the grid
        z = small[rows, cols].astype(np.float64)
        pts = np.column_stack([cols * z, rows * z, z]) @ np.linalg.inv(Kd).T
        ijk = np.floor(pts / 0.03 + offset + pad).astype(int)
        in_mask = s["frustum_mask"][tuple(ijk.T)]
        assert in_mask.mean() > 0.97  # the others: points at the image's sides, in voxels centred outside it
        ijk = ijk[in_mask]
        # each surface point's voxel is within half a diagonal (plus our bound, plus the nearest pixel's
        # half-pixel) of a surface: the geometry is where their model puts the image's points
        d = s["geometry"][tuple(ijk.T)]
        far += int((d > math.sqrt(3) / 2 + DISTANCE_BOUND + 0.5).sum())
        points += len(d)
        # 2D and 3D instances: the same numbers, each thing's voxels carrying its 2D number and class
        n2d = set(np.unique(s["segmap"][..., 1]).tolist()) - {0}
        n3d = set(np.unique(s["instance3d"]).tolist()) - {0}
        assert n2d == n3d
        for t in im["volume"]["things"]:
            number = set(np.unique(s["segmap"][..., 1][ids == t["segment_id"]]).tolist())
            assert len(number) == 1 and number <= n3d
            assert set(np.unique(s["semantic3d"][s["instance3d"] == number.pop()]).tolist()) == {
                pan3d_class(t["category_id"])}
    assert points > 10_000 and far / points < 0.002, (far, points)


def test_the_first_layout_still_reads_with_their_first_loader(pan3d_build, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(pan3d_build.root, out, symlinks=True)
    assert main(["export", "--format", "panoptic-reconstruction", "--pan3d-files", "first", str(out)]) == 0
    root = out / "panoptic_reconstruction"
    name = (root / "train.txt").read_text().split()[0]
    scene, key = name.split("/")
    _, im, _ = next(x for x in _images(Layout(out)) if f"{x[1]['house_uid']}/{x[1]['view_index']:04d}" == name)
    vol = SparseVolume.load(out / im["volume"]["file"])
    dims, loc, values = _read_sparse(root / scene / f"geometry_{key}.df", "<f4")
    assert dims == (256, 256, 256) and np.array_equal(loc, vol.locations) and np.array_equal(values, vol.distance)
    _, loc, seg = _read_sparse(root / scene / f"segmentation_{key}.mapped.sem", "<u4")
    near = vol.distance < 3
    assert np.array_equal(loc, vol.locations[near])
    assert np.array_equal(seg // 1000, [pan3d_class(int(c)) for c in vol.semantic[near]])
    assert np.load(root / scene / f"segmap_{key}.mapped.npz").shape == (240, 320, 2)  # a bare .npy, as it read


def _read_sparse(path: Path, value: str):
    """Their first loader's sparse format (lib/data/io.py at 125b06d): three uint64 dims, a uint64 count,
    uint32 x, y, z per voxel, then the values."""
    raw = path.read_bytes()
    dims = struct.unpack("<3Q", raw[:24])
    (n,) = struct.unpack("<Q", raw[24:32])
    assert len(raw) == 32 + 16 * n
    return dims, np.frombuffer(raw, "<u4", 3 * n, 32).reshape(n, 3).astype(int), np.frombuffer(raw, value, n, 32 + 12 * n)


def test_a_build_at_another_camera_is_refused_in_one_line_naming_the_preset(sample_data, tmp_path, caplog):
    out = tmp_path / "ds"
    assert _build(out, sample_data / "3D-FRONT", sample_data / "3D-FUTURE-model", sample_data / "camera_data.json",
                  "--resolution", "48x36", "--views-per-house", "1", "--volume", "--volume-size", "32") == 0
    caplog.clear()
    with caplog.at_level(logging.ERROR):
        assert main(["export", "--format", "panoptic-reconstruction", str(out)]) == 2
    (line,) = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert "not at PAN3D's camera and grid" in line and "--preset pan3d" in line and "\n" not in line
    assert not (out / "panoptic_reconstruction").exists()


# PRQ / RSQ / RRQ

def _box(lo, hi, n=24) -> np.ndarray:
    m = np.zeros((n,) * 3, bool)
    m[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
    return m


def _scene(shift: int = 0) -> dict[str, np.ndarray]:
    """A floor, a wall, a bed (class 2) and a chair (class 3) as surface voxels in a 24³ grid."""
    n = 24
    sem, inst = np.zeros((n,) * 3, np.int64), np.zeros((n,) * 3, np.int64)
    sem[:, :, 0] = 11
    sem[0, :, 1:] = 10
    bed, chair = _box((4 + shift, 4, 2), (10 + shift, 12, 5)), _box((14, 14 + shift, 2), (18, 18 + shift, 7))
    sem[bed], inst[bed] = 2, 5
    sem[chair], inst[chair] = 3, 9
    dist = np.where(sem > 0, 0.0, 12.0)
    return {"distance": dist, "instance": inst, "semantic": sem}


def test_prq_is_one_for_a_perfect_prediction_and_less_for_a_shifted_one():
    fm = np.ones((24,) * 3, bool)
    gt = segments(**_scene(), frustum=fm)
    assert [c for _, c in gt] == [2, 3, 10, 11]  # things by id, then wall, floor
    m = ReconstructionQuality()
    m.add(segments(**_scene(), frustum=fm), gt)
    r = m.summary()
    assert r["prq"] == r["rsq"] == r["rrq"] == 1.0 and r["classes"] == 4
    m = ReconstructionQuality()
    m.add(segments(**_scene(shift=2), frustum=fm), gt)
    r = m.summary()
    assert r["prq_stuff"] == 1.0 and r["prq_thing"] < 1.0 and r["rrq_thing"] == 1.0  # still matched, less IoU


def test_prq_counts_as_their_metric_a_hand_made_case():
    """Their rule by hand: the bed predicted as a sofa is an FN of beds and an FP of sofas; the chair one
    voxel off matches with the IoU of its thickened boxes (their 0..2 offsets grow [lo, hi) to [lo, hi + 2):
    6 x 6 x 7 voxels, overlapping in 5 x 6 x 7); a lamp nobody has is an FP of a class without ground truth,
    left out of the means as their reduce leaves it."""
    fm = np.ones((24,) * 3, bool)
    pred = _scene()
    pred["semantic"][pred["instance"] == 5] = 4
    chair = pred["instance"] == 9
    pred["semantic"][chair], pred["instance"][chair] = 0, 0
    moved = np.roll(chair, 1, axis=0)
    pred["semantic"][moved], pred["instance"][moved], pred["distance"][moved] = 3, 9, 0.0
    lamp = _box((20, 2, 20), (22, 4, 22))
    pred["semantic"][lamp], pred["instance"][lamp], pred["distance"][lamp] = 8, 30, 0.0
    m = ReconstructionQuality()
    m.add(segments(**pred, frustum=fm), segments(**_scene(), frustum=fm))
    r = m.summary()
    per = r["per_class"]
    assert set(per) == {"2", "3", "10", "11"}  # classes with ground truth only
    assert per["2"] == {"prq": 0.0, "rsq": 0.0, "rrq": 0.0, "n": 1}
    iou = (5 * 6 * 7) / (7 * 6 * 7)
    assert per["3"] == pytest.approx({"prq": iou, "rsq": iou, "rrq": 1.0, "n": 1})
    assert per["10"]["prq"] == per["11"]["prq"] == 1.0
    assert r["prq"] == pytest.approx((iou + 2) / 4) and r["prq_thing"] == pytest.approx(iou / 2)
    assert r["rrq_thing"] == pytest.approx(1 / 2) and r["prq_stuff"] == 1.0


def test_evaluate_reports_prq_for_predicted_volumes(pan3d_build, tmp_path):
    """The build's own volumes as predictions score 1; moved 3 voxels, less."""
    from front_render.evaluate.evaluate import evaluate

    ds = pan3d_build
    to_pan3d = np.vectorize(lambda c: pan3d_class(int(c)) if c else 0, otypes=[np.int64])
    for shift, folder in ((0, tmp_path / "same"), (3, tmp_path / "moved")):
        folder.mkdir()
        for im in ds.load("instances", "test")["images"]:
            rec = im["volume"]
            g = SparseVolume.load(ds.root / rec["file"]).grids(rec, im["K"], im["width"], im["height"])
            np.savez(folder / f"{Path(im['file_name']).stem}.npz", distance=np.roll(g["distance"], shift, 0),
                     instance=np.roll(g["instance"], shift, 0), semantic=np.roll(to_pan3d(g["semantic"]), shift, 0))
        r = evaluate(ds.root, None, "test", volumes=folder)["reconstruction"]
        if shift == 0:
            assert r["prq"] == r["rsq"] == r["rrq"] == 1.0 and r["classes"] >= 3
        else:
            assert r["prq"] < 0.9 and r["rsq"] < 0.9
