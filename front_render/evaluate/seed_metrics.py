"""The seed's detection metrics — Mesh R-CNN's Pix3D protocol — over every visible thing of an image.

Mesh R-CNN (`meshrcnn/evaluation/pix3d_evaluation.py`) scores one ground truth per image: detections
whose box IoU with it is <= 0.3 are dropped, the rest are ranked by score per predicted class, and a
detection is a true positive for box / mask / mesh when its class is right, its box IoU / mask IoU /
mesh F1@0.3 is > 0.5 and the image's ground truth is not yet taken. AP is the VOC all-point area under
the precision-recall curve, per class, averaged over the classes that have ground truth.

With several things per image the same rules apply per thing: a detection is dropped when no thing of
its image overlaps its box by more than 0.3; otherwise it is compared with the not-yet-taken things of
its class that do, and the best one decides. For the mesh metric only things usable for shape are
positives (the seed's indicator); a detection whose best-overlapping thing is not usable is neither a
hit nor a miss. On a file with one thing per image this is exactly Mesh R-CNN's protocol.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pycocotools import mask as mask_utils

FILTER_IOU, IOU_THRESH = 0.3, 0.5


@dataclass(frozen=True)
class Truth:
    id: int
    image_id: int
    category_id: int
    box: tuple[float, float, float, float]  # x1, y1, x2, y2 (pixel corners)
    rle: dict
    usable: bool
    crowd: bool


@dataclass(frozen=True)
class Detection:
    index: int  # position in the predictions list
    image_id: int
    category_id: int
    score: float
    box: tuple[float, float, float, float]
    rle: dict


def box_iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """detectron2's pairwise_iou on XYXY boxes (no +1 on widths)."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def voc_ap(hits: list[bool], positives: int) -> float:
    """Mesh R-CNN's VOCap: all-point area under the monotone precision envelope (hits ranked by score)."""
    if not hits or not positives:
        return 0.0
    tp = np.cumsum(hits, dtype=float)
    recall = np.concatenate([[0.0], tp / positives, [1.0]])
    precision = np.concatenate([[0.0], tp / np.arange(1, len(hits) + 1), [0.0]])
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    steps = np.flatnonzero(recall[1:] != recall[:-1]) + 1
    return float(np.sum((recall[steps] - recall[steps - 1]) * precision[steps]))


def ap50(truths: list[Truth], detections: list[Detection],
         mesh_f1: Callable[[Detection, Truth], float] | None) -> dict:
    """{"box": {class: AP}, "mask": …, "mesh": …} at IoU / F1 0.5; `mesh_f1` None leaves mesh out."""
    by_image: dict[int, list[Truth]] = {}
    for t in truths:
        by_image.setdefault(t.image_id, []).append(t)
    kinds = ("box", "mask") + (("mesh",) if mesh_f1 else ())
    ranked: dict[str, dict[int, list[tuple[float, bool]]]] = {k: {} for k in kinds}
    taken: dict[str, set[int]] = {k: set() for k in kinds}
    dets = sorted(detections, key=lambda d: (d.image_id, -d.score, d.index))
    mask_ious = _mask_ious(dets, by_image)
    for d in dets:
        things = [t for t in by_image.get(d.image_id, []) if not t.crowd]
        overlap = {t.id: box_iou(d.box, t.box) for t in things}
        if not things or max(overlap.values()) <= FILTER_IOU:
            continue  # Mesh R-CNN's filter_iou: not a detection of anything here
        same = [t for t in things if t.category_id == d.category_id and overlap[t.id] > FILTER_IOU]
        for kind in kinds:
            cands = [t for t in same if t.id not in taken[kind]]
            if kind == "mesh":
                nearest = max(same, key=lambda t: overlap[t.id], default=None)  # noqa: B023
                if nearest is not None and not nearest.usable:
                    continue  # a thing the shape metrics leave out
                cands = [t for t in cands if t.usable]
            quality = {t.id: (overlap[t.id] if kind == "box" else mask_ious[d.index, t.id] if kind == "mask"
                              else mesh_f1(d, t)) for t in cands}  # type: ignore[misc]
            best = max(cands, key=lambda t: quality[t.id], default=None)  # noqa: B023
            hit = best is not None and quality[best.id] > IOU_THRESH
            if hit:
                taken[kind].add(best.id)  # type: ignore[union-attr]
            ranked[kind].setdefault(d.category_id, []).append((d.score, hit))
    out = {}
    for kind in kinds:
        positives: dict[int, int] = {}
        for t in truths:
            if not t.crowd and (kind != "mesh" or t.usable):
                positives[t.category_id] = positives.get(t.category_id, 0) + 1
        out[kind] = {c: voc_ap([h for _, h in sorted(ranked[kind].get(c, []), key=lambda x: -x[0])], n)
                     for c, n in sorted(positives.items())}
    return out


def _mask_ious(dets: list[Detection], by_image: dict[int, list[Truth]]) -> dict[tuple[int, int], float]:
    out = {}
    for d in dets:
        things = by_image.get(d.image_id, [])
        if things:
            ious = mask_utils.iou([d.rle], [t.rle for t in things], [0] * len(things))[0]
            out.update({(d.index, t.id): float(v) for t, v in zip(things, ious, strict=True)})
    return out


def mean(per_class: dict[int, float]) -> float | None:
    return float(np.mean(list(per_class.values()))) if per_class else None
