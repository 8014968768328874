"""Multi-object evaluation of 2D and 3D predictions on one split: COCO box and mask AP (pycocotools'
own COCOeval), and a mesh AP in the spirit of Mesh R-CNN's, over every visible thing instead of one
annotation per image.

Predictions are a JSON list, one entry per detected thing: `image_id`, `category_id`, `score`, `bbox`
(xywh), `segmentation` (compressed RLE), and for the 3D metric `object_to_camera` (4×4, model → OpenCV
camera) with `model` (an OBJ path, absolute or relative to the 3D-FUTURE root). A detection is a mesh
true positive when it matches an unmatched ground-truth thing of its class in its image with mask
IoU >= 0.5 and its placed mesh reaches F1 >= 0.5 against the ground truth's placed model (points
sampled on both surfaces, threshold 5 % of the ground-truth box diagonal). Ground-truth things that
are not usable for shape (boundary, shared model, iscrowd) are neither hits nor misses in mesh AP.
Perfect predictions score 1.0 on every metric.
"""

from __future__ import annotations

import contextlib
import io
from functools import lru_cache
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval
from scipy.spatial import cKDTree

from . import objio, records
from .conventions import transform_points
from .errors import InputError
from .jsonio import read_json
from .paths import Layout

MASK_IOU, F1_MIN, TAU, SAMPLES = 0.5, 0.5, 0.05, 2000


def evaluate(out: Path, predictions: list[dict], split: str = "test", future: Path | None = None) -> dict:
    """{"box_ap", "mask_ap", "mesh_ap", "mesh_ap_per_category", "detections", "things"}."""
    ds = Layout(Path(out))
    ds.require()
    gt_path = ds.annotations("instances", split)
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        gt = COCO(str(gt_path))
    bad = next((i for i, p in enumerate(predictions) if p["image_id"] not in gt.imgs), None)
    if bad is not None:
        raise InputError("predictions", f"$[{bad}].image_id", f"image {predictions[bad]['image_id']} is not in the "
                         f"{split} split of {out}; predictions of another split? (--split)")
    with contextlib.redirect_stdout(io.StringIO()):
        box, mask = (_coco_ap(gt, predictions, kind) for kind in ("bbox", "segm"))
    root = ds.future_root(future)
    per_cat = _mesh_ap(gt, predictions, root)
    return {"box_ap": box, "mask_ap": mask, "mesh_ap": float(np.mean(list(per_cat.values()))) if per_cat else None,
            "mesh_ap_per_category": per_cat, "detections": len(predictions), "things": len(gt.getAnnIds())}


def load_predictions(path: Path) -> list[dict]:
    preds = read_json(path)
    if not isinstance(preds, list) or not all(isinstance(p, dict) for p in preds):
        raise InputError(path, "$", "expected a list of detections (objects)")
    for i, p in enumerate(preds):
        missing = [k for k in ("image_id", "category_id", "score", "bbox", "segmentation") if k not in p]
        if missing:
            raise InputError(path, f"$[{i}].{missing[0]}", "missing")
    return preds


def _coco_ap(gt: COCO, predictions: list[dict], kind: str) -> float | None:
    if not predictions:
        return 0.0
    ev = COCOeval(gt, gt.loadRes([dict(p) for p in predictions]), kind)
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    return float(ev.stats[0])


def _mesh_ap(gt: COCO, predictions: list[dict], root: Path | None) -> dict[str, float]:
    out = {}
    for cat in gt.getCatIds():
        gts = gt.loadAnns(gt.getAnnIds(catIds=[cat]))
        usable = sum(records.usable_for_shape(a) for a in gts)
        if not usable:
            continue
        dets = sorted((p for p in predictions if p["category_id"] == cat), key=lambda p: -p["score"])
        hits = []
        taken: set[int] = set()
        for p in dets:
            a = _match(p, [g for g in gts if g["image_id"] == p["image_id"] and g["id"] not in taken])
            if a is None:
                hits.append(False)
                continue
            taken.add(a["id"])
            if records.usable_for_shape(a):
                hits.append(_f1(p, a, root) >= F1_MIN)
        out[gt.cats[cat]["name"]] = _ap(hits, usable)
    return out


def _match(p: dict, candidates: list[dict]) -> dict | None:
    if not candidates:
        return None
    ious = mask_utils.iou([p["segmentation"]], [g["segmentation"] for g in candidates], [0] * len(candidates))[0]
    k = int(np.argmax(ious))
    return candidates[k] if ious[k] >= MASK_IOU else None


def _f1(p: dict, a: dict, root: Path | None) -> float:
    if "object_to_camera" not in p or "model" not in p or root is None:
        return 0.0  # no 3D prediction, or no ground-truth models to compare with
    model = Path(p["model"]) if Path(p["model"]).is_absolute() else Path(root) / p["model"]
    pred = transform_points(np.array(p["object_to_camera"], float), _samples(str(model)))
    ref_model = _samples(str(Path(root) / a["model"]))
    ref = transform_points(np.array(a["object_to_camera"], float), ref_model)
    tau = TAU * float(np.linalg.norm(ref.max(0) - ref.min(0)))
    precision = float(np.mean(cKDTree(ref).query(pred)[0] <= tau))
    recall = float(np.mean(cKDTree(pred).query(ref)[0] <= tau))
    return 2 * precision * recall / (precision + recall) if precision + recall else 0.0


@lru_cache(maxsize=256)
def _samples(obj: str) -> np.ndarray:
    """Points on the model's surface, area-weighted and seeded: the same model gives the same points."""
    v, t = objio.read_mesh(Path(obj))
    tri = v[t]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(0)
    k = rng.choice(len(tri), SAMPLES, p=area / area.sum())
    a, b = rng.random(SAMPLES), rng.random(SAMPLES)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    return tri[k, 0] + a[:, None] * (tri[k, 1] - tri[k, 0]) + b[:, None] * (tri[k, 2] - tri[k, 0])


def _ap(hits: list[bool], positives: int) -> float:
    """COCO's 101-point interpolated average precision of a ranked list of hits."""
    if not hits:
        return 0.0
    tp = np.cumsum(hits)
    precision = tp / np.arange(1, len(hits) + 1)
    recall = tp / positives
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    points = np.linspace(0, 1, 101)
    idx = np.searchsorted(recall, points, side="left")
    return float(np.mean([precision[i] if i < len(precision) else 0.0 for i in idx]))
