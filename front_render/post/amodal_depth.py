"""`--amodal-depth` (post): per thing, the planar depth of its own surface over its whole amodal mask.

Ray cast through the pixel centres of the thing's amodal mask against its model alone (placed by its
pose, the same BVH the amodal mask came from), so the part another object hides has the depth the
thing's surface has there. A visible pixel on the mask's very edge that the exact ray misses (modal
pixels come from Cycles' rays, up to 0.005 px off the centre) takes the id pass's depth.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core import masks
from ..core.exrio import read_depth
from ..core.outputs import write_box_crops
from ..core.raycast import depth_image
from .house_rays import model_bvh

if TYPE_CHECKING:
    from .view_context import ViewContext


def produce(ctx: ViewContext) -> None:
    v, W, H = ctx.view, ctx.meta.config.width, ctx.meta.config.height
    depth = read_depth(ctx.path("depth"))
    by_pass = {i.pass_index: i for i in ctx.meta.instances if i.thing}
    crops = []
    for thing in ctx.image.instances:
        full, modal = masks.decode(thing.amodal_segmentation), masks.decode(thing.segmentation)
        inst = by_pass[thing.pass_index]
        scene, _ = model_bvh(str(ctx.rays.model_path(inst)))
        o2c = np.array(v.world_to_camera) @ np.array(inst.object_to_world)
        d = depth_image(scene, np.array(v.K), o2c, W, H, v.near, v.far, only=full)
        crops.append((full.astype(bool), np.where(modal & (d == 0), depth, d)))
    write_box_crops(ctx.path("amodal_depth"), H, W, crops)
