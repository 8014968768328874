"""`--normals` and `--albedo` (post): the id pass's Normal and Diffuse Color passes, through the pixel
centres like its depth, turned into dataset files."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.conventions import FRONT_TO_BLENDER
from ..core.exrio import write_vectors
from ..core.image_files import linear_to_srgb, save_png_rgb

if TYPE_CHECKING:
    from .view_context import ViewContext


def normals(ctx: ViewContext) -> None:
    """Unit normals in the OpenCV camera frame (Blender gives world normals in its own frame), 0 where
    the pixel sees no surface."""
    ids, v = ctx.passes, ctx.view
    n = ids["Normal"].reshape(-1, 3) @ FRONT_TO_BLENDER[:3, :3]  # Blender world -> 3D-FRONT world
    n = n @ np.array(v.world_to_camera)[:3, :3].T  # -> OpenCV camera
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(length > 1e-6, n / np.maximum(length, 1e-12), 0.0).reshape(ids["Normal"].shape)
    n[~((ids["Depth"] > 0) & (ids["Depth"] < v.far))] = 0.0
    write_vectors(ctx.path("normals"), n.astype(np.float32))


def albedo(ctx: ViewContext) -> None:
    save_png_rgb(linear_to_srgb(ctx.passes["Diffuse Color"][..., :3]), ctx.path("albedo"))
