"""PRQ, RSQ and RRQ: panoptic 3D reconstruction quality as PAN3D, BUOL and Uni-3D report it (Dahnert et al.,
lib/metrics/panoptic_reconstruction_quality.py and tools/evaluate_net.py of xheon/panoptic-reconstruction).

A view's volume becomes segments as their evaluation makes them, ground truth and prediction alike: each
instance id is one segment labelled by the most frequent of its voxels' classes other than free, wall
and floor; all wall voxels are one segment and all floor voxels another (ceiling, label 12, is none:
their ignored labels are 0 and 12); a segment's mask is its voxels nearer than 1 voxel to a surface,
thickened by their 3³ offsets (0..2 along each axis, as their `thicken_grid` adds them) and cut to the
frustum. Matching is theirs: ground-truth segments in order (things by id, then wall, floor), each to
the first unmatched prediction of its class with IoU > 0.25. Per class PRQ = ΣIoU / (TP + FP/2 + FN/2),
RSQ = ΣIoU / TP, RRQ = TP / (TP + FP/2 + FN/2); the scores are means over the classes with ground truth
(all, things 1-9, stuff 10-11). Labels are PAN3D's 13 (pan3d_export.pan3d_class).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import panoptic_quality

MATCH_IOU = 0.25
WALL, FLOOR, CEILING = 10, 11, 12
THINGS = tuple(range(1, 10))
STUFF = (WALL, FLOOR)


@dataclass
class ClassStat(panoptic_quality.ClassStat):
    n: int = 0  # ground-truth segments


def segments(distance: np.ndarray, instance: np.ndarray, semantic: np.ndarray,
             frustum: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """The view's segments in their order: (mask, class) per instance id (ascending), then wall, floor."""
    out = []
    surface = np.abs(distance) < 1.0
    stuff = (semantic == WALL) | (semantic == FLOOR)
    for i in np.unique(instance):
        if i == 0:
            continue
        mine = instance == i
        labels = semantic[mine & ~stuff & (semantic != 0)]
        if not len(labels):
            continue  # all of it is wall or floor: their merge takes its voxels
        values, counts = np.unique(labels, return_counts=True)
        out.append((_thicken(mine & ~stuff & surface, frustum), int(values[np.argmax(counts)])))
    for c in STUFF:
        out.append((_thicken((semantic == c) & surface, frustum), c))
    return out


def _thicken(mask: np.ndarray, frustum: np.ndarray) -> np.ndarray:
    """Their thicken_grid: every voxel and the ones 1 and 2 further along each axis (separable), in the frustum."""
    out = mask.copy()
    for axis in range(3):
        grown = out.copy()
        for step in (1, 2):
            src = [slice(None)] * 3
            dst = [slice(None)] * 3
            src[axis], dst[axis] = slice(0, -step), slice(step, None)
            grown[tuple(dst)] |= out[tuple(src)]
        out = grown
    return out & frustum


class ReconstructionQuality:
    """Accumulates views; `summary` gives PRQ / RSQ / RRQ overall, for things and for stuff, and per class."""

    def __init__(self):
        self.classes: dict[int, ClassStat] = {}

    def _c(self, label: int) -> ClassStat:
        return self.classes.setdefault(label, ClassStat())

    def add(self, prediction: list[tuple[np.ndarray, int]], truth: list[tuple[np.ndarray, int]]) -> None:
        matched: set[int] = set()
        for g_mask, g_label in truth:
            st = self._c(g_label)
            st.n += 1
            for k, (p_mask, p_label) in enumerate(prediction):
                if k in matched or p_label != g_label:
                    continue
                union = int((g_mask | p_mask).sum())
                iou = int((g_mask & p_mask).sum()) / union if union else 0.0
                if iou > MATCH_IOU:
                    st.iou, st.tp = st.iou + iou, st.tp + 1
                    matched.add(k)
                    break
            else:
                st.fn += 1
        for k, (_, p_label) in enumerate(prediction):
            if k not in matched:
                self._c(p_label).fp += 1

    def summary(self) -> dict:
        per = {}
        for label, s in sorted(self.classes.items()):
            if s.n == 0:
                continue
            q = s.quality()
            assert q is not None  # n > 0: a TP or an FN
            per[label] = {"prq": q["pq"], "rsq": q["sq"], "rrq": q["rq"], "n": s.n}
        res: dict = {}
        for name, keep in (("", None), ("_thing", THINGS), ("_stuff", STUFF)):
            rows = [v for k, v in per.items() if keep is None or k in keep]
            for m in ("prq", "rsq", "rrq"):
                res[m + name] = float(np.mean([r[m] for r in rows])) if rows else 0.0
        res["classes"] = len(per)
        res["per_class"] = {str(k): v for k, v in per.items()}
        return res
