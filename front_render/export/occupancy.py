"""Per-model occupancy for the holistic single-view family (Total3D, Im3D, InstPIFu, SSR): a watertight
version of a 3D-FUTURE model and inside / outside point samples in the model's own frame.

InstPIFu makes theirs with Manifold (data_preparation/prepare_watertight.py: a voxel octree's outer
surface) and trimesh (data_preparation/sample_points.py): 3 x 30,000 points on the watertight surface moved
by N(0, 0.05 m), and 60,000 uniform points in the vertex box with each bound scaled by 1.1 (their quirk:
a bound at 0, the floor of a 3D-FUTURE model, gets no margin), each labelled by `contains`. Here the
watertight version is the model's solid at `VOXELS` cells along its longest side (the surface sampled on
a lattice finer than half a cell, enclosed cavities filled: consumer_exports.voxelize), its surface the
boundary faces of the occupied cells: closed by construction, and a point's label is the cell it falls
in, exact for that solid. An open model (a chair without a bottom face) keeps a shell one cell thick, as
Manifold's does. The independent check is the generalized winding number of that surface.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.atomic import atomic_path, write_json
from ..core.errors import InputError
from ..core.fingerprint import file_digest
from ..core.jsonio import read_json
from ..core.objio import read_mesh
from .consumer_exports import voxelize

VOXELS = 128
SURFACE_SAMPLES = 3 * 30_000
UNIFORM_SAMPLES = 2 * 30_000
SIGMA = 0.05  # m: their 0.01 x sigma 5.0
SEED = 1991  # theirs
MIN_INSIDE = 2048  # their loader draws 2,048 inside and 2,048 outside points without replacement


class NotWatertight(ValueError):
    """The model has no solid to sample (no faces, no extent, or too few points inside)."""


@dataclass
class Solid:
    """Occupied cells of a model: cell (i, j, k) spans lo + pitch * [i - 1/2, i + 1/2) along each axis."""

    cells: np.ndarray  # (X, Y, Z) bool
    lo: np.ndarray  # (3,) centre of cell 0, model frame (m)
    pitch: float
    box: tuple[np.ndarray, np.ndarray]  # the model's vertex box, where their uniform samples are drawn

    @classmethod
    def of_mesh(cls, v: np.ndarray, f: np.ndarray, voxels: int = VOXELS) -> Solid:
        if not len(f) or not np.isfinite(v).all():
            raise NotWatertight("no faces or non-finite vertices")
        extent = float((v.max(0) - v.min(0)).max())
        if extent <= 0:
            raise NotWatertight("the model has no extent")
        cells = np.pad(voxelize(v, f, voxels).astype(bool), 1)  # an empty cell around: the surface closes
        pitch = extent / (voxels - 1)
        return cls(cells, v.min(0) - pitch, pitch, (v.min(0), v.max(0)))

    def contains(self, points: np.ndarray) -> np.ndarray:
        idx = np.floor((points - self.lo) / self.pitch + 0.5).astype(np.int64)
        ok = np.all((idx >= 0) & (idx < self.cells.shape), 1)
        out = np.zeros(len(points), bool)
        out[ok] = self.cells[tuple(idx[ok].T)]
        return out

    def surface(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices and outward triangles of the faces between occupied and empty cells."""
        quads = []
        for axis in range(3):
            diff = np.diff(self.cells.astype(np.int8), axis=axis)  # +1: empty -> full along the axis
            for sign in (1, -1):
                at = np.argwhere(diff == sign).astype(float)
                at[:, axis] += 0.5  # the face between the two cells, in cell-index units
                quads.append(_face_corners(at, axis, outward=-sign))
        corners = np.concatenate(quads)  # (n, 4, 3) in cell units
        verts, inverse = np.unique(corners.reshape(-1, 3), axis=0, return_inverse=True)
        q = inverse.reshape(-1, 4)
        tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
        return verts * self.pitch + self.lo, tris


def _face_corners(centres: np.ndarray, axis: int, outward: int) -> np.ndarray:
    """The 4 corners of unit faces normal to `axis` at `centres`, wound so the normal points `outward`."""
    u, w = (axis + 1) % 3, (axis + 2) % 3
    offs = np.zeros((4, 3))
    offs[:, u] = [-0.5, 0.5, 0.5, -0.5]
    offs[:, w] = [-0.5, -0.5, 0.5, 0.5]
    if outward < 0:
        offs = offs[::-1]
    return centres[:, None, :] + offs[None]


def winding_number(points: np.ndarray, v: np.ndarray, f: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Generalized winding number of a triangle mesh at points (van Oosterom-Strackee solid angles): 1
    inside a closed outward mesh, 0 outside."""
    tri = v[f]
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        a, b, c = (tri[None, :, k] - points[s:s + chunk, None] for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        num = np.einsum("pti,pti->pt", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("pti,pti->pt", a, b) * lc + np.einsum("pti,pti->pt", b, c) * la \
            + np.einsum("pti,pti->pt", c, a) * lb
        out[s:s + chunk] = np.arctan2(num, den).sum(1) / (2 * np.pi)
    return out


@dataclass
class Samples:
    inside: np.ndarray
    outside: np.ndarray
    near_inside: int  # of `inside`, from the surface samples (the rest uniform)
    near_outside: int


def surface_points(v: np.ndarray, f: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n area-weighted points on a triangle mesh (what their trimesh.sample calls draw)."""
    tri = v[f]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(tri), n, p=area / area.sum())
    r1, r2 = rng.random((2, n, 1))
    s = np.sqrt(r1)
    t = tri[pick]
    return (1 - s) * t[:, 0] + s * (1 - r2) * t[:, 1] + s * r2 * t[:, 2]


def sample(solid: Solid, seed: int = SEED) -> Samples:
    """Their counts and distributions, labelled by the solid (module docstring)."""
    rng = np.random.default_rng(seed)
    near = surface_points(*solid.surface(), SURFACE_SAMPLES, rng)
    near = near + rng.normal(scale=SIGMA, size=near.shape)
    lo, hi = solid.box[0] * 1.1, solid.box[1] * 1.1
    uniform = rng.random((UNIFORM_SAMPLES, 3)) * (hi - lo) + lo
    a, b = solid.contains(near), solid.contains(uniform)
    res = Samples(np.concatenate([near[a], uniform[b]]), np.concatenate([near[~a], uniform[~b]]),
                  int(a.sum()), int((~a).sum()))
    if len(res.inside) < MIN_INSIDE or len(res.outside) < MIN_INSIDE:
        raise NotWatertight(f"{len(res.inside)} points inside, {len(res.outside)} outside; their loader draws "
                            f"{MIN_INSIDE} of each")
    return res


def write_points(path: Path, points: np.ndarray) -> None:
    """`v x y z` lines, as their read_obj_point reads them (4 decimals, as their save_obj_mesh writes)."""
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        fh.writelines(f"v {x:.4f} {y:.4f} {z:.4f}\n" for x, y, z in points)


def write_occupancy(raw: Path, folder: Path, voxels: int = VOXELS) -> dict:
    """`folder`/{watertight.obj, inside_points.obj, outside_points.obj} of one model, made once per model
    content (source.json holds its digest and the settings); NotWatertight, or ValueError for an
    unreadable OBJ, when it has none."""
    source = {"raw": file_digest(raw), "voxels": voxels, "seed": SEED, "surface": SURFACE_SAMPLES,
              "uniform": UNIFORM_SAMPLES, "sigma": SIGMA}
    names = ("watertight.obj", "inside_points.obj", "outside_points.obj")
    try:
        if all((folder / n).is_file() for n in names) and read_json(folder / "source.json")["source"] == source:
            return read_json(folder / "source.json")
    except (InputError, KeyError, TypeError):
        pass
    solid = Solid.of_mesh(*read_mesh(raw), voxels)
    res = sample(solid)
    v, f = solid.surface()
    with atomic_path(folder / "watertight.obj") as tmp, open(tmp, "w") as fh:
        fh.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
    write_points(folder / "inside_points.obj", res.inside)
    write_points(folder / "outside_points.obj", res.outside)
    record = {"source": source, "inside": len(res.inside), "outside": len(res.outside),
              "near_inside": res.near_inside, "near_outside": res.near_outside, "pitch_m": solid.pitch}
    write_json(folder / "source.json", record)
    return record
