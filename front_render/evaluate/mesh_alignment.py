"""Similarity alignment of a predicted mesh to its ground truth, as GAPS `mshalign PRED GT OUT` does it with
its defaults (the step InstPIFu's and Im3D's object metrics run before their distances).

Both meshes are put in their PCA frames (area-weighted face centroids; the first two axes turned towards
the side with more vertices, the third their cross product) and scaled by their mean surface radius; each
of the 24 proper axis permutations and flips of the prediction's frame starts a similarity ICP over 256
surface points per mesh (drawn per face in proportion to its area; nearest neighbours both ways, scale as the ratio of mean distances to the
centroid, at most 128 rounds, stopped when the correspondences repeat); the start with the lowest RMSD
wins. Their sampling is seeded by the clock; ours by the caller's generator.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial import cKDTree

POINTS = 256  # mshalign's max_points
ROUNDS = 128  # its ICP's max_iterations


def _frame(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Centroid, mean radius and principal axes (rows) of a surface, weighted by face area."""
    tri = v[f]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) / 2
    centres = tri.mean(axis=1)
    w = area / area.sum()
    c = w @ centres
    radius = float(w @ np.linalg.norm(centres - c, axis=1))
    d = centres - c
    axes = np.linalg.svd((d * w[:, None]).T @ d)[2]
    side = (v - c) @ axes[:2].T
    axes[:2][(side > 0).sum(0) < (side <= 0).sum(0)] *= -1
    axes[2] = np.cross(axes[0], axes[1])
    return c, radius, axes


def surface_samples(v: np.ndarray, f: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """At most n points as mshalign draws them: each face gets the whole part of its area share of n and
    one more with the probability of the rest, in face order until n are drawn."""
    tri = v[f]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    ideal = n * area / area.sum()
    count = ideal.astype(int) + (ideal % 1 > rng.random(len(f)))
    pick = np.repeat(np.arange(len(f)), count)[:n]
    r1, r2 = np.sqrt(rng.random((len(pick), 1))), rng.random((len(pick), 1))
    t = tri[pick]
    return (1 - r1) * t[:, 0] + r1 * (1 - r2) * t[:, 1] + r1 * r2 * t[:, 2]


def _starts(axes: np.ndarray) -> list[np.ndarray]:
    """The 24 right-handed triads made of the axes' permutations and signs."""
    out = []
    for a, b in itertools.permutations(range(3), 2):
        for sa, sb in itertools.product((-1, 1), repeat=2):
            x, y = sa * axes[a], sb * axes[b]
            out.append(np.stack([x, y, np.cross(x, y)]))
    return out


def _similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The rotation, uniform scale and translation taking src onto dst (scale: ratio of mean radii)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    s = np.linalg.norm(b, axis=1).mean() / max(np.linalg.norm(a, axis=1).mean(), 1e-12)
    u, _, vt = np.linalg.svd(a.T @ b)
    r = vt.T @ np.diag([1, 1, np.sign(np.linalg.det(vt.T @ u.T)) or 1]) @ u.T
    m = np.eye(4)
    m[:3, :3] = s * r
    m[:3, 3] = md - s * r @ ms
    return m


def _apply(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


class _Pairs:
    """Nearest-neighbour correspondences both ways between two fixed point sets under a transform."""

    def __init__(self, p1: np.ndarray, p2: np.ndarray):
        self.p1, self.p2, self.t1, self.t2 = p1, p2, cKDTree(p1), cKDTree(p2)

    def __call__(self, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        i12 = self.t2.query(_apply(m, self.p1))[1]
        i21 = self.t1.query(_apply(np.linalg.inv(m), self.p2))[1]
        src = np.concatenate([self.p1, self.p1[i21]])
        dst = np.concatenate([self.p2[i12], self.p2])
        return src, dst, np.concatenate([i12, i21])

    def rmsd(self, m: np.ndarray) -> float:
        src, dst, _ = self(m)
        return float(np.sqrt(np.mean(np.sum((_apply(m, src) - dst) ** 2, axis=1))))


def _icp(pairs: _Pairs, m: np.ndarray) -> np.ndarray:
    last = None
    for _ in range(ROUNDS):
        src, dst, idx = pairs(m)
        m = _similarity(src, dst)
        if last is not None and np.array_equal(idx, last):
            break
        last = idx
    return m


def align(pred: tuple[np.ndarray, np.ndarray], gt: tuple[np.ndarray, np.ndarray],
          rng: np.random.Generator, points: int = POINTS) -> np.ndarray:
    """The 4x4 similarity taking the predicted mesh (vertices, faces) onto the ground truth (module
    docstring); apply it to the prediction's vertices."""
    return align_by(pred, gt, surface_samples(*pred, points, rng), surface_samples(*gt, points, rng))


def align_by(pred: tuple[np.ndarray, np.ndarray], gt: tuple[np.ndarray, np.ndarray],
             p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """`align` with the ICP's points given (mshalign's `-sample_vertices` takes a small mesh's vertices:
    the deterministic case its binary can be compared on)."""
    c1, r1, a1 = _frame(*pred)
    c2, r2, a2 = _frame(*gt)
    pairs = _Pairs(p1, p2)
    best, best_rmsd = np.eye(4), np.inf
    for triad in _starts(a1):
        m = np.eye(4)
        m[:3, :3] = a2.T @ triad * (r2 / max(r1, 1e-12))
        m[:3, 3] = c2 - m[:3, :3] @ c1
        m = _icp(pairs, m)
        rmsd = pairs.rmsd(m)
        if rmsd < best_rmsd:
            best, best_rmsd = m, rmsd
    return best
