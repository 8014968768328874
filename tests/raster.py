"""A tiny triangle rasteriser at pixel centres, independent of Blender and of Embree: the tests' oracle."""

from __future__ import annotations

import numpy as np

from front_render.conventions import transform_points


def silhouette(vertices: np.ndarray, triangles: np.ndarray, object_to_camera: np.ndarray, K: np.ndarray,
               width: int, height: int, near: float = 1e-3) -> np.ndarray:
    """Boolean mask of pixels whose centre ray hits the mesh (triangles behind `near` are dropped)."""
    pc = transform_points(object_to_camera, vertices)
    mask = np.zeros((height, width), bool)
    z = pc[:, 2]
    uv = np.full((len(pc), 2), np.nan)
    ok = z > near
    uv[ok] = (pc[ok] @ K.T)[:, :2] / z[ok, None]
    for a, b, c in triangles:
        if not (ok[a] and ok[b] and ok[c]):
            continue
        p = uv[[a, b, c]]
        x0, y0 = np.floor(p.min(0)).astype(int)
        x1, y1 = np.ceil(p.max(0)).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width - 1), min(y1, height - 1)
        if x0 > x1 or y0 > y1:
            continue
        ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
        d = (p[1, 0] - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[2, 0] - p[0, 0]) * (p[1, 1] - p[0, 1])
        if abs(d) < 1e-12:
            continue
        w1 = ((xs - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[2, 0] - p[0, 0]) * (ys - p[0, 1])) / d
        w2 = ((p[1, 0] - p[0, 0]) * (ys - p[0, 1]) - (xs - p[0, 0]) * (p[1, 1] - p[0, 1])) / d
        inside = (w1 >= 0) & (w2 >= 0) & (w1 + w2 <= 1)
        mask[y0:y1 + 1, x0:x1 + 1] |= inside
    return mask
