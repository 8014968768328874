"""Layout depth and amodal silhouettes of one house, ray cast through the pixel centres.

Rendering each thing alone (and the walls alone) costs Cycles a BVH rebuild per pass and a render
per group; casting the same rays against the very triangles Blender rendered (the job's stuff meshes,
the raw models placed by their instance matrices) costs a fraction of that and is exact at the pixel
centres K describes. The layout BVH is built once per house; a model's lazily, kept for the houses after.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ..core import categories, openings
from ..core.conventions import FRONT_TO_BLENDER
from ..core.objio import read_mesh
from ..core.raw_contract import InstanceSpec, Job, ViewSpec
from ..core.raycast import RayScene, bvh_silhouette, depth_image, pixel_rays


class HouseRays:
    def __init__(self, job: Job, future_root: str | Path):
        self.future = Path(future_root)  # the models are read from here (the job's paths may be stale)
        c3 = FRONT_TO_BLENDER[:3, :3]
        tris = []
        for m in job.stuff:
            if m.category_id in categories.LAYOUT_IDS:  # walls, floors, ceilings: what layout depth shows
                v = np.asarray(m.vertices, dtype=np.float64).reshape(-1, 3) @ c3  # Blender -> world
                tris.append(v[np.asarray(m.faces, dtype=np.int64).reshape(-1, 3)])
        self.layout = RayScene(np.concatenate(tris) if tris else np.zeros((0, 3, 3)))
        self.windows = [op for op in job.openings if op.category_id == categories.WINDOW]
        self.classes = job.config.classes

    def model_path(self, inst: InstanceSpec) -> Path:
        return self.future / inst.model

    def layout_depth(self, view: ViewSpec, width: int, height: int) -> np.ndarray:
        return depth_image(self.layout, np.array(view.K), np.array(view.world_to_camera), width, height,
                           view.near, view.far)

    def through_windows(self, view: ViewSpec, width: int, height: int, depth: np.ndarray) -> np.ndarray:
        """Pixels that see the outdoors or a window's own reveal through a window (`extended` only): their
        first surface (planar `depth`, 0 = none) lies behind the window's room-side face."""
        if self.classes != "extended" or not self.windows:
            return np.zeros((height, width), bool)
        origins, dirs = pixel_rays(np.array(view.K), np.array(view.world_to_camera), width, height)
        t_hit = np.where(depth.ravel() > 0, depth.ravel(), np.inf)
        return openings.seen_through_windows(self.windows, origins, dirs, t_hit).reshape(height, width)

    def amodal_mask(self, inst: InstanceSpec, view: ViewSpec, width: int, height: int,
                   visible: np.ndarray | None = None) -> np.ndarray:
        """The thing's full silhouette in the view, nothing else in the way, united with its `visible`
        pixels (no ray is cast there: they are on it)."""
        scene, v = model_bvh(str(self.model_path(inst)))
        o2c = np.array(view.world_to_camera) @ np.array(inst.object_to_world)  # model frame -> camera
        return bvh_silhouette(scene, v, o2c, np.array(view.K), width, height, view.near, view.far, visible)


@lru_cache(maxsize=64)
def model_bvh(obj_path: str) -> tuple[RayScene, np.ndarray]:
    """One BVH per model in its own frame, shared by its instances and, within a post process, by the
    houses that place it again (3D-FUTURE models recur from house to house)."""
    v, t = read_mesh(Path(obj_path))
    return RayScene(v[t]), v
