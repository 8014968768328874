"""A tiny triangle rasteriser at pixel centres, independent of Blender and of Embree: the tests' oracle."""

from __future__ import annotations

import numpy as np

from front_render.core.conventions import transform_points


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


def _clip_near(tri: np.ndarray, near: float) -> list[np.ndarray]:
    """A camera-frame triangle cut to z >= near, as triangles (Sutherland-Hodgman on one plane)."""
    poly = []
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        if a[2] >= near:
            poly.append(a)
        if (a[2] >= near) != (b[2] >= near):
            t = (near - a[2]) / (b[2] - a[2])
            poly.append(a + t * (b - a))
    return [np.array([poly[0], poly[k], poly[k + 1]]) for k in range(1, len(poly) - 1)]


def zbuffer(tris: np.ndarray, labels: np.ndarray, K: np.ndarray, width: int, height: int,
            near: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Depth (z) and label of the nearest of camera-frame triangles (T, 3, 3) at every pixel centre;
    0 where none. Perspective-correct: 1/z is linear in the image."""
    depth = np.full((height, width), np.inf)
    label = np.zeros((height, width), np.int64)
    for tri0, lab in zip(tris, labels, strict=True):
        for tri in _clip_near(tri0, near):
            p = (tri @ K.T)[:, :2] / tri[:, 2:3]
            x0, y0 = np.maximum(np.floor(p.min(0)).astype(int), 0)
            x1, y1 = np.minimum(np.ceil(p.max(0)).astype(int), (width - 1, height - 1))
            d = (p[1, 0] - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[2, 0] - p[0, 0]) * (p[1, 1] - p[0, 1])
            if x0 > x1 or y0 > y1 or abs(d) < 1e-12:
                continue
            ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
            w1 = ((xs - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[2, 0] - p[0, 0]) * (ys - p[0, 1])) / d
            w2 = ((p[1, 0] - p[0, 0]) * (ys - p[0, 1]) - (xs - p[0, 0]) * (p[1, 1] - p[0, 1])) / d
            w0 = 1 - w1 - w2
            inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
            z = 1.0 / (w0 / tri[0, 2] + w1 / tri[1, 2] + w2 / tri[2, 2])
            win = depth[y0:y1 + 1, x0:x1 + 1]
            closer = inside & (z < win)
            win[closer] = z[closer]
            label[y0:y1 + 1, x0:x1 + 1][closer] = lab
    depth[~np.isfinite(depth)] = 0.0
    return depth, label
