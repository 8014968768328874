"""`--amodal-normals` (post): per thing, the unit normal of its own surface over its whole amodal mask, the
part another object hides too, facing the camera: in the OpenCV camera frame, or with
`--amodal-normals-frame object` in the raw model's own frame (its OBJ axes, the same for every view of a
model, as shape-learning code wants them).

Rays through the pixel centres of the thing's amodal mask meet its model alone (placed by its pose, the
BVH the mask came from, starting at the near plane as --amodal-depth's do); a pixel takes the normal of the
face its ray hits. A mask pixel on the very edge that the exact ray misses (the mask's rays are the same,
so only where the model's faces meet edge-on) takes the normal of the nearest pixel that was hit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args

from ..core.config import setting
from ..core.outputs import ViewOutput
from . import Plugin

if TYPE_CHECKING:
    import numpy as np

    from ..consume.checks import Check
    from ..consume.image_context import ImageContext
    from ..post.view_context import ViewContext

UNIT_TOLERANCE = 1e-3
Frame = Literal["camera", "object"]


@dataclass(frozen=True)
class AmodalNormalsSettings:
    frame: Frame = setting("camera", "the normals' frame: camera, OpenCV's (x right, y down, z forward); object, "
                           "the raw model's (object_to_camera's linear part, inverse transposed, takes them to "
                           "the camera)", choices=get_args(Frame), option="amodal-normals-frame")


OUTPUT = ViewOutput(
    "amodal_normals", "npz", "per thing, in annotation order, the unit normal (facing the camera; OpenCV camera "
    "frame, or the model's with `--amodal-normals-frame object`) of its own surface over its whole amodal mask, "
    "the occluded part too (0 elsewhere): `size` [H, W], `boxes` (N, 4) x, y, w, h and `values`, the boxes' "
    "float32 (h·w, 3) crops one after another", "ray cast in post", option="--amodal-normals",
    settings=AmodalNormalsSettings, decoder="plugin", sample_key="amodal_normals.npy")


def _normals(ctx: ViewContext, thing: Any, full: np.ndarray[Any, Any], frame: Frame) -> np.ndarray[Any, Any]:
    """(H, W, 3): the thing's face normals over `full`, facing the camera, in `frame`."""
    import numpy as np
    from scipy import ndimage

    from ..core.objio import read_mesh
    from ..core.raycast import pixel_rays
    from ..post.house_rays import model_bvh

    v, W, H = ctx.view, ctx.meta.config.width, ctx.meta.config.height
    inst = next(i for i in ctx.meta.instances if i.pass_index == thing.pass_index)
    path = ctx.rays.model_path(inst)
    scene, _ = model_bvh(str(path))
    verts, tris = read_mesh(path)
    o2c = np.array(v.world_to_camera) @ np.array(inst.object_to_world)
    origins, dirs = pixel_rays(np.array(v.K), o2c, W, H)  # model frame; a hit at t lies at planar depth t
    sel = full.ravel()
    t, prim = scene.first_hits(origins[sel] + v.near * dirs[sel], dirs[sel])
    hit = np.isfinite(t) & (v.near + t < v.far)
    e = verts[tris[prim[hit]]]
    n_model = np.cross(e[:, 1] - e[:, 0], e[:, 2] - e[:, 0])
    n_cam = n_model @ np.linalg.inv(o2c[:3, :3])  # normals go by the inverse transpose
    towards = -np.sign(np.einsum("ij,ij->i", n_cam, dirs[sel][hit] @ o2c[:3, :3].T))[:, None]
    n = n_cam if frame == "camera" else n_model
    n = n / np.linalg.norm(n, axis=1, keepdims=True) * towards  # edge-on (towards 0): left for the fill below
    out = np.zeros((H * W, 3), np.float32)
    out[np.flatnonzero(sel)[hit]] = n
    out = out.reshape(H, W, 3)
    missed = full & ~np.abs(out).any(-1)
    if missed.any() and hit.any():
        idx = ndimage.distance_transform_edt(missed | ~full, return_distances=False, return_indices=True)
        out[missed] = out[idx[0][missed], idx[1][missed]]
    return out


def produce(ctx: ViewContext) -> None:
    from ..core import masks
    from ..core.outputs import write_box_crops

    frame = AmodalNormalsSettings(**(ctx.settings or {})).frame
    crops = []
    for thing in ctx.image.instances:
        full = masks.decode(thing.amodal_segmentation).astype(bool)
        crops.append((full, _normals(ctx, thing, full, frame)))
    write_box_crops(ctx.path(OUTPUT.kind), ctx.meta.config.height, ctx.meta.config.width, crops, channels=3)


def decode(p: Path) -> np.ndarray[Any, Any]:
    """(N, H, W, 3) float32: the k-th thing's normals over its amodal mask."""
    from ..core.outputs import box_crops

    return box_crops(p, channels=3)


def check(ctx: ImageContext, c: Check) -> None:
    """One per annotation; nonzero exactly on its amodal mask, of unit length, facing the camera (taken to the
    camera frame by the annotation's pose when they are the model's)."""
    import numpy as np

    from ..core import masks
    from ..core.raycast import pixel_rays

    amodal, where = ctx.got["amodal"], f"{ctx.split} image {ctx.image.id}"
    arr = ctx.read(OUTPUT.kind)
    h, w = ctx.image.height, ctx.image.width
    if not c(arr.shape == (len(amodal), h, w, 3), lambda: f"{where}: amodal normals have shape {arr.shape}, not "
             f"{(len(amodal), h, w, 3)} (one per annotation)"):
        return
    rays = pixel_rays(np.array(ctx.image.K), np.eye(4), w, h)[1].reshape(h, w, 3)
    in_object = ctx.settings_of(OUTPUT.kind).frame == "object"
    for n, a in zip(arr, amodal, strict=True):
        full, on = masks.decode(a.segmentation).astype(bool), np.abs(n).any(-1)
        c(np.array_equal(on, full), lambda a=a, on=on, full=full: f"annotation {a.id}: amodal normals cover "
          f"{int((on & ~full).sum())} pixels outside its amodal mask and miss {int((full & ~on).sum())}")
        bad = on & (np.abs(np.linalg.norm(n, axis=-1) - 1) > UNIT_TOLERANCE)
        c(not bad.any(), lambda a=a, bad=bad: f"annotation {a.id}: {int(bad.sum())} normals are not unit")
        n_cam = n @ np.linalg.inv(np.array(a.object_to_camera)[:3, :3]) if in_object else n
        away = on & (np.einsum("hwc,hwc->hw", n_cam, rays) > 1e-6)
        c(not away.any(), lambda a=a, away=away: f"annotation {a.id}: {int(away.sum())} normals face away")


def tile(ctx: ImageContext, dmax: float) -> tuple[str, np.ndarray[Any, Any]]:
    """Each pixel the normal of the first thing (annotation order) whose amodal mask holds it, coloured as
    the normals tile: x (right) -> red, y (down) -> green, -z (towards the camera) -> blue; in the model's
    axes with `--amodal-normals-frame object`."""
    import numpy as np

    arr = ctx.read(OUTPUT.kind)
    out = np.zeros((*arr.shape[1:3], 3))
    for n in arr[::-1]:
        on = np.abs(n).any(-1)
        out[on] = (n[on] * [0.5, 0.5, -0.5] + 0.5) * 255
    return f"amodal normals ({ctx.settings_of(OUTPUT.kind).frame} frame)", out.astype(np.uint8)


PLUGIN = Plugin(OUTPUT, produce, check, tile, decode)
