"""Mesh F1 as Mesh R-CNN's `compare_meshes(scale="gt-10")` computes it, on placed meshes in the camera.

Each (prediction, ground truth) pair is scaled so that the ground truth's camera-frame box has longest
edge 10; 10,000 points are sampled on each surface (area-weighted); precision and recall are the shares
of points closer than 0.3 to the other surface (3 % of that edge), F1 their harmonic mean. The
prediction's depth is Mesh R-CNN's: its z-centre is moved to the ground truth's by scaling it about the
camera centre (what its evaluator does with the ground-truth z-centre and the predicted dz; the image
projection is unchanged), unless `z_center="predicted"`.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..core import objio
from ..core.conventions import transform_points

SAMPLES, SCALE, THRESH = 10_000, 10.0, 0.3


def f1(pred_vertices: np.ndarray, pred_faces: np.ndarray, gt_vertices: np.ndarray, gt_faces: np.ndarray,
       z_center: str = "gt") -> float:
    """F1@0.3 in [0, 1] of two meshes placed in the camera frame."""
    if z_center == "gt":
        pred_vertices = pred_vertices * (_z_center(gt_vertices) / _z_center(pred_vertices))
    s = SCALE / float((gt_vertices.max(0) - gt_vertices.min(0)).max())
    p = sample(pred_vertices * s, pred_faces)
    g = sample(gt_vertices * s, gt_faces)
    precision = float(np.mean(cKDTree(g).query(p)[0] < THRESH))
    recall = float(np.mean(cKDTree(p).query(g)[0] < THRESH))
    return 2 * precision * recall / (precision + recall + 1e-10)


def placed(obj: Path, object_to_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v, t = read(str(obj))
    return transform_points(object_to_camera, v), t


@lru_cache(maxsize=256)
def read(obj: str) -> tuple[np.ndarray, np.ndarray]:
    return objio.read_mesh(Path(obj))


def _z_center(v: np.ndarray) -> float:
    return float(v[:, 2].min() + v[:, 2].max()) / 2


def sample(v: np.ndarray, t: np.ndarray, n: int = SAMPLES) -> np.ndarray:
    """Area-weighted points on the surface, seeded: the same mesh gives the same points."""
    tri = v[t]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.sum() > 0:
        return tri.reshape(-1, 3)
    rng = np.random.default_rng(0)
    k = rng.choice(len(tri), n, p=area / area.sum())
    a, b = rng.random(n), rng.random(n)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    return tri[k, 0] + a[:, None] * (tri[k, 1] - tri[k, 0]) + b[:, None] * (tri[k, 2] - tri[k, 0])
