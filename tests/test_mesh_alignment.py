"""The similarity alignment of InstPIFu's object metric (front_render.evaluate.mesh_alignment): recovery of known
similarities, and equality with GAPS `mshalign` itself where it is built (`make mshalign`)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from front_render.evaluate.mesh_alignment import align, align_by

MSHALIGN = Path(os.environ.get("MSHALIGN", Path(__file__).parents[1] / ".stack/gaps/bin/x86_64/mshalign"))


def blob(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A closed, manifold, asymmetric surface (GAPS splits no vertex of it): an icosphere pushed out by a
    random low-frequency field, stretched unevenly, in [-1, 1]."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(m.vertices)
    v = v * (1 + 0.3 * np.sin(v @ rng.normal(size=(3, 4)) + rng.uniform(0, 6, 4)).sum(1, keepdims=True))
    v = v * rng.uniform(0.5, 1, 3)
    lo, hi = v.min(0), v.max(0)
    return (v - (lo + hi) / 2) / ((hi - lo) / 2).max(), np.asarray(m.faces)


def moved(v: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """v under a random similarity (rotation up to ~30°, scale 0.8..1.2, shift 0.1), and that similarity."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 0.3).as_matrix() * rng.uniform(0.8, 1.2)
    m[:3, 3] = rng.normal(scale=0.1, size=3)
    return v @ m[:3, :3].T + m[:3, 3], m


def test_a_known_similarity_is_undone():
    """Exact correspondences exist (the ICP points are the vertices): the alignment is the inverse of the
    move to 1e-9; with 256 random surface points per mesh, as the metric runs it, to the spacing of those
    points (their binary's results scatter as much)."""
    rng = np.random.default_rng(3)
    for _ in range(4):
        v, f = blob(rng)
        pv, m = moved(v, rng)
        assert np.allclose(align_by((pv, f), (v, f), pv, v), np.linalg.inv(m), atol=1e-9)
        a = align((pv, f), (v, f), rng)
        back = pv @ a[:3, :3].T + a[:3, 3]
        err, move = np.linalg.norm(back - v, axis=1), np.linalg.norm(pv - v, axis=1)
        assert err.max() < 0.3 * move.max() and err.mean() < 0.2 * move.mean()


def test_the_best_of_the_24_starts_is_taken_for_a_turned_mesh():
    """A mesh turned by 180° about its up axis (beyond any ICP's reach from the identity) is still brought
    back: the PCA starts include the flip."""
    rng = np.random.default_rng(5)
    v, f = blob(rng)
    turn = np.diag([-1.0, 1, -1])
    a = align_by((v @ turn.T, f), (v, f), v @ turn.T, v)
    assert np.allclose(a[:3, :3], turn.T, atol=1e-9) and np.allclose(a[:3, 3], 0, atol=1e-9)


def _theirs(pred: tuple[np.ndarray, np.ndarray], gt: tuple[np.ndarray, np.ndarray], tmp: Path) -> np.ndarray:
    """mshalign's matrix with every vertex as an ICP point (`-sample_vertices`), its one deterministic mode."""
    import trimesh

    for name, (v, f) in (("pred", pred), ("gt", gt)):
        trimesh.Trimesh(v, f, process=False).export(tmp / f"{name}.ply")
    out = subprocess.run([str(MSHALIGN), str(tmp / "pred.ply"), str(tmp / "gt.ply"), str(tmp / "out.ply"),
                          "-sample_vertices", "-max_points", "1000000", "-v"],
                         capture_output=True, text=True, check=True).stdout
    return np.array([[float(x) for x in line.split("=")[1].split()] for line in out.splitlines() if "Matrix[" in line])


@pytest.mark.skipif(not MSHALIGN.is_file(), reason=f"no GAPS mshalign at {MSHALIGN}: make mshalign (or MSHALIGN=path)")
def test_equal_to_gaps_mshalign(tmp_path):
    """Their binary and ours on the same points: the moved ground truth, a noisy copy (1 cm) and another
    shape, each moved by a random similarity; the matrices agree to their printed precision."""
    rng = np.random.default_rng(11)
    for case in range(9):
        gv, gf = blob(rng)
        pv, pf = (gv, gf) if case % 3 == 0 else (gv + rng.normal(scale=0.01, size=gv.shape), gf) \
            if case % 3 == 1 else blob(rng)
        pv = moved(pv, rng)[0].astype(np.float32).astype(float)  # what their PLY reader sees
        gv = gv.astype(np.float32).astype(float)
        ours = align_by((pv, pf), (gv, gf), pv, gv)
        assert np.allclose(_theirs((pv, pf), (gv, gf), tmp_path), ours, rtol=1e-4, atol=2e-5), case
