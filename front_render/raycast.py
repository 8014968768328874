"""Vectorised ray / triangle intersection (Möller-Trumbore) in numpy, for camera sampling."""

from __future__ import annotations

import numpy as np


def first_hits(origin: np.ndarray, dirs: np.ndarray, tris: np.ndarray, chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Distance along each unit ray to the nearest triangle (inf = miss) and that triangle's index (-1)."""
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    t_out = np.full(len(dirs), np.inf)
    i_out = np.full(len(dirs), -1, dtype=np.int64)
    s = origin - v0  # (M, 3)
    q = np.cross(s, e1)  # (M, 3)
    for a in range(0, len(dirs), chunk):
        d = dirs[a:a + chunk]  # (R, 3)
        p = np.cross(d[:, None, :], e2[None])  # (R, M, 3)
        det = np.einsum("rmc,mc->rm", p, e1)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        u = np.einsum("rmc,mc->rm", p, s) * inv
        v = np.einsum("rc,mc->rm", d, q) * inv
        t = np.einsum("mc,mc->m", e2, q)[None] * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
        t = np.where(hit, t, np.inf)
        idx = np.argmin(t, axis=1)
        best = t[np.arange(len(d)), idx]
        t_out[a:a + chunk] = best
        i_out[a:a + chunk] = np.where(np.isfinite(best), idx, -1)
    return t_out, i_out
