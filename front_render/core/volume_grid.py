"""The camera-aligned voxel grid of `--volume` (PAN3D's frustum grid): where its voxels are, which lie in
the camera frustum, and its files decoded into dense grids. Writers (post), validate, the reader and the
panoptic-reconstruction export share it.

The grid is built as PAN3D's model builds it (lib/structures/frustum.py and sparse_projection.py of
xheon/panoptic-reconstruction): the intrinsics brought to the half-resolution depth image by their
`adjust_intrinsic`, the frustum between `depth_min` and `depth_max` through depth pixel coordinates 0..W/2
and 0..H/2, its axis-aligned box in the OpenCV camera frame cut into voxels of `voxel_size` and centred in
a `size`³ grid by (size - dims) // 2. Voxel (i, j, k) has its centre at `grid_to_camera @ [i, j, k, 1]`;
at PAN3D's K that is their camera2frustum (114.7484, 85.8808, -13.3333 voxels, their issue 16) plus their
padding (12, 41, 34). At PAN3D's intrinsics (fov 46.8°) 256 voxels of 3 cm hold the frustum; real
3D-FRONT cameras (42-87°) need more. `grid="fit"` (the default) makes each view's voxel as large as its
frustum needs (never smaller than `voxel_size`, so PAN3D's own K keeps their exact grid), so every
visible thing up to `depth_max` has voxels; `grid="pan3d"` keeps `voxel_size` and loses the sides of a
wider frustum. The view's record holds the voxel it got and the share of its frustum outside the grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .volume_settings import GRIDS, UNSEEN, VolumeSettings, settings_of

__all__ = ["GRIDS", "UNSEEN", "VolumeSettings", "settings_of"]  # their home is volume_settings (no numpy)

FREE = 0  # semantic and instance value of a voxel far from every surface


def pan3d_depth_intrinsics(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """K brought to the half-resolution depth image PAN3D's model projects with (their
    `adjust_intrinsic`: the focal lengths by the size ratio, the principal point by (w - 1) / (W - 1))."""
    w, h = width // 2, height // 2
    Kd = np.array(K, float)
    Kd[0, 0] *= math.floor(h * width / height) / width
    Kd[1, 1] *= h / height
    Kd[0, 2] *= (w - 1) / (width - 1)
    Kd[1, 2] *= (h - 1) / (height - 1)
    return Kd


def frustum_box(K: np.ndarray, width: int, height: int, s: VolumeSettings) -> tuple[np.ndarray, np.ndarray]:
    """Lower corner and extent of the frustum's box (camera frame, m), built as PAN3D's model builds it
    (module docstring), so its grid and ours are the same voxels."""
    Kinv = np.linalg.inv(pan3d_depth_intrinsics(K, width, height))
    us, vs = (0.0, float(width // 2)), (0.0, float(height // 2))
    pts = np.array([Kinv @ [u * z, v * z, z] for z in (s.depth_min, s.depth_max) for u in us for v in vs])
    return pts.min(0), pts.max(0) - pts.min(0)


def holds_frustum(K: np.ndarray, width: int, height: int, s: VolumeSettings) -> bool:
    """The frustum's corners (pixel edges -0.5 and W - 0.5 at both depth limits) lie in the grid's voxels:
    the frustum is convex and the grid a box, so then all of it does."""
    g2c = grid_to_camera(K, width, height, s)
    Kinv = np.linalg.inv(K)
    pts = np.array([Kinv @ [u * z, v * z, z] for z in (s.depth_min, s.depth_max)
                    for u in (-0.5, width - 0.5) for v in (-0.5, height - 0.5)])
    idx = (pts - g2c[:3, 3]) / s.voxel_size
    return bool(np.all((idx >= -0.5) & (idx < s.size - 0.5)))


def grid_to_camera(K, width: int, height: int, s: VolumeSettings) -> np.ndarray:
    """4×4: a voxel's integer index (i, j, k) -> its centre in the OpenCV camera frame (m)."""
    lo, extent = frustum_box(np.asarray(K, float), width, height, s)
    dims = np.array([math.ceil(e / s.voxel_size - 1e-9) for e in extent])
    pad = (s.size - dims) // 2  # negative where the frustum is wider than the grid: its sides are cut
    m = np.eye(4)
    m[:3, :3] *= s.voxel_size
    m[:3, 3] = lo + (0.5 - pad) * s.voxel_size
    return m


def in_frustum(points: np.ndarray, K: np.ndarray, width: int, height: int, s: VolumeSettings) -> np.ndarray:
    """Camera-frame points between the depth limits that project inside the image."""
    z = points[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * points[..., 0] / z + K[0, 2]
        v = K[1, 1] * points[..., 1] / z + K[1, 2]
    return ((z >= s.depth_min) & (z <= s.depth_max) & (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5)
            & (v <= height - 0.5))


def frustum_mask(K, width: int, height: int, s: VolumeSettings) -> np.ndarray:
    """The voxels whose centres lie in the camera frustum (by axis, broadcast: no size³ x 3 array)."""
    K = np.asarray(K, float)
    g2c = grid_to_camera(K, width, height, s)
    i = np.arange(s.size, dtype=np.float64)
    x, y, z = (i * g2c[a, a] + g2c[a, 3] for a in range(3))
    x, y, z = x[:, None, None], y[None, :, None], z[None, None, :]
    u, v = K[0, 0] * x / z + K[0, 2], K[1, 1] * y / z + K[1, 2]
    return ((z >= s.depth_min) & (z <= s.depth_max) & (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5)
            & (v <= height - 0.5))


def frustum_outside(K, width: int, height: int, s: VolumeSettings, n: int = 48) -> float:
    """The share of the frustum's volume (between the depth limits) whose points lie outside the grid, by
    the midpoint rule over pixel coordinates and depth (the volume element grows as z²)."""
    K = np.asarray(K, float)
    g2c = grid_to_camera(K, width, height, s)
    u = (np.arange(n) + 0.5) / n * width
    v = (np.arange(n) + 0.5) / n * height
    z = s.depth_min + (np.arange(n) + 0.5) / n * (s.depth_max - s.depth_min)
    uu, vv, zz = np.meshgrid(u, v, z, indexing="ij")
    pts = np.stack([(uu - K[0, 2]) / K[0, 0] * zz, (vv - K[1, 2]) / K[1, 1] * zz, zz], -1)
    idx = (pts - g2c[:3, 3]) / s.voxel_size
    inside = np.all((idx >= -0.5) & (idx < s.size - 0.5), -1)
    w = zz**2
    return float(w[~inside].sum() / w.sum())


@dataclass
class SparseVolume:
    """The near-surface voxels of one view: index, distance to the nearest surface in voxels, and that
    surface's class and segment id (a thing's panoptic PNG id; 0 for stuff).

    On disk (`.npz`): `mask`, the grid's voxels held (np.packbits of the C-order size³ grid), and per
    held voxel in that order `distance` (uint8, in units of `unit` voxels: 1/16 while the truncation
    allows), `semantic` (uint8) and `segment` (uint16): about 1 MB per view at PAN3D's settings, where
    the voxel list with float distances took 6."""

    locations: np.ndarray  # (N, 3) int, C order of the grid
    distance: np.ndarray  # (N,) float32, voxels
    semantic: np.ndarray  # (N,) uint8 category id
    segment: np.ndarray  # (N,) uint16

    def save(self, path: Path, size: int, truncation: float) -> None:
        from .atomic import atomic_path

        unit = max(1 / 16, truncation / 255)
        mask = np.zeros((size,) * 3, bool)
        mask[tuple(self.locations.T)] = True
        order = np.argsort(np.ravel_multi_index(tuple(self.locations.T), mask.shape))
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, mask=np.packbits(mask), size=np.int64(size), unit=np.float64(unit),
                                distance=np.minimum(np.round(self.distance[order] / unit), 255).astype(np.uint8),
                                semantic=self.semantic[order].astype(np.uint8), segment=self.segment[order].astype(np.uint16))

    @classmethod
    def load(cls, path: Path, size: int | None = None) -> SparseVolume:
        """The file, checked (keys, dtypes, shapes, finite values, and `size`, the record's grid, where
        given): a damaged one is a DamagedError naming it and the array."""
        from .outputs import DamagedError, npz_arrays

        z = npz_arrays(path, {"mask": ("u", 1), "size": ("iu", 0), "unit": ("f", 0), "distance": ("u", 1),
                              "semantic": ("u", 1), "segment": ("u", 1)})
        n = int(z["size"])
        if not 0 < n <= 1024 or (size is not None and n != size):
            raise DamagedError(path, "size", f"{n}, not the grid's {size}" if size else f"{n} is no grid size")
        if len(z["mask"]) != -(-n**3 // 8) or not 0 < float(z["unit"]) <= 1:
            raise DamagedError(path, "mask", f"{len(z['mask'])} bytes or unit {float(z['unit'])} do not fit a {n}³ grid")
        mask = np.unpackbits(z["mask"], count=n**3).reshape((n,) * 3).astype(bool)
        held = int(mask.sum())
        if any(len(z[k]) != held for k in ("distance", "semantic", "segment")):
            raise DamagedError(path, "distance", f"{held} voxels held, but distance, semantic and segment hold "
                               f"{[len(z[k]) for k in ('distance', 'semantic', 'segment')]}")
        return cls(np.argwhere(mask), z["distance"].astype(np.float32) * float(z["unit"]), z["semantic"],
                   z["segment"])

    def grids(self, record: dict, K, width: int, height: int) -> dict[str, np.ndarray]:
        """What a model trains on, from the image's `volume` record: `distance` (voxels), `semantic`,
        `instance` (the thing's id: its annotation's where a pixel sees it) and `frustum_mask`."""
        s = settings_of(record)
        out = self.dense(s.size, s.truncation)
        lut = np.zeros(int(out["segment"].max()) + 1, np.uint32)
        for t in record["things"]:
            if t["segment_id"] < len(lut):
                lut[t["segment_id"]] = t["id"]
        out["instance"] = lut[out.pop("segment")]
        out["frustum_mask"] = frustum_mask(K, width, height, s)
        return out

    def dense(self, size: int, truncation: float) -> dict[str, np.ndarray]:
        """Dense grids: `distance` (float32, voxels, `truncation` where nothing is near), `semantic` and
        `segment` (0 where nothing is near)."""
        i, j, k = self.locations.T.astype(np.intp)
        out: dict[str, np.ndarray] = {"distance": np.full((size,) * 3, truncation, np.float32),
                                      "semantic": np.zeros((size,) * 3, np.uint8),
                                      "segment": np.zeros((size,) * 3, np.uint16)}
        for name, values in (("distance", self.distance), ("semantic", self.semantic), ("segment", self.segment)):
            out[name][i, j, k] = values
        return out


def first_surface(dense_distance: np.ndarray, dense_semantic: np.ndarray, g2c: np.ndarray, K, width: int,
                  height: int, s: VolumeSettings, within: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The grid seen from the camera: per pixel, the class and depth of the first voxel along its ray
    (half-voxel steps from depth_min) closer than `within` voxels to a surface; class 0 and depth 0
    where none is. It should match the panoptic labels and depth of the same view."""
    K = np.asarray(K, float)
    vv, uu = np.mgrid[0:height, 0:width]
    d = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu, float)], -1).reshape(-1, 1, 3)
    cls = np.zeros(width * height, np.uint8)
    depth = np.zeros(width * height, np.float32)
    todo = np.arange(width * height)
    zs = np.arange(s.depth_min, s.depth_max, s.voxel_size / 2)
    for z0 in range(0, len(zs), 32):  # 32 steps at a time: memory stays a few MB per pixel row block
        z = zs[z0:z0 + 32]
        ijk = np.floor((d[todo] * z[None, :, None] - g2c[:3, 3]) / s.voxel_size + 0.5).astype(np.int64)
        ok = np.all((ijk >= 0) & (ijk < s.size), -1)
        ijk = np.where(ok[..., None], ijk, 0)
        hit = ok & (dense_distance[ijk[..., 0], ijk[..., 1], ijk[..., 2]] < within)
        any_hit = hit.any(1)
        first = hit.argmax(1)
        rows = todo[any_hit]
        cls[rows] = dense_semantic[tuple(ijk[any_hit, first[any_hit]].T)]
        depth[rows] = z[first[any_hit]]
        todo = todo[~any_hit]
        if not len(todo):
            break
    return cls.reshape(height, width), depth.reshape(height, width)


def for_view(s: VolumeSettings, K, width: int, height: int) -> VolumeSettings:
    """The settings of one view's grid: under `fit`, the voxel grown (1 % at a time) until the whole
    frustum lies in `size` of them (idempotent: a view's own settings give themselves back)."""
    if s.grid != "fit":
        return s
    K = np.asarray(K, float)
    _, extent = frustum_box(K, width, height, s)
    grown = replace(s, voxel_size=max(s.voxel_size, float(extent.max()) / s.size))
    while not holds_frustum(K, width, height, grown):
        grown = replace(grown, voxel_size=grown.voxel_size * 1.01)
    return s if grown.voxel_size == s.voxel_size else grown
