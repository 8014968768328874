"""validate's `normals` and `albedo` checks: the file opens at the image's size; normals are finite, of
unit length on every surface (0 only where there is none) and face the camera; albedo is not black."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .checks import Check
    from .image_context import ImageContext


def _read(ctx: ImageContext, kind: str, c: Check, channels: int) -> np.ndarray | None:
    p, shape = ctx.path(kind), (ctx.image.height, ctx.image.width, channels)
    try:
        arr = ctx.read(kind)
    except Exception as e:  # OpenEXR and PIL raise several types for missing / foreign files
        c(False, f"{p}: {type(e).__name__}: {e}")
        return None
    return arr if c(arr.shape == shape, lambda: f"{p}: shape {arr.shape} != {shape}") else None


def normals(ctx: ImageContext, c: Check) -> None:
    from .checks import SEAM_FRACTION, SEAM_MIN

    p = ctx.path("normals")
    if (n := _read(ctx, "normals", c, 3)) is None:
        return
    if not c(bool(np.isfinite(n).all()), lambda: f"{p}: {int((~np.isfinite(n)).any(-1).sum())} normals are NaN "
             "or infinite"):
        return
    length = np.linalg.norm(n, axis=-1)
    surf = length > 0
    c(bool(np.all(np.abs(length[surf] - 1) < 1e-3)), f"{p}: normals not of unit length")
    try:
        depth = ctx.read("depth")
    except Exception:  # already a finding of the files check
        depth = None
    if depth is not None and depth.shape == surf.shape:
        missing = int(((depth > 0) & ~surf).sum())
        c(missing <= max(SEAM_MIN, SEAM_FRACTION * depth.size), lambda: f"{p}: {missing} pixels with a surface "
          "(depth > 0) have no normal")
    vs, us = np.nonzero(surf)
    rays = np.column_stack([us, vs, np.ones(len(us))]) @ np.linalg.inv(np.array(ctx.image.K, dtype=float)).T
    facing = float(np.mean(np.einsum("ij,ij->i", n[surf], rays) < 0)) if len(us) else 1.0
    c(facing >= 0.99, lambda: f"{p}: only {facing:.1%} of the normals face the camera")


def albedo(ctx: ImageContext, c: Check) -> None:
    if (a := _read(ctx, "albedo", c, 3)) is not None:
        c(int(a.max()) > 8, lambda: f"{ctx.path('albedo')}: albedo is black")
