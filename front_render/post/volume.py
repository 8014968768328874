"""`--volume`: per view, the truncated unsigned distance to the nearest surface in the camera frustum
grid (volume_grid.py), with that surface's class and thing.

The surfaces are the triangles Blender rendered: the placed raw models (things) and the stuff meshes of
the class set (wall, floor, ceiling; door and window with `--classes extended`; void meshes carry no
label and are left out). Each triangle in view is sampled on a barycentric lattice no coarser than half
a voxel, the samples outside the frustum are dropped (only geometry in the frustum counts, as in PAN3D),
and every voxel of the frustum near them gets the distance to its nearest sample (a k-d tree, bounded by
the truncation) and that sample's labels; voxels outside the frustum are not stored (free, as the
frustum mask leaves them out of training). The lattice leaves no surface point farther than
LATTICE_BOUND from a sample, so a stored distance is within DISTANCE_BOUND of the true point-triangle
distance (its one bound, measured against trimesh in tests/test_volume.py); voxels to query are found by
dilating the voxels that hold samples, never by querying the whole grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..core import categories
from ..core.conventions import FRONT_TO_BLENDER
from ..core.objio import read_mesh
from ..core.raw_contract import Job, ViewSpec
from ..core.volume_grid import (
    SparseVolume,
    VolumeSettings,
    for_view,
    frustum_outside,
    grid_to_camera,
    in_frustum,
)

if TYPE_CHECKING:
    from .view_context import ViewContext

SPACING = 0.8  # lattice spacing along a triangle's longest edge, in voxels
LATTICE_BOUND = SPACING / math.sqrt(3)  # voxels: no surface point farther from a sample (0.462)
DISTANCE_BOUND = LATTICE_BOUND + 1 / 32  # voxels: a stored distance against the true one, rounding included (0.493)


@dataclass
class LabelledSurfaces:
    """A house's labelled triangles in the world frame: class and segment id (a thing's pass index, the
    id its panoptic PNG pixels carry; 0 for stuff) per triangle."""

    tris: np.ndarray  # (M, 3, 3)
    semantic: np.ndarray  # (M,) uint8
    segment: np.ndarray  # (M,) uint32

    @classmethod
    def of_house(cls, job: Job, future_root: str | Path) -> LabelledSurfaces:
        stuff = set(categories.stuff_ids(job.config.classes))
        tris, sem, seg = [], [], []
        c3 = FRONT_TO_BLENDER[:3, :3]
        for m in job.stuff:
            if m.category_id in stuff:
                v = np.asarray(m.vertices, dtype=np.float64).reshape(-1, 3) @ c3  # Blender -> world
                t = v[np.asarray(m.faces, dtype=np.int64).reshape(-1, 3)]
                tris.append(t)
                sem.append(np.full(len(t), m.category_id))
                seg.append(np.zeros(len(t)))
        for inst in job.instances:
            if inst.thing:
                v, f = _mesh(str(Path(future_root) / inst.model))
                o2w = np.asarray(inst.object_to_world, dtype=np.float64)
                t = (v @ o2w[:3, :3].T + o2w[:3, 3])[f]
                tris.append(t)
                sem.append(np.full(len(t), inst.category_id))
                seg.append(np.full(len(t), inst.pass_index))
        if not tris:
            return cls(np.zeros((0, 3, 3)), np.zeros(0, np.uint8), np.zeros(0, np.uint32))
        return cls(np.concatenate(tris), np.concatenate(sem).astype(np.uint8), np.concatenate(seg).astype(np.uint32))


@lru_cache(maxsize=64)
def _mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    return read_mesh(Path(path))


def lattice(tris: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on every triangle, no two lattice neighbours farther apart than `spacing`, and the index of
    the triangle each lies on."""
    longest = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max(1)
    steps = np.maximum(1, np.ceil(longest / spacing)).astype(int)
    pts, owner = [], []
    for n in np.unique(steps):
        sel = np.flatnonzero(steps == n)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        b = np.stack([i[keep], j[keep]], 1) / n  # barycentric weights of corners 1 and 2
        t = tris[sel]
        p = t[:, None, 0] + b[None, :, :1] * (t[:, None, 1] - t[:, None, 0]) + b[None, :, 1:] * (t[:, None, 2] - t[:, None, 0])
        pts.append(p.reshape(-1, 3))
        owner.append(np.repeat(sel, len(b)))
    if not pts:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.concatenate(pts), np.concatenate(owner)


def view_volume(surfaces: LabelledSurfaces, view: ViewSpec, width: int, height: int,
                s: VolumeSettings, seen: set[int] | None = None) -> tuple[SparseVolume, np.ndarray]:
    """The view's near-surface voxels, and the grid -> camera transform they are indexed by; with `seen`
    (the segments some pixel shows), the other things are left out of the grid."""
    K, w2c = np.asarray(view.K, float), np.asarray(view.world_to_camera, float)
    g2c = grid_to_camera(K, width, height, s)
    tris = surfaces.tris @ w2c[:3, :3].T + w2c[:3, 3]
    reach = s.truncation * s.voxel_size
    lo, hi = g2c[:3, 3] - reach, g2c[:3, 3] + (s.size - 1) * s.voxel_size + reach
    near = np.all(tris.max(1) >= lo, 1) & np.all(tris.min(1) <= hi, 1) & (tris.max(1)[:, 2] > 0)
    if seen is not None:
        near &= (surfaces.segment == 0) | np.isin(surfaces.segment, list(seen))
    near = np.flatnonzero(near)
    pts, owner = lattice(tris[near], SPACING * s.voxel_size)
    keep = in_frustum(pts, K, width, height, s)
    pts, owner = pts[keep], near[owner[keep]]
    if not len(pts):
        return _empty(), g2c
    # a sample nearer than the truncation to a voxel's centre lies in a voxel whose centre is less than
    # truncation + 1/2 away along every axis: a cube of that radius around the voxels with samples holds the
    # band (a sample beyond the grid's side marks the voxel nearest it inside, which is nearer still)
    r = math.ceil(s.truncation + 0.5) - 1
    idx = np.floor((pts - g2c[:3, 3]) / s.voxel_size + 0.5).astype(np.int64)  # the voxel each sample is in
    idx = np.clip(idx[np.all((idx >= -r) & (idx < s.size + r), 1)], 0, s.size - 1)
    held = np.zeros((s.size,) * 3, bool)
    held[tuple(idx.T)] = True
    for axis in range(3):
        held = ndimage.maximum_filter1d(held, 2 * r + 1, axis=axis)
    cand = np.argwhere(held)
    centres = cand * s.voxel_size + g2c[:3, 3]
    inside = in_frustum(centres, K, width, height, s)  # outside, the frustum mask leaves voxels out anyway
    cand, centres = cand[inside], centres[inside]
    # unbalanced, leaves of 32: on lattices 3-4x and then 1.3x faster queries than the defaults (bench/volume_cost.py)
    tree = cKDTree(pts, leafsize=32, balanced_tree=False, compact_nodes=False)
    d, nearest = tree.query(centres, distance_upper_bound=reach, workers=-1)
    ok = d < reach
    tri = owner[nearest[ok]]
    return SparseVolume(cand[ok], (d[ok] / s.voxel_size).astype(np.float32), surfaces.semantic[tri],
                        surfaces.segment[tri]), g2c


def _empty() -> SparseVolume:
    return SparseVolume(np.zeros((0, 3), np.int64), np.zeros(0, np.float32), np.zeros(0, np.uint8),
                        np.zeros(0, np.uint16))


def produce(ctx: ViewContext) -> dict:
    """The hook convert calls (outputs.py): the view's grid file, and its record: the transform, and every
    thing with voxels (its segment id, the one its panoptic pixels carry; `visible` when it has a modal
    mask: merge gives it the annotation's id, global_ids the others ids of their own)."""
    width, height = ctx.meta.config.width, ctx.meta.config.height
    s = for_view(VolumeSettings(**(ctx.settings or {})), ctx.view.K, width, height)
    surfaces = ctx.per_house("volume", lambda: LabelledSurfaces.of_house(ctx.job, ctx.rays.future))
    visible = {i.pass_index for i in ctx.image.instances}
    vol, g2c = view_volume(surfaces, ctx.view, width, height, s, visible if s.unseen == "drop" else None)
    vol.save(ctx.path("volume"), s.size, s.truncation)
    by_pass = {i.pass_index: i for i in ctx.meta.instances if i.thing}
    things = [{"segment_id": int(p), "category_id": by_pass[p].category_id, "jid": by_pass[p].jid,
               "visible": int(p) in visible} for p in np.unique(vol.segment) if p]
    return {"file": ctx.ds.rel("volume", ctx.split, ctx.image.stem), "grid_to_camera": g2c.round(9).tolist(),
            "voxel_size": s.voxel_size, "size": s.size, "truncation": s.truncation, "grid": s.grid, "unseen": s.unseen,
            "frustum_outside": round(frustum_outside(ctx.view.K, width, height, s), 4),
            "depth_range": [s.depth_min, s.depth_max], "voxels": len(vol.distance), "things": things}


def global_ids(record: dict, ann_of: dict[int, int], next_id: int) -> tuple[dict, int]:
    """merge's ids in the record: a visible thing's is its annotation's; a thing in the grid that no pixel
    sees gets the next free one (it is in no annotation file)."""
    things = []
    for t in record["things"]:
        if t["visible"]:
            things.append({**t, "id": ann_of[t["segment_id"]]})
        else:
            things.append({**t, "id": next_id})
            next_id += 1
    return {**record, "things": things}, next_id
