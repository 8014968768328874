"""`export --format instpifu`, read the way InstPIFu's `Front3D_Recon_Dataset.__getitem__` reads it
(dataset/front3d_recon_dataset.py of GAP-LAB-CUHK-SZ/InstPIFu, its steps written here, not imported): its
camera-frame samples must land on our amodal masks and its canonical samples inside the box."""

from __future__ import annotations

import json
import logging
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from front_render.cli import main
from front_render.core import masks
from front_render.core.objio import bounds
from front_render.core.paths import SPLITS, Layout
from front_render.export.instpifu_export import CLASSES, CV_TO_THEIRS, THEIRS
from front_render.render import workers

from .conftest import FAKE_WORKER
from .test_pan3d import real_pan3d  # noqa: F401 (a fixture: the trimmed real house under the preset)


@pytest.fixture(scope="module")
def instpifu_build(sample_data, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("instpifu") / "ds"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workers, "WORKER", FAKE_WORKER)
        assert main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                     "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "128x96",
                     "--samples", "1", "--views-per-house", "3"]) == 0
    assert main(["export", "--format", "instpifu", str(out)]) == 0
    return out


def _points(path: Path) -> np.ndarray:
    """Their read_obj_point."""
    return np.array([[float(x) for x in line.rstrip("\n").lstrip("v ").split(" ")[:3]] for line in path.open()])


def _their_item(root: Path, occ: Path, mode: str, task: str, obj: int, avg_size: np.ndarray, rng) -> dict:
    """Their __getitem__'s geometry for one (task, obj), ground-truth pose, before the torch transforms."""
    with open(root / "prepare_data" / mode / f"{task}.pkl", "rb") as f:
        seq = pickle.load(f)
    boxes = seq["boxes"]
    jid = boxes["jid"][obj]
    inside, outside = _points(occ / jid / "inside_points.obj"), _points(occ / jid / "outside_points.obj")
    samples = np.concatenate([inside[rng.choice(len(inside), 2048, replace=False)],
                              outside[rng.choice(len(outside), 2048, replace=False)]]) * boxes["scale"][obj]
    bbox_size = (boxes["size_reg"][obj] + 1) * avg_size[boxes["size_cls"][obj]]
    tran = boxes["tran_matrix"][obj].copy()
    tran[1, 3] = 0
    wrd2cam = seq["camera"]["wrd2cam_matrix"]
    K = seq["camera"]["K"].copy()
    K[0], K[1] = K[0] / 2, K[1] / 2
    cam = np.concatenate([samples, np.ones((len(samples), 1))], 1) @ (wrd2cam @ tran).T
    cam[:, 0:2] = -cam[:, 0:2]
    local = cam[:, :3] - boxes["cam_center"][obj]
    rot = wrd2cam[:3, :3] @ tran[:3, :3]
    local[:, 0:2] = -local[:, 0:2]
    canonical = local @ np.linalg.inv(rot).T / bbox_size * 2
    img = cam[:, :3] @ K.T
    return {"seq": seq, "canonical": canonical, "uv": img[:, :2] / img[:, 2:3], "bdb": boxes["bdb2D_pos"][obj] / 2,
            "jid": jid, "id": int(boxes["id"][obj]), "tran": boxes["tran_matrix"][obj], "wrd2cam": wrd2cam}


def _replay(out: Path) -> tuple[int, float]:
    """Every exported (task, obj) through their __getitem__: the pose is the annotation's (as the Mesh R-CNN
    and PAN3D exports have it), the 2D box is its amodal box, the inside samples lie in the box (to one cell
    of the solid) and land on its amodal mask. Returns the items and that share."""
    root, occ, ds = out / "instpifu", out / "occupancy", Layout(out)
    with open(root / "3dfuture-mean_size.pkl", "rb") as f:
        mean = pickle.load(f)
    avg_size = np.vstack([mean.get(c, np.ones(3)) for c in CLASSES])  # their bins.py: rows by label id
    rng = np.random.default_rng(0)
    hit = seen = items = 0
    for mode in SPLITS:
        if not (root / "split" / mode / "all.json").exists():
            continue
        amodal = {a["id"]: a for a in ds.load("amodal", mode)["annotations"]}
        for task, obj in json.loads((root / "split" / mode / "all.json").read_text()):
            it = _their_item(root, occ, mode, task, obj, avg_size, rng)
            a = amodal[it["id"]]
            h, w = it["seq"]["rgb_img"].shape[:2]
            placed = it["wrd2cam"] @ it["tran"] @ np.diag([*a["scale"], 1.0])
            assert np.allclose(placed, CV_TO_THEIRS @ np.array(a["object_to_camera"]), atol=1e-5)
            x, y, bw, bh = a["bbox"]
            assert np.allclose(it["bdb"], [x, y, x + bw, y + bh])
            mask = masks.decode(a["segmentation"])
            uv = np.round(it["uv"][:2048]).astype(int)  # the inside samples
            ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            hit += int(mask[uv[ok, 1], uv[ok, 0]].sum())
            seen += int(ok.sum())
            pitch = json.loads((occ / it["jid"] / "source.json").read_text())["pitch_m"]
            lo, hi = bounds(ds.future_root() / a["model"])
            tol = 2 * pitch / (hi - lo)  # a solid's cell reaches at most one cell past the model's box
            assert np.all(np.abs(it["canonical"][:2048]) <= 1 + tol + 1e-6)
            vis = np.array(Image.open(root / "mask" / f"{task}_{obj}.png"))
            assert vis.shape == (h, w) and set(np.unique(vis)) <= {0, 255}
            items += 1
    return items, hit / max(seen, 1)


def test_their_loader_puts_the_samples_on_our_amodal_masks_and_in_the_box(instpifu_build):
    items, share = _replay(instpifu_build)
    assert items >= 10 and share > 0.97, (items, share)  # 45 boxes, 98.0 %


def test_the_real_house_reads_the_same_way(real_pan3d, tmp_path):  # noqa: F811 (the fixture)
    """The trimmed real 3D-FRONT house (not watertight, two-layer ceilings, openings), its four in-room views."""
    out = tmp_path / "ds"
    shutil.copytree(real_pan3d.root, out, symlinks=True)
    assert main(["export", "--format", "instpifu", str(out)]) == 0
    items, share = _replay(out)
    assert items >= 6 and share > 0.95, (items, share)


def test_only_their_classes_on_the_floor_and_their_mean_sizes(instpifu_build):
    root, ds = instpifu_build / "instpifu", Layout(instpifu_build)
    rec = json.loads((root / "front-render.json").read_text())
    assert rec["classes"] == list(CLASSES) and not rec["left_out_models"]
    off_floor = 0
    for mode in SPLITS:
        images = {im["id"]: im for im in ds.load("amodal", mode)["images"]}
        for a in ds.load("amodal", mode)["annotations"]:
            o2w = np.array(images[a["image_id"]]["camera_to_world"]) @ np.array(a["object_to_camera"])
            off_floor += a["category_id"] in THEIRS and abs(o2w[1, 3]) > 0.01
    assert rec["left_out_off_the_floor"] == off_floor
    sizes: dict[int, list] = {}
    for a in ds.load("amodal", "train")["annotations"]:
        if a["category_id"] in THEIRS:
            lo, hi = bounds(ds.future_root() / a["model"])
            sizes.setdefault(THEIRS[a["category_id"]], []).append((hi - lo) * np.array(a["scale"]))
    with open(root / "3dfuture-mean_size.pkl", "rb") as f:
        mean = pickle.load(f)
    for c, rows in sizes.items():  # the sample houses' things all stand on the floor
        assert np.allclose(mean[CLASSES[c]], np.mean(rows, axis=0))
    for mode in SPLITS:
        for c in CLASSES:
            for task, obj in json.loads((root / "split" / mode / f"{c}.json").read_text()):
                with open(root / "prepare_data" / mode / f"{task}.pkl", "rb") as f:
                    assert CLASSES[pickle.load(f)["boxes"]["size_cls"][obj]] == c


def test_a_model_without_a_solid_is_left_out_with_its_things_and_named(instpifu_build, tmp_path, caplog):
    out = tmp_path / "ds"
    shutil.copytree(instpifu_build, out, symlinks=True)
    future = tmp_path / "future"
    shutil.copytree(Layout(out).future_root(), future)
    root = out / "instpifu"
    task, obj = json.loads((root / "split" / "train" / "all.json").read_text())[0]
    with open(root / "prepare_data" / "train" / f"{task}.pkl", "rb") as f:
        bad = pickle.load(f)["boxes"]["jid"][obj]
    (future / bad / "raw_model.obj").write_text("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n")
    shutil.rmtree(out / "occupancy" / bad)
    with caplog.at_level(logging.ERROR):
        assert main(["export", "--format", "instpifu", str(out), "--future", str(future)]) == 2
    assert any(bad in r.getMessage() and "no solid" in r.getMessage() for r in caplog.records)
    rec = json.loads((root / "front-render.json").read_text())
    assert [line.split(":")[0] for line in rec["left_out_models"]] == [bad]
    for mode in SPLITS:
        for task, obj in json.loads((root / "split" / mode / "all.json").read_text()):
            with open(root / "prepare_data" / mode / f"{task}.pkl", "rb") as f:
                assert pickle.load(f)["boxes"]["jid"][obj] != bad


# InstPIFu's object metric

def test_f_score_and_chamfer_as_their_formulas_by_hand():
    """Two point sets with known nearest distances: F at squared distance <= 0.002 in percent, chamfer
    the two mean squared distances added."""
    from front_render.evaluate.holistic_metrics import chamfer, f_score

    gt = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    pred = gt + np.array([[0.01, 0, 0], [0.01, 0, 0], [0.1, 0, 0], [0.1, 0, 0]])  # 2 near, 2 at 0.1
    # precision = recall = 50 % (0.1² = 0.01 > 0.002)
    assert f_score(pred, gt) == pytest.approx(50.0, abs=1e-6)
    assert chamfer(pred, gt) == pytest.approx(2 * np.mean([0.01**2, 0.01**2, 0.1**2, 0.1**2]))


def test_evaluate_aligns_a_moved_ground_truth_back_as_their_protocol_does(instpifu_build, tmp_path):
    """The watertight ground truth as prediction (in each box's canonical frame): F-score near 100. Moved
    by a similarity (shift 0.2, 20° about up, scale 1.1), their alignment brings it back near that score;
    scored unaligned it loses far more."""
    from front_render.core.objio import read_mesh
    from front_render.evaluate.evaluate import evaluate
    from front_render.evaluate.holistic_metrics import evaluate_objects

    ds = Layout(instpifu_build)
    root = instpifu_build / "instpifu"
    items = json.loads((root / "split" / "test" / "all.json").read_text())
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    move = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) * 1.1
    scores = {}
    for name, m, t in (("same", np.eye(3), 0.0), ("moved", move, 0.2)):
        folder = tmp_path / name
        folder.mkdir()
        for task, obj in items:
            with open(root / "prepare_data" / "test" / f"{task}.pkl", "rb") as f:
                jid = pickle.load(f)["boxes"]["jid"][obj]
            v, faces = read_mesh(instpifu_build / "occupancy" / jid / "watertight.obj")
            lo, hi = bounds(ds.future_root() / jid / "raw_model.obj")
            v = ((v - (lo + hi) / 2) / ((hi - lo) / 2)) @ m.T + [t, 0, 0]
            (folder / f"{task}_{obj}.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v)
                                                      + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces))
        r = evaluate(instpifu_build, None, "test", objects=folder)["objects"]
        assert r["objects"] == len(items) > 0 and r["missing"] == 0 and r["aligned"] is True
        scores[name] = r, evaluate_objects(ds, folder, align=False)
    (same, _), (moved, raw) = scores["same"], scores["moved"]
    assert same["f_score"] > 95 and same["chamfer"] < 1e-3
    assert moved["f_score"] > same["f_score"] - 15 and raw["f_score"] < same["f_score"] - 40, (moved, raw)
    assert main(["evaluate", str(instpifu_build), "--objects", str(tmp_path / "typo")]) == 2
    assert main(["evaluate", str(instpifu_build), "--objects", str(tmp_path)]) == 2  # no prediction in it
