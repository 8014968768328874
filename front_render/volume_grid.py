"""The camera-aligned voxel grid of `--volume` (PAN3D's frustum grid): where its voxels are, which lie in
the camera frustum, and its files decoded into dense grids. Writers (post), validate, the reader and the
panoptic-reconstruction export share it.

The grid follows Dahnert et al.'s construction: the frustum between `depth_min` and `depth_max` through
the image, its axis-aligned box in the OpenCV camera frame cut into voxels of `voxel_size`
and centred in a `size`³ grid. Voxel (i, j, k) has its centre at `grid_to_camera @ [i, j, k, 1]`.
At PAN3D's intrinsics (fov 46.8°) 256 voxels of 3 cm hold the frustum; real 3D-FRONT cameras (42-87°)
need more. `grid="fit"` (the default) makes each view's voxel as large as its frustum needs (never smaller
than `voxel_size`: PAN3D's own K keeps 3 cm), so every visible thing up to `depth_max` has voxels;
`grid="pan3d"` keeps `voxel_size` and loses the sides of a wider frustum. The view's record holds the
voxel it got and the share of its frustum outside the grid.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

FREE = 0  # semantic and instance value of a voxel far from every surface
GRIDS = ("fit", "pan3d")


@dataclass(frozen=True)
class VolumeSettings:
    """PAN3D's values by default (lib/config/defaults.py of xheon/panoptic-reconstruction)."""

    size: int = 256
    voxel_size: float = 0.03  # m
    depth_min: float = 0.4  # m
    depth_max: float = 6.0  # m
    truncation: float = 12.0  # voxels: the distance stored; farther voxels are not stored
    grid: str = "fit"  # fit: per view, the voxel that holds the frustum; pan3d: voxel_size always

    def __post_init__(self):
        if not (8 <= self.size <= 1024 and self.voxel_size > 0 and 0 < self.depth_min < self.depth_max
                and self.truncation >= 1 and self.grid in GRIDS):
            from .errors import UsageError

            raise UsageError(f"--volume settings: size 8..1024, voxel size > 0, 0 < depth min < depth max, "
                             f"truncation >= 1 voxel and grid one of {GRIDS}; got {self}")

    def as_dict(self) -> dict:
        return asdict(self)

    def for_view(self, K, width: int, height: int) -> VolumeSettings:
        """The settings of one view's grid: under `fit`, the voxel grown until `size` of them span the
        frustum's box along its longest side (idempotent: a view's own settings give themselves back)."""
        if self.grid != "fit":
            return self
        _, extent = _frustum_box(np.asarray(K, float), width, height, self)
        need = float(extent.max()) / self.size * (1 + 1e-9)  # the ceil in grid_to_camera stays at `size`
        return self if need <= self.voxel_size else replace(self, voxel_size=need)


def _frustum_box(K: np.ndarray, width: int, height: int, s: VolumeSettings) -> tuple[np.ndarray, np.ndarray]:
    """Lower corner and extent of the frustum's box (camera frame, m), built as PAN3D builds it (corners
    through pixel coordinates 0 and W, 0 and H), so its grid and ours are the same voxels."""
    Kinv = np.linalg.inv(K)
    us, vs = (0.0, float(width)), (0.0, float(height))
    pts = np.array([Kinv @ [u * z, v * z, z] for z in (s.depth_min, s.depth_max) for u in us for v in vs])
    return pts.min(0), pts.max(0) - pts.min(0)


def grid_to_camera(K, width: int, height: int, s: VolumeSettings) -> np.ndarray:
    """4×4: a voxel's integer index (i, j, k) -> its centre in the OpenCV camera frame (m)."""
    lo, extent = _frustum_box(np.asarray(K, float), width, height, s)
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


def settings_of(record: dict) -> VolumeSettings:
    """The settings an image's `volume` record was made with (a record without `grid` is older: PAN3D's)."""
    lo, hi = record["depth_range"]
    return VolumeSettings(size=record["size"], voxel_size=record["voxel_size"], depth_min=lo, depth_max=hi,
                          truncation=record["truncation"], grid=record.get("grid", "pan3d"))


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
