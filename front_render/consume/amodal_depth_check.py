"""validate's `amodal_depth` check: every thing's amodal depth covers its amodal mask and nothing else,
equals the id pass's depth where the thing is visible and lies behind what hides it elsewhere."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core import masks

if TYPE_CHECKING:
    from .checks import Check
    from .image_context import ImageContext

TOLERANCE_M = 0.01  # + 0.5 % of the depth: Cycles' rays and the exact ones meet a slanted surface apart


def check(ctx: ImageContext, c: Check) -> None:
    from .checks import seams_only

    amodal, where = ctx.got["amodal"], f"{ctx.split} image {ctx.image.id}"
    try:
        arr, depth = ctx.read("amodal_depth"), ctx.read("depth")
    except (OSError, ValueError, KeyError) as e:
        c(False, f"{ctx.path('amodal_depth')}: {type(e).__name__}: {e}")
        return
    if not c(arr.shape == (len(amodal), *depth.shape), lambda: f"{where}: amodal depth has shape {arr.shape}, not "
             f"{(len(amodal), *depth.shape)} (one per annotation)"):
        return
    for d, a in zip(arr, amodal, strict=True):
        full, vis = masks.decode(a.segmentation).astype(bool), masks.decode(a.visible_mask).astype(bool)
        c(np.array_equal(d > 0, full), lambda a=a, d=d, full=full: f"annotation {a.id}: amodal depth covers "
          f"{int(((d > 0) & ~full).sum())} pixels outside its amodal mask and misses {int((full & ~(d > 0)).sum())}")
        tol = TOLERANCE_M + 0.005 * depth
        off = vis & (np.abs(d - depth) > tol)
        c(seams_only(off, int(vis.sum())), lambda a=a, off=off: f"annotation {a.id}: amodal depth differs from "
          f"the depth on {int(off.sum())} visible pixels")
        hidden = full & ~vis & (depth > 0)
        front = hidden & (d < depth - tol)
        c(seams_only(front, int(hidden.sum())), lambda a=a, front=front: f"annotation {a.id}: on {int(front.sum())} "
          "hidden pixels the amodal depth is in front of what hides it")
