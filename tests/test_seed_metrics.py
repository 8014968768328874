"""The seed's metrics on hand-made cases (pure tier): Mesh R-CNN's AP protocol, its mesh F1, PQ against
panopticapi's own pq_compute, depth errors, and every COCO segmentation form evaluate accepts."""

import json

import numpy as np
import pytest
from PIL import Image
from pycocotools import mask as mask_utils

from front_render.core import masks
from front_render.core.errors import InputError
from front_render.evaluate import depth_metrics, shape_metrics
from front_render.evaluate.evaluate import to_rle
from front_render.evaluate.panoptic_quality import PQStat
from front_render.evaluate.seed_metrics import Detection, Truth, ap50, voc_ap


def _mask(h, w, x0, y0, x1, y1):
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


def _truth(i, img, cat, box, usable=True, crowd=False):
    return Truth(i, img, cat, box, masks.encode(_mask(40, 40, *map(int, box))), usable, crowd)


def _det(i, img, cat, score, box):
    return Detection(i, img, cat, score, box, masks.encode(_mask(40, 40, *map(int, box))))


def test_voc_ap_is_the_area_under_the_precision_envelope():
    # hits ranked: T F T, 2 positives -> recall steps at 1/2 (precision 1) and 1 (precision 2/3)
    assert voc_ap([True, False, True], 2) == pytest.approx(0.5 * 1 + 0.5 * 2 / 3)
    assert voc_ap([True, True], 4) == pytest.approx(0.5)
    assert voc_ap([], 3) == 0.0


def test_filtered_wrong_class_and_double_detections_follow_mesh_rcnn():
    truths = [_truth(1, 1, 5, (0, 0, 20, 20)), _truth(2, 1, 5, (20, 20, 40, 40), usable=False)]
    dets = [_det(0, 1, 5, 0.9, (0, 0, 20, 20)),     # hit on thing 1
            _det(1, 1, 5, 0.8, (0, 0, 20, 20)),     # a second detection of thing 1: a false positive
            _det(2, 1, 7, 0.7, (20, 20, 40, 40)),   # overlaps thing 2 but the wrong class: false positive of class 7
            _det(3, 1, 5, 0.6, (30, 0, 40, 6))]     # overlaps nothing (IoU <= 0.3): dropped, not a false positive
    ap = ap50(truths, dets, mesh_f1=lambda d, t: 1.0)
    assert ap["box"] == {5: pytest.approx(0.5)}  # ranked T F, 2 positives: (1/2)·1
    assert ap["mask"] == ap["box"]
    # mesh: only thing 1 is a positive; det 1 is a false positive, thing 2 (not usable) is nobody's miss
    assert ap["mesh"] == {5: pytest.approx(1.0)}
    # class 7 has no ground truth: its false positive counts nowhere, as in Mesh R-CNN's per-class mean
    assert 7 not in ap["box"]


def test_a_detection_of_an_unusable_thing_is_neither_hit_nor_miss_in_mesh_ap():
    truths = [_truth(1, 1, 5, (0, 0, 20, 20)), _truth(2, 2, 5, (0, 0, 20, 20), usable=False)]
    dets = [_det(0, 2, 5, 0.9, (0, 0, 20, 20)), _det(1, 1, 5, 0.8, (0, 0, 20, 20))]
    ap = ap50(truths, dets, mesh_f1=lambda d, t: 0.9)
    assert ap["mesh"][5] == 1.0 and ap["box"][5] == 1.0
    assert ap50(truths, dets, mesh_f1=lambda d, t: 0.4)["mesh"][5] == 0.0  # F1 must be > 0.5


def test_mesh_f1_of_a_mesh_with_itself_is_one_and_falls_with_a_shift():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) + [0, 0, 3]
    t = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    assert shape_metrics.f1(v, t, v, t) == pytest.approx(1.0)
    # a shift of 10 % of the longest edge (3x the 3 % threshold) along x: the surfaces barely agree
    assert shape_metrics.f1(v + [0.1, 0, 0], t, v, t) < 0.5
    # Mesh R-CNN's depth: the prediction's z-centre is the ground truth's, so a mesh twice as far (and twice
    # as big: the same image) scores 1 unless the predicted depth is kept
    assert shape_metrics.f1(v * 2, t, v, t) == pytest.approx(1.0)
    assert shape_metrics.f1(v * 2, t, v, t, z_center="predicted") < 0.1


def test_segmentations_in_every_coco_form_give_the_same_mask():
    m = _mask(30, 40, 5, 7, 21, 19)
    rle = masks.encode(m)
    unc = {"size": [30, 40], "counts": uncompressed(m)}
    poly = [[5, 7, 21, 7, 21, 19, 5, 19]]
    for seg in (rle, unc, poly):
        got = mask_utils.decode(to_rle(seg, 30, 40)).astype(bool)
        assert (got & m).sum() / (got | m).sum() > (0.9 if seg is poly else 0.999999)
    with pytest.raises(InputError, match="size"):
        to_rle({"size": [31, 40], "counts": rle["counts"]}, 30, 40)
    with pytest.raises(InputError, match="summing to 1200"):
        to_rle({"size": [30, 40], "counts": [5, 5]}, 30, 40)
    with pytest.raises(InputError, match="polygons"):
        to_rle([[1, 2, 3]], 30, 40)


def uncompressed(m) -> list[int]:
    """COCO's uncompressed RLE counts: column-major runs, starting with a run of zeros."""
    flat = np.asarray(m, bool).T.ravel()
    bounds = np.concatenate([[0], np.flatnonzero(flat[1:] != flat[:-1]) + 1, [len(flat)]])
    runs = np.diff(bounds).tolist()
    return [0] + runs if flat[0] else runs


def test_pq_equals_panopticapi_on_the_same_files(tmp_path):
    from panopticapi.evaluation import pq_compute

    rng = np.random.default_rng(3)
    cats = [{"id": 1, "name": "a", "isthing": 1}, {"id": 2, "name": "b", "isthing": 1},
            {"id": 35, "name": "wall", "isthing": 0}]
    gt_entries, pred_entries, stat = [], [], PQStat()
    for d in ("gt", "pred"):
        (tmp_path / d).mkdir()
    for img in range(1, 5):
        gt = np.zeros((24, 32), np.uint32)
        gt[:, :] = 30035
        gt[2:12, 3:13], gt[12:20, 15:30], gt[0:3, 28:32] = 5, 6, 7
        gsegs = [{"id": 30035, "category_id": 35, "iscrowd": 0}, {"id": 5, "category_id": 1, "iscrowd": 0},
                 {"id": 6, "category_id": 2, "iscrowd": 0}, {"id": 7, "category_id": 1, "iscrowd": 1}]
        gt[20:, :4] = 0  # void
        for seg in gsegs:  # panopticapi reads the ground truth's areas from its JSON
            seg["area"] = int((gt == seg["id"]).sum())
        pred = gt.copy()
        pred[pred == 7] = 30035
        shift = int(rng.integers(0, 6))
        pred[2:12, 3:13] = 30035
        pred[2 + shift:12 + shift, 3:13] = 8  # a thing found more or less well
        pred[12:20, 15:30] = 9 if img % 2 else 30035  # found in half the images
        pred[0:2, 28:32] = 10  # a false positive on the crowd region: ignored
        psegs = [{"id": 30035, "category_id": 35}, {"id": 8, "category_id": 1}, {"id": 10, "category_id": 1}]
        psegs += [{"id": 9, "category_id": 2}] if img % 2 else []
        for d, ids, segs, entries in (("gt", gt, gsegs, gt_entries), ("pred", pred, psegs, pred_entries)):
            rgb = np.stack([ids % 256, ids // 256 % 256, ids // 65536], -1).astype(np.uint8)
            Image.fromarray(rgb).save(tmp_path / d / f"{img}.png")
            entries.append({"image_id": img, "file_name": f"{img}.png", "segments_info": segs})
        stat.add_image(gt, gsegs, pred, psegs)
    images = [{"id": i, "file_name": f"{i}.png"} for i in range(1, 5)]
    for d, entries in (("gt", gt_entries), ("pred", pred_entries)):
        (tmp_path / f"{d}.json").write_text(json.dumps({"images": images, "annotations": entries, "categories": cats}))
    ref = pq_compute(str(tmp_path / "gt.json"), str(tmp_path / "pred.json"), str(tmp_path / "gt"), str(tmp_path / "pred"))
    ours = stat.summary({1: True, 2: True, 35: False})
    for ours_key, ref_key in (("all", "All"), ("things", "Things"), ("stuff", "Stuff")):
        for k in ("pq", "sq", "rq"):
            assert ours[ours_key][k] == pytest.approx(ref[ref_key][k], abs=1e-12), (ours_key, k)
    assert 0 < ours["all"]["pq"] < 1


def test_depth_errors_of_known_maps(tmp_path):
    gt = np.full((4, 5), 2.0)
    gt[0, 0] = 0  # no ground truth there: not counted
    e = depth_metrics.image_errors(gt * 1.1, gt)
    assert e["abs_rel"] == pytest.approx(0.1) and e["rmse"] == pytest.approx(0.2) and e["delta1"] == 1.0
    e = depth_metrics.image_errors(np.where(gt > 0, 3.0, np.nan), gt)
    assert e["delta1"] == 0.0 and e["abs_rel"] == pytest.approx(0.5)
    bad = gt.copy()
    bad[1, 1] = np.nan  # a hole in the prediction fails delta there
    assert depth_metrics.image_errors(bad, gt)["delta1"] == pytest.approx(18 / 19)
    np.save(tmp_path / "a.npy", gt)
    Image.fromarray((gt * 1000).astype(np.uint16)).save(tmp_path / "b.png")
    for stem in ("a", "b"):
        np.testing.assert_allclose(depth_metrics.read_prediction(tmp_path, stem, (4, 5)), gt)
    with pytest.raises(InputError, match="no prediction"):
        depth_metrics.read_prediction(tmp_path, "c", (4, 5))
    with pytest.raises(InputError, match="shape"):
        depth_metrics.read_prediction(tmp_path, "a", (5, 4))
