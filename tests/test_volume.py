"""`--volume`: PAN3D's frustum grid, checked against what was rendered and computed another way.

Distances against trimesh's closest point on the triangles the job placed (read here from the raw job and
the OBJs, not through volume.py); 2D and 3D instances against the depth and masks of every view; the
grid's construction against PAN3D's own formula (the export and the preset: tests/test_pan3d.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pycocotools.coco import COCO

from front_render.cli import main
from front_render.consume.dataset import FrontPanoptic3D
from front_render.consume.validate import validate
from front_render.core import categories
from front_render.core.conventions import FRONT_TO_BLENDER
from front_render.core.exrio import read_depth
from front_render.core.paths import SPLITS, Layout
from front_render.core.volume_grid import (
    SparseVolume,
    VolumeSettings,
    for_view,
    frustum_mask,
    frustum_outside,
    grid_to_camera,
    in_frustum,
    settings_of,
)
from front_render.post.volume import DISTANCE_BOUND, LATTICE_BOUND, SPACING, lattice

from .conftest import FAKE_WORKER, renders, reseal

PAN3D_K = np.array([[277.1281435, 0, 159.5], [0, 277.1281435, 119.5], [0, 0, 1]])


# pure: the grid, the file, the lattice

def test_the_grid_is_pan3ds_model_grid_their_camera2frustum_plus_padding():
    """Their maintainer's camera2grid at PAN3D's K (their issue 16: scale 1/0.03, offsets 114.7484, 85.8808,
    -13.3333 voxels, from compute_camera2frustum_transform over the 160x120 depth intrinsics) plus their
    padding to 256 ((256 - dims) // 2 for a 231 x 174 x 187 box); a point lies in voxel floor(grid coords).
    Our voxel of a camera point (nearest centre) is theirs for every point."""
    s = VolumeSettings()
    g2c = grid_to_camera(PAN3D_K, 320, 240, s)
    camera2grid = np.array([[33.3333, 0, 0, 114.7484], [0, 33.3333, 0, 85.8808], [0, 0, 33.3333, -13.3333]])
    pad = np.array([(256 - 231) // 2, (256 - 174) // 2, (256 - 187) // 2])
    assert np.allclose(g2c[:3, :3], np.eye(3) * 0.03)
    assert np.allclose(np.linalg.inv(g2c)[:3, 3] + 0.5, camera2grid[:, 3] + pad, atol=1e-3)
    rng = np.random.default_rng(1)
    pts = rng.uniform([-3, -2, 0.4], [3, 2, 6], (20000, 3))
    theirs = np.floor(pts @ (np.eye(3) / 0.03).T + camera2grid[:, 3] + pad)
    ours = np.floor((pts - g2c[:3, 3]) / 0.03 + 0.5)
    assert (theirs == ours).all(1).mean() > 0.999  # their 4-digit offsets leave a point within 1e-4 of a face
    fm = frustum_mask(PAN3D_K, 320, 240, s)
    ijk = np.argwhere(fm)
    centres = ijk * 0.03 + g2c[:3, 3]
    assert in_frustum(centres, PAN3D_K, 320, 240, s).all()
    assert centres[:, 2].min() >= 0.4 and centres[:, 2].max() <= 6.0
    assert ijk.min() >= 0 and ijk.max() <= 255 and 2_000_000 < len(ijk) < 4_000_000
    assert for_view(s, PAN3D_K, 320, 240) == s and frustum_outside(PAN3D_K, 320, 240, s) == 0.0  # fit = theirs


def _camera(vfov_deg: float, width: int = 320, height: int = 240) -> np.ndarray:
    f = height / 2 / np.tan(np.radians(vfov_deg) / 2)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])


def _outside_by_voxels(K, s: VolumeSettings, width: int = 320, height: int = 240) -> float:
    """1 - (the frustum voxels the grid holds x voxel³) / the frustum's exact volume (W H / (fx fy) (b³ - a³) / 3):
    frustum_outside computed another way, up to the voxelisation of the frustum's faces."""
    exact = width * height / (K[0, 0] * K[1, 1]) * (s.depth_max**3 - s.depth_min**3) / 3
    return 1 - frustum_mask(K, width, height, s).sum() * s.voxel_size**3 / exact


@pytest.mark.parametrize("vfov", [42.0, 46.83, 60.0, 72.0, 87.0])  # real 3D-FRONT cameras span 42-87°
def test_the_fit_grid_holds_every_real_cameras_frustum_and_pan3ds_keeps_their_voxel(vfov):
    K = _camera(vfov)
    pan3d = VolumeSettings(grid="pan3d")
    fit = for_view(VolumeSettings(), K, 320, 240)
    assert for_view(fit, K, 320, 240) == fit  # a view's own settings give themselves back
    assert settings_of({"size": fit.size, "voxel_size": fit.voxel_size, "truncation": fit.truncation,
                        "depth_range": [fit.depth_min, fit.depth_max], "grid": fit.grid}) == fit
    assert frustum_outside(K, 320, 240, fit) == 0.0
    assert abs(_outside_by_voxels(K, fit)) < 0.02
    cut = frustum_outside(K, 320, 240, pan3d)
    assert abs(cut - _outside_by_voxels(K, pan3d)) < 0.02
    if vfov <= 46.83:  # PAN3D's own intrinsics: their 3 cm grid, nothing cut
        assert fit.voxel_size == 0.03 and cut == 0.0
    else:
        assert fit.voxel_size > 0.03 and cut > 0.02
    if vfov == 87.0:
        assert cut > 0.3  # the 31-38 % the issue measured on the widest official views


def test_a_volume_file_keeps_its_voxels_and_distances_within_a_32nd_of_a_voxel(tmp_path):
    rng = np.random.default_rng(0)
    flat = rng.choice(64**3, 5000, replace=False)
    loc = np.stack(np.unravel_index(flat, (64,) * 3), 1)
    vol = SparseVolume(loc, rng.uniform(0, 12, 5000).astype(np.float32), rng.integers(1, 38, 5000).astype(np.uint8),
                       rng.integers(0, 300, 5000).astype(np.uint16))
    vol.save(tmp_path / "v.npz", 64, 12.0)
    back = SparseVolume.load(tmp_path / "v.npz")
    order = np.argsort(flat)
    assert np.array_equal(back.locations, loc[order])
    assert np.abs(back.distance - vol.distance[order]).max() <= 1 / 32 + 1e-6
    assert np.array_equal(back.semantic, vol.semantic[order]) and np.array_equal(back.segment, vol.segment[order])


def test_every_point_of_a_triangle_is_near_a_lattice_point():
    """The bound the distances rest on: no surface point farther than LATTICE_BOUND (longest sub-edge / √3,
    0.46 voxel) from a sample, slivers and huge triangles included."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(1)
    tris = np.concatenate([rng.uniform(-1, 1, (40, 3, 3)), [[[0, 0, 0], [3, 0, 0], [0, 0.01, 0]]]])
    spacing = SPACING * 0.03
    pts, owner = lattice(tris, spacing)
    assert set(owner) == set(range(len(tris)))
    w = rng.dirichlet([1, 1, 1], (len(tris), 200))
    probe = np.einsum("tkc,tcd->tkd", w, tris).reshape(-1, 3)
    d, _ = cKDTree(pts).query(probe)
    assert d.max() <= LATTICE_BOUND * 0.03 + 1e-9


# a build with --volume

@pytest.fixture(scope="module")
@renders
def volume_build(sample_data, tmp_path_factory) -> Layout:
    out = tmp_path_factory.mktemp("volume") / "out"
    """The sample houses (real-style: openings of several mesh types, two-layer ceilings, shared models) with
    sampled cameras (one intrinsic for all, as PAN3D's loader needs), 64x48, 1 spp, PAN3D's grid."""
    assert main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                 "--views-per-room", "1", "--out", str(out), "--resolution", "64x48",
                 "--samples", "1", "--views-per-house", "2", "--volume"]) == 0
    return Layout(out)


REAL_CAMERAS = [([4.8, 1.4, 1.5], [3.6, 1.0, -2.0]), ([0.0, 1.4, 5.5], [0.0, 1.0, 0.0])]  # its two rooms


@pytest.fixture(scope="module")
@renders
def real_volume_build(tmp_path_factory) -> Layout:
    """The trimmed real 3D-FRONT house (tests/scenes.py) with a camera in each room, 48x36, with
    `--classes extended` (door and window surfaces carry their classes in the grid)."""
    from .scenes import trimmed_real_house

    root = tmp_path_factory.mktemp("real_volume")
    trimmed_real_house(root, [(pos, target, 60.0) for pos, target in REAL_CAMERAS])
    assert main(["build", "--front", str(root / "front"), "--future", str(root / "future"), "--cameras",
                 str(root / "cams.json"), "--out", str(root / "out"), "--resolution", "48x36", "--samples", "1",
                 "--volume", "--keep-empty", "--classes", "extended"]) == 0
    return Layout(root / "out")


BUILDS = ["volume_build", "real_volume_build"]


def _future(ds: Layout) -> Path:
    return Path(json.loads(ds.dataset_info.read_text())["config"]["future_root"])


def _images(ds: Layout):
    for sp in SPLITS:
        if not ds.annotations("instances", sp).exists():
            continue
        coco = COCO(str(ds.annotations("instances", sp)))
        pan = {a["image_id"]: a for a in json.loads(ds.annotations("panoptic", sp).read_text())["annotations"]}
        for im in coco.dataset["images"]:
            yield sp, im, coco.loadAnns(coco.getAnnIds(imgIds=im["id"])), pan[im["id"]]


@pytest.mark.render
@pytest.mark.parametrize("build", BUILDS)
def test_every_view_agrees_in_2d_and_3d_so_no_frame_is_thrown_away(build, request):
    """PAN3D dropped 32 % of its frames because 2D and 3D instances disagreed. Here, per view: every thing
    whose visible pixels (by their depth) lie in the grid has voxels under its annotation id, every thing
    the volume marks visible is an annotation of the image, and the others are in no annotation file. (A
    thing seen only where the grid is cut, its hidden part inside, is visible in both.)"""
    volume_build = request.getfixturevalue(build)
    ann_ids = {a["id"] for _, _, anns, _ in _images(volume_build) for a in anns}
    disagree, views = 0, 0
    for sp, im, anns, _ in _images(volume_build):
        rec = im["volume"]
        s = settings_of(rec)
        K, g2c = np.array(im["K"]), np.array(rec["grid_to_camera"])
        depth = read_depth(volume_build.root / im["depth_file"])
        in_2d = set()
        for a in anns:
            rows, cols = np.nonzero(_coco(volume_build, sp).annToMask(a).astype(bool) & (depth > 0))
            z = depth[rows, cols]
            pts = np.column_stack([cols * z, rows * z, z]) @ np.linalg.inv(K).T
            ijk = np.floor((pts - g2c[:3, 3]) / s.voxel_size + 0.5)
            centres = ijk * s.voxel_size + g2c[:3, 3]  # the voxels a pixel's point falls in, if in the frustum
            if (np.all((ijk >= 0) & (ijk < s.size), 1) & in_frustum(centres, K, im["width"], im["height"], s)).any():
                in_2d.add(a["id"])
        in_3d = {t["id"] for t in rec["things"] if t["visible"]}
        unseen = {t["id"] for t in rec["things"] if not t["visible"]}
        views += 1
        disagree += not (in_2d <= in_3d <= {a["id"] for a in anns})
        assert not unseen & ann_ids
    assert views >= 2 and disagree == 0


_COCOS: dict = {}


def _coco(ds: Layout, sp: str) -> COCO:
    key = (str(ds.root), sp)
    if key not in _COCOS:
        _COCOS[key] = COCO(str(ds.annotations("instances", sp)))
    return _COCOS[key]


def _triangles_of(ds: Layout, house: str, future: Path, classes: set[int]):
    """The job's labelled triangles in the world frame, read here: stuff from job.json, things as their
    OBJ placed by object_to_world (trimesh's loader, not ours)."""
    job = json.loads(ds.raw(house).job.read_text())
    tris, labels = [], []
    for m in job["stuff"]:
        if m["category_id"] in classes:
            v = np.array(m["vertices"]).reshape(-1, 3) @ FRONT_TO_BLENDER[:3, :3]
            t = v[np.array(m["faces"]).reshape(-1, 3)]
            tris.append(t)
            labels.append(np.full(len(t), m["category_id"]))
    for inst in job["instances"]:
        if inst["thing"]:
            mesh = trimesh.load(future / inst["model"], force="mesh", process=False)
            mesh.apply_transform(np.array(inst["object_to_world"]))
            tris.append(mesh.triangles)
            labels.append(np.full(len(mesh.faces), inst["category_id"]))
    return np.concatenate(tris), np.concatenate(labels)


@pytest.mark.render
@pytest.mark.parametrize("build", BUILDS)
def test_distances_and_labels_agree_with_trimesh_closest_points(build, request):
    volume_build = request.getfixturevalue(build)
    worst, checked, mislabelled = 0.0, 0, 0
    stuff = set(categories.stuff_ids(json.loads(volume_build.dataset_info.read_text())["config"]["classes"]))
    for _, im, _, _ in list(_images(volume_build))[:3]:
        rec = im["volume"]
        s = settings_of(rec)
        tris, labels = _triangles_of(volume_build, im["house_uid"], _future(volume_build), stuff)
        w2c = np.array(im["world_to_camera"])
        cam = tris @ w2c[:3, :3].T + w2c[:3, 3]
        mesh = trimesh.Trimesh(cam.reshape(-1, 3), np.arange(len(cam) * 3).reshape(-1, 3), process=False)
        vol = SparseVolume.load(volume_build.root / rec["file"])
        pick = np.random.default_rng(0).choice(len(vol.distance), min(3000, len(vol.distance)), replace=False)
        centres = vol.locations[pick] * s.voxel_size + np.array(rec["grid_to_camera"])[:3, 3]
        closest, dist, tri = trimesh.proximity.closest_point(mesh, centres)
        keep = in_frustum(closest, np.array(im["K"]), im["width"], im["height"], s)  # the clipped surface's own
        err = np.abs(vol.distance[pick] - dist / s.voxel_size)[keep]
        worst = max(worst, float(err.max()))
        checked += int(keep.sum())
        wrong = keep & (labels[tri] != vol.semantic[pick])
        for k in np.flatnonzero(wrong):  # a tie between two surfaces: ours must be as near, within the error
            own = trimesh.Trimesh(cam[labels == vol.semantic[pick][k]].reshape(-1, 3),
                                  np.arange(int((labels == vol.semantic[pick][k]).sum()) * 3).reshape(-1, 3),
                                  process=False)
            d_own = trimesh.proximity.closest_point(own, centres[k:k + 1])[1][0]
            mislabelled += (d_own - dist[k]) / s.voxel_size > 0.5
    assert checked > 2000 and worst <= DISTANCE_BOUND, (checked, worst)  # the one bound the docs state
    assert mislabelled == 0


@pytest.mark.render
@pytest.mark.parametrize("build", BUILDS)
def test_validate_checks_the_volume_and_catches_a_swapped_thing(build, request, tmp_path):
    volume_build = request.getfixturevalue(build)
    out = tmp_path / "ds"
    shutil.copytree(volume_build.root, out, symlinks=True)
    assert main(["validate", str(out)]) == 0
    ds = Layout(out)
    im = max((im for _, im, _, _ in _images(ds)), key=lambda im: len(im["volume"]["things"]))
    rec = im["volume"]
    vol = SparseVolume.load(out / rec["file"])
    things = [t["segment_id"] for t in rec["things"]]
    a, b = things[0], things[1] if len(things) > 1 else 999
    vol.segment[vol.segment == a] = b  # thing a's voxels now claim to be thing b (or one of no record)
    vol.save(out / rec["file"], rec["size"], rec["truncation"])
    reseal(out, out / rec["file"])  # the volume's own check must find it, not only the manifest
    rep = validate(out)
    assert rep.checks["volume"].failures and not rep.checks["manifest"].failures


def test_the_reader_gives_dense_grids_with_annotation_ids(volume_build):
    d = FrontPanoptic3D(volume_build.root, "train")
    r = d[0]
    g = r.volume()
    assert g["distance"].shape == (256, 256, 256) and g["frustum_mask"].dtype == bool
    ids = {t["id"] for t in r.volume_record["things"]}
    assert set(np.unique(g["instance"]).tolist()) - {0} == ids
    visible = {t["id"] for t in r.volume_record["things"] if t["visible"]}
    assert visible <= {x.id for x in r.instances}
    assert "volume_instance" not in d.torch()[0]  # the grids only when asked for
    sample = FrontPanoptic3D(volume_build.root, "train", fields=("volume",)).torch()[0]
    assert sample["volume_instance"].shape == (256, 256, 256) and sample["volume_frustum_mask"].any()


def test_post_reuses_grids_of_the_same_settings_and_drops_them_without_volume(volume_build, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(volume_build.root, out, symlinks=True)
    files = sorted((out / "volume").rglob("*.npz"))
    before = {p: p.stat().st_mtime_ns for p in files}
    assert main(["post", str(out), "--volume"]) == 0
    assert {p: p.stat().st_mtime_ns for p in files} == before, "the same settings computed the grids again"
    assert main(["post", str(out), "--volume", "--volume-truncation", "4"]) == 0
    im = json.loads((out / "annotations" / "instances_train.json").read_text())["images"][0]
    assert im["volume"]["truncation"] == 4.0
    assert SparseVolume.load(out / im["volume"]["file"]).distance.max() <= 4.0 + 1 / 32
    assert main(["post", str(out)]) == 0
    assert not list(out.glob("volume/*/*.npz"))
    assert "volume" not in json.loads((out / "annotations" / "instances_train.json").read_text())["images"][0]
    assert main(["validate", str(out)]) == 0


@pytest.fixture(scope="module")
def fake_volume(sample_data, tmp_path_factory):
    """The sample houses (their cameras: 21 fovs) through tests/fake_worker.py, a 32³ grid: 3 cm voxels hold
    less than a metre of any frustum."""
    from front_render.render import workers

    out = tmp_path_factory.mktemp("fake_volume") / "ds"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workers, "WORKER", FAKE_WORKER)
        assert main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                     "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "48x36",
                     "--samples", "1", "--views-per-house", "2", "--volume", "--volume-size", "32"]) == 0
    return out


def test_validate_fails_visible_things_a_grid_leaves_out_and_the_fit_grid_leaves_none(fake_volume):
    from front_render.consume.stats import compute

    records = {sp: [im["volume"] for s, im, _, _ in _images(Layout(fake_volume)) if s == sp] for sp in SPLITS}
    assert all(r["grid"] == "fit" and r["frustum_outside"] == 0 and r["voxel_size"] > 0.03
               for rs in records.values() for r in rs)
    rep = validate(fake_volume)
    assert rep.ok, rep.as_dict()
    # every visible thing has voxels (validate), so PAN3D's count rule drops exactly the frames with an unseen one
    stats = compute(fake_volume)
    for sp, rs in records.items():
        assert stats[sp]["pan3d_frames_dropped"] == sum(any(not t["visible"] for t in r["things"]) for r in rs)
    assert sum(stats[sp]["pan3d_frames_dropped"] for sp in SPLITS) > 0  # the sample houses have unseen things
    assert main(["post", str(fake_volume), "--volume", "--volume-size", "32", "--volume-grid", "pan3d"]) == 0
    records = [im["volume"] for sp, im, _, _ in _images(Layout(fake_volume))]
    assert all(r["grid"] == "pan3d" and r["voxel_size"] == 0.03 and r["frustum_outside"] > 0.5 for r in records)
    rep = validate(fake_volume)
    failures = rep.as_dict()["volume"]["examples"]
    assert not rep.ok and any("between the depth limits but no voxels" in f and "of the frustum out" in f
                              for f in failures), failures


def test_volume_settings_without_volume_are_an_error_not_ignored(tmp_path, caplog):
    assert main(["post", str(tmp_path), "--volume-size", "64"]) == 2
    assert "only with --volume" in caplog.text
