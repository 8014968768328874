"""Errors of predicted depth maps against the dataset's (layout) depth: AbsRel, RMSE, δ < 1.25.

Computed per image over the pixels with ground truth (depth > 0), then averaged over images (the usual
protocol of single-image depth papers). A prediction <= 0 or not finite at such a pixel counts as a
failure of δ and is clamped to 1 mm for AbsRel and RMSE.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from ..core import exrio
from ..core.errors import InputError

SUFFIXES = (".npy", ".exr", ".png")


def read_prediction(folder: Path, stem: str, shape: tuple[int, int]) -> np.ndarray:
    """`<stem>.npy` (float metres), `<stem>.exr` (channel Z, metres) or `<stem>.png` (uint16 mm)."""
    found = [folder / f"{stem}{s}" for s in SUFFIXES if (folder / f"{stem}{s}").is_file()]
    if not found:
        raise InputError(folder, stem, f"no prediction for this image (expected {stem}.npy, .exr or .png)")
    p = found[0]
    if p.suffix == ".npy":
        d = np.load(p, allow_pickle=False).astype(np.float64)
    elif p.suffix == ".exr":
        d = exrio.read_depth(p).astype(np.float64)
    else:
        d = np.asarray(Image.open(p), dtype=np.float64) / 1000.0
    if d.shape != shape:
        raise InputError(p, "shape", f"{d.shape} is not the image's {shape} (rows, columns)")
    return d


def image_errors(pred: np.ndarray, gt: np.ndarray) -> dict[str, float] | None:
    valid = gt > 0
    if not valid.any():
        return None
    g = gt[valid]
    raw = pred[valid]
    ok = np.isfinite(raw) & (raw > 0)
    p = np.where(ok, raw, 1e-3)
    ratio = np.maximum(p / g, g / p)
    return {"abs_rel": float(np.mean(np.abs(p - g) / g)), "rmse": float(np.sqrt(np.mean((p - g) ** 2))),
            "delta1": float(np.mean(ok & (ratio < 1.25)))}


def summarise(per_image: list[dict[str, float]]) -> dict:
    keys = ("abs_rel", "rmse", "delta1")
    return {k: float(np.mean([e[k] for e in per_image])) for k in keys} | {"images": len(per_image)}
