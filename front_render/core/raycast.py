"""Ray casting through Embree (embreex): camera rays through pixel centres, and first hits for the
camera sampler.

Used where a render would be the slow way to know what a ray hits: amodal silhouettes (each thing
alone), layout depth (walls, floors, ceilings alone), validate's pose check and the camera sampler.
The triangles are the ones Blender renders (the job's stuff meshes, the raw models placed by their
instance matrices), and the rays go exactly through the pixel centres K describes.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from embreex import mesh_construction, rtcore_scene

from .conventions import transform_points

MISS = 1e30  # embree reports a miss as a huge tfar


class RayScene:
    """One Embree BVH over (M, 3, 3) triangles; first hit of many rays at once."""

    def __init__(self, tris: np.ndarray):
        self.n = len(tris)
        self._scene = rtcore_scene.EmbreeScene()
        if self.n:
            mesh_construction.TriangleMesh(self._scene, np.ascontiguousarray(tris, dtype=np.float32))

    def first_hits(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t, triangle index) per ray; t is in units of each direction's length; miss = (inf, -1)."""
        n = len(dirs)
        if self.n == 0 or n == 0:
            return np.full(n, np.inf), np.full(n, -1, dtype=np.int64)
        o = np.ascontiguousarray(np.broadcast_to(origins, (n, 3)), dtype=np.float32)
        res = self._scene.run(o, np.ascontiguousarray(dirs, dtype=np.float32), output=1)
        hit = (res["geomID"] >= 0) & (res["tfar"] < MISS)
        t = np.where(hit, res["tfar"].astype(np.float64), np.inf)
        return t, np.where(hit, res["primID"].astype(np.int64), -1)


def _to_world(d_cam: np.ndarray, world_to_camera: np.ndarray, near: float) -> tuple[np.ndarray, np.ndarray]:
    """World-space origins on the near plane and directions for camera-frame directions with z = 1, so a
    hit at t lies at planar depth near + t. Any affine `world_to_camera` works (e.g. model -> camera with
    scale): the ray parameter survives affine maps."""
    c2w = np.linalg.inv(world_to_camera)
    dirs = d_cam @ c2w[:3, :3].T
    return c2w[:3, 3] + near * dirs, dirs


def pixel_rays(K: np.ndarray, world_to_camera: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """World origins and directions of the rays through every pixel centre, row-major; a hit at t lies
    at planar depth t."""
    return _to_world(camera_directions(_key(K), width, height).reshape(-1, 3), world_to_camera, 0.0)


def depth_image(scene: RayScene, K: np.ndarray, world_to_camera: np.ndarray, width: int, height: int,
                near: float, far: float, box: tuple[int, int, int, int] | None = None,
                only: np.ndarray | None = None) -> np.ndarray:
    """Planar depth of the first hit through every pixel centre (0 = none within [near, far]).
    `box` = (x0, y0, x1, y1) limits the rays to that pixel range (inclusive), `only` (H, W bool) to
    those pixels; elsewhere it stays 0."""
    x0, y0, x1, y1 = box if box is not None else (0, 0, width - 1, height - 1)
    out = np.zeros((height, width), np.float32)
    if x1 < x0 or y1 < y0:
        return out
    sel = np.ones((y1 - y0 + 1, x1 - x0 + 1), bool) if only is None else only[y0:y1 + 1, x0:x1 + 1]
    d_cam = camera_directions(_key(K), width, height)[y0:y1 + 1, x0:x1 + 1][sel]
    o, d = _to_world(d_cam, world_to_camera, near)
    t, _ = scene.first_hits(o, d)
    z = near + t
    out[y0:y1 + 1, x0:x1 + 1][sel] = np.where(np.isfinite(t) & (z < far), z, 0.0)
    return out


def _key(K: np.ndarray) -> tuple:
    return tuple(np.asarray(K, dtype=np.float64).ravel().tolist())


@lru_cache(maxsize=8)
def camera_directions(K: tuple, width: int, height: int) -> np.ndarray:
    """(H, W, 3) camera-frame ray directions (z = 1) through every pixel centre: the same for every
    ray cast of a view, so computed once per intrinsics."""
    vs, us = np.mgrid[0:height, 0:width]
    pix = np.column_stack([us.ravel(), vs.ravel()]).astype(np.float64)
    K_inv = np.linalg.inv(np.array(K).reshape(3, 3))
    d: np.ndarray = np.column_stack([pix, np.ones(len(pix))]) @ K_inv.T
    d /= d[:, 2:3]
    d.flags.writeable = False
    return d.reshape(height, width, 3)


def bvh_silhouette(scene: RayScene, vertices: np.ndarray, object_to_camera: np.ndarray, K: np.ndarray,
                     width: int, height: int, near: float, far: float = np.inf,
                     known: np.ndarray | None = None) -> np.ndarray:
    """Pixels whose centre ray hits a model whose BVH (`scene`) is built in its own frame, placed by
    `object_to_camera`. Rays go into the model frame (an affine map keeps their parameter), so one BVH
    serves every instance; only the pixel box of the placed vertices is cast, and not the `known`
    pixels (already known to be on it: they are in the result without a ray)."""
    box = pixel_box(transform_points(object_to_camera, vertices), K, width, height, near)
    if box is None:
        return np.zeros((height, width), bool) if known is None else known.copy()
    hit = depth_image(scene, K, object_to_camera, width, height, near, far, box,
                      None if known is None else ~known) > 0
    return hit if known is None else hit | known


def mesh_silhouette(vertices: np.ndarray, triangles: np.ndarray, object_to_camera: np.ndarray, K: np.ndarray,
               width: int, height: int, near: float = 1e-3) -> np.ndarray:
    """Pixels whose centre ray hits the mesh placed by `object_to_camera`."""
    return bvh_silhouette(RayScene(vertices[triangles]), vertices, object_to_camera, K, width, height, near)


def pixel_box(points_cam: np.ndarray, K: np.ndarray, width: int, height: int,
              near: float) -> tuple[int, int, int, int] | None:
    """Inclusive pixel range whose centres can see camera-frame `points`' hull; the whole image when a
    point lies behind the near plane; None when all are behind it."""
    z = points_cam[:, 2]
    if np.all(z < near):
        return None
    if np.any(z < near):
        return 0, 0, width - 1, height - 1
    uv = (points_cam @ K.T)[:, :2] / z[:, None]
    x0, y0 = np.floor(uv.min(0)).astype(int)
    x1, y1 = np.ceil(uv.max(0)).astype(int)
    return max(x0, 0), max(y0, 0), min(x1, width - 1), min(y1, height - 1)
