"""PQ, SQ and RQ with panopticapi's definitions (Kirillov et al.), per class, things, stuff and all.

A predicted and a ground-truth segment of the same class match when their IoU is > 0.5, the IoU leaving
out the prediction's void pixels; unmatched ground truth is a false negative unless crowd; an unmatched
prediction is a false positive unless more than half of it lies on void or on a crowd region of its
class. Class averages are over the classes that occur (tp + fp + fn > 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from PIL import Image

VOID = 0


@dataclass
class ClassStat:
    iou: float = 0.0
    tp: int = 0
    fp: int = 0
    fn: int = 0

    def quality(self) -> dict[str, float] | None:
        """PQ = ΣIoU / (TP + FP/2 + FN/2), SQ = ΣIoU / TP, RQ = TP / (TP + FP/2 + FN/2); None when there is
        nothing to score."""
        denom = self.tp + 0.5 * self.fp + 0.5 * self.fn
        if denom == 0:
            return None
        return {"pq": self.iou / denom, "sq": self.iou / self.tp if self.tp else 0.0, "rq": self.tp / denom}


@dataclass
class PQStat:
    per_class: dict[int, ClassStat] = field(default_factory=dict)

    def add_image(self, gt_ids: np.ndarray, gt_segments: list[dict], pred_ids: np.ndarray,
                  pred_segments: list[dict]) -> None:
        gt = {s["id"]: s for s in gt_segments}
        pred = {s["id"]: s for s in pred_segments}
        area_gt = _areas(gt_ids)
        area_pred = _areas(pred_ids)
        pairs = _areas(gt_ids.astype(np.uint64) * np.uint64(2**32) + pred_ids.astype(np.uint64))
        inter = {(k >> 32, k & 0xFFFFFFFF): v for k, v in pairs.items()}
        matched_gt, matched_pred = set(), set()
        for (g, p), n in inter.items():
            if g not in gt or p not in pred or gt[g].get("iscrowd", 0):
                continue
            if gt[g]["category_id"] != pred[p]["category_id"]:
                continue
            union = area_pred.get(p, 0) + area_gt.get(g, 0) - n - inter.get((VOID, p), 0)
            iou = n / union
            if iou > 0.5:
                st = self._cls(gt[g]["category_id"])
                st.tp += 1
                st.iou += iou
                matched_gt.add(g)
                matched_pred.add(p)
        crowd_of = {s["category_id"]: g for g, s in gt.items() if s.get("iscrowd", 0)}  # panopticapi: last one
        for g, s in gt.items():
            if g not in matched_gt and not s.get("iscrowd", 0):
                self._cls(s["category_id"]).fn += 1
        for p, s in pred.items():
            if p in matched_pred:
                continue
            ignored = inter.get((VOID, p), 0) + inter.get((crowd_of.get(s["category_id"], -1), p), 0)
            if ignored / max(area_pred.get(p, 0), 1) > 0.5:
                continue
            self._cls(s["category_id"]).fp += 1

    def _cls(self, c: int) -> ClassStat:
        return self.per_class.setdefault(c, ClassStat())

    def summary(self, isthing: dict[int, bool]) -> dict:
        per = {}
        for c, st in sorted(self.per_class.items()):
            if (q := st.quality()) is not None:
                per[c] = q
        out: dict = {"per_class": per}
        for name, keep in (("all", lambda c: True), ("things", lambda c: isthing.get(c, False)),
                           ("stuff", lambda c: not isthing.get(c, False))):
            vals = [v for c, v in per.items() if keep(c)]
            out[name] = {k: (float(np.mean([v[k] for v in vals])) if vals else None) for k in ("pq", "sq", "rq")}
            out[name]["n"] = len(vals)
        return out


def read_ids(path) -> np.ndarray:
    """COCO panoptic PNG → segment ids (R + 256 G + 256² B)."""
    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=np.uint32)
    return rgb[..., 0] + 256 * rgb[..., 1] + 256 * 256 * rgb[..., 2]


def _areas(ids: np.ndarray) -> dict:
    values, counts = np.unique(ids, return_counts=True)
    return {int(v): int(n) for v, n in zip(values, counts, strict=True)}
