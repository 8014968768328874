"""The holistic family's object reconstruction metric (InstPIFu's evaluate_object_reconstruction.py) over
an `export --format instpifu` build: per exported box, the predicted mesh in the box's canonical frame
(the frame of its samples: [-1, 1] along each model axis) against the watertight ground truth in that
frame, both scaled by size / max(size) as theirs are; 10,000 area-weighted points on each; F-score at
their threshold (squared distance <= 0.002, in percent) and chamfer (mean squared nearest distance both
ways); means overall and per class, over the first 2,001 boxes of the split as their loop takes them.

Before the distances each prediction is aligned to its ground truth by a similarity, as their GAPS
`mshalign` call does it (`mesh_alignment`); `align=False` scores predictions in the frame they are given in
(the result says which).
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..core.errors import InputError
from ..core.objio import bounds
from ..core.paths import Layout
from ..export.instpifu_export import CLASSES
from ..export.occupancy import surface_points
from .mesh_alignment import align as align_to

F_TAU = 0.002  # squared distance, their f_score's threshold
SAMPLES = 10_000
FIRST = 2001  # their loop breaks after index 2000
EPS = 1e-9  # their OCCNET_FSCORE_EPS


def f_score(pred: np.ndarray, gt: np.ndarray, tau: float = F_TAU) -> float:
    """Their fscore: precision and recall in percent of points whose squared nearest distance <= tau."""
    d_pg, _ = cKDTree(gt).query(pred)
    d_gp, _ = cKDTree(pred).query(gt)
    precision = float(np.mean(d_pg**2 <= tau)) * 100
    recall = float(np.mean(d_gp**2 <= tau)) * 100
    return 2 * precision * recall / (precision + recall + EPS)


def chamfer(pred: np.ndarray, gt: np.ndarray) -> float:
    """Their chamfer loss: the mean squared nearest distance from gt to pred plus from pred to gt."""
    d_gp, _ = cKDTree(pred).query(gt)
    d_pg, _ = cKDTree(gt).query(pred)
    return float(np.mean(d_gp**2) + np.mean(d_pg**2))


def _mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        m: Any = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds for a damaged file
        raise InputError(path, "mesh", f"not a mesh ({type(e).__name__}: {e})") from None
    v, f = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
    if not len(f) or not np.isfinite(v).all():
        raise InputError(path, "mesh", "no faces or non-finite vertices")
    return v, f


def evaluate_objects(ds: Layout, folder: Path, split: str = "test", seed: int = 0, align: bool = True) -> dict:
    """Predictions are `<folder>/<task>_<obj>.ply|.obj`, their result files' names."""
    root = ds.root / "instpifu"
    listing = root / "split" / split / "all.json"
    if not listing.is_file():
        raise InputError(listing, "file", "no instpifu export of this split: run export --format instpifu")
    if not folder.is_dir():
        raise InputError(folder, "--objects", "not a directory")
    with open(root / "3dfuture-mean_size.pkl", "rb") as fh:
        mean = pickle.load(fh)
    rng = np.random.default_rng(seed)
    rows, missing, tasks = [], 0, {}
    for task, obj in json.loads(listing.read_text())[:FIRST]:
        pred = next((p for p in (folder / f"{task}_{obj}.ply", folder / f"{task}_{obj}.obj") if p.is_file()), None)
        if pred is None:
            missing += 1  # theirs: skipped
            continue
        if task not in tasks:
            with open(root / "prepare_data" / split / f"{task}.pkl", "rb") as fh:
                tasks[task] = pickle.load(fh)["boxes"]
        rows.append(_score(ds, tasks[task], obj, pred, mean, rng, align))
    if not rows and missing:  # theirs skips a box without a prediction; none at all is a wrong folder
        raise InputError(folder, "--objects", f"no <task>_<obj>.ply|.obj for any of the {missing} boxes of {split}")
    per_class = {c: {"f_score": float(np.mean([r[1] for r in rows if r[0] == c])),
                     "chamfer": float(np.mean([r[2] for r in rows if r[0] == c])),
                     "objects": sum(r[0] == c for r in rows)} for c in sorted({r[0] for r in rows})}
    return {"objects": len(rows), "missing": missing, "aligned": align,
            "f_score": float(np.mean([r[1] for r in rows])) if rows else 0.0,
            "chamfer": float(np.mean([r[2] for r in rows])) if rows else 0.0, "per_class": per_class}


def _score(ds: Layout, boxes: dict, obj: int, pred: Path, mean: dict, rng, align: bool) -> tuple[str, float, float]:
    """One box: class, F-score, chamfer (module docstring)."""
    name = CLASSES[int(boxes["size_cls"][obj])]
    size = np.asarray(mean[name]) * (1 + boxes["size_reg"][obj])
    gv, gf = _mesh(ds.occupancy_root / boxes["jid"][obj] / "watertight.obj")
    lo, hi = bounds(ds.future_root() / boxes["jid"][obj] / "raw_model.obj")
    gv = (gv - (lo + hi) / 2) / ((hi - lo) / 2)  # the canonical frame of the samples
    pv, pf = _mesh(pred)
    k = size / size.max()
    pv, gv = pv * k, gv * k
    if align:
        m = align_to((pv, pf), (gv, gf), rng)
        pv = pv @ m[:3, :3].T + m[:3, 3]
    p, g = surface_points(pv, pf, SAMPLES, rng), surface_points(gv, gf, SAMPLES, rng)
    return name, f_score(p, g), chamfer(p, g)
