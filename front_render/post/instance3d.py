"""3D annotation of one thing in one view: pose in the camera frame, 3D box, boundary flag."""

from __future__ import annotations

import numpy as np

from ..core.conventions import inside_image, transform_points
from ..core.objio import box_corners


def instance_3d(object_to_world: np.ndarray, world_to_camera: np.ndarray, K: np.ndarray, vertices: np.ndarray,
                width: int, height: int, near: float) -> dict:
    o2c = world_to_camera @ object_to_world
    pc = transform_points(o2c, vertices)
    lo, hi = vertices.min(0), vertices.max(0)
    corners = transform_points(o2c, box_corners(lo, hi))
    centre = transform_points(o2c, ((lo + hi) / 2)[None])[0]
    boundary = not inside_image(K, pc, width, height, near)
    return {
        "object_to_camera": o2c.round(9).tolist(),
        "bbox3d": corners.round(6).tolist(),
        "z_center": round(float(centre[2]), 6),
        "depth_extent": round(float(pc[:, 2].max() - pc[:, 2].min()), 6),
        "boundary": boundary,
    }
