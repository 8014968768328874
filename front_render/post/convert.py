"""Raw renders -> one house's dataset files and shard: per view the RGB (tone-mapped or exposed), depth,
layout depth, panoptic PNGs, each visible thing's masks and 3D annotation (local ids; merge.py gives the
global ones), and the optional outputs the build asked for (their producers, producers.py). A shard is
reused while its DONE, its split, the outputs asked for and every file it wrote (by size) are unchanged."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ..core import categories, masks, outputs, shard
from ..core.conventions import camera_to_world
from ..core.errors import InputError
from ..core.exrio import read_passes
from ..core.image_files import dataset_srgb, save_depth, save_gray, save_jpeg, save_panoptic
from ..core.objio import read_vertices
from ..core.paths import Layout, stem
from ..core.raw_contract import InstanceSpec, Job, RenderedHouse, ViewSpec, file_record
from .house_rays import HouseRays
from .instance3d import instance_3d
from .producers import PRODUCERS
from .view_context import ViewContext


def _depth(z: np.ndarray, far: float) -> np.ndarray:
    z = np.where(np.isfinite(z) & (z > 0) & (z < far), z, 0.0)
    return z.astype(np.float32)


def _thing(inst: InstanceSpec, obj: Path, modal: np.ndarray, full: np.ndarray, view: ViewSpec, W: int,
           H: int) -> shard.Thing:
    """One thing's shard entry: its masks (modal, amodal, invisible) and its 3D annotation."""
    verts = read_vertices(obj)
    o2w = np.array(inst.object_to_world)
    geo = instance_3d(o2w, np.array(view.world_to_camera), np.array(view.K), verts, W, H, view.near)
    occl = full & ~modal
    a_area = int(full.sum())
    return shard.Thing(
        pass_index=inst.pass_index, instance_key=inst.instance_key, category_id=inst.category_id, jid=inst.jid,
        model=inst.model, segmentation=masks.encode(modal), area=int(modal.sum()), bbox=masks.bbox(modal),
        amodal_segmentation=masks.encode(full), amodal_area=a_area, amodal_bbox=masks.bbox(full),
        invisible_mask=masks.encode(occl), occlude_rate=round(int(occl.sum()) / max(a_area, 1), 6),
        scale=_scale(o2w), **geo)


def process_view(ds: Layout, meta: RenderedHouse, view: ViewSpec, split: str,
                 rays: HouseRays) -> tuple[shard.View, dict[str, np.ndarray]]:
    """The view's files and shard entry, and its decoded id pass (the optional outputs' producers read it)."""
    raw = ds.raw(meta.house)
    W, H = meta.config.width, meta.config.height
    s = stem(meta.house, view.index)
    beauty = read_passes(raw.root / view.files[0])
    ids = read_passes(raw.root / view.files[1])
    index = ids["IndexOB"]
    rgb, exposure = dataset_srgb(beauty["Combined"], meta.config.lights().exposure)
    lighting = {}
    if exposure:  # an exposed view records its exposure (and, with the house's light, its sun and sky)
        lighting = {**(dataclasses.asdict(view.lighting) if view.lighting else {"mode": meta.config.lighting}),
                    **exposure}
    save_jpeg(rgb, ds.path("images", split, s))
    depth = _depth(ids["Depth"], view.far)
    save_depth(depth, ds.path("depth", split, s), ds.path("depth_mm", split, s))
    save_depth(rays.layout_depth(view, W, H), ds.path("layout_depth", split, s))
    instances = []
    pan = np.zeros((H, W), np.uint32)
    sem = np.full((H, W), 255, np.uint8)
    for inst in meta.instances:
        modal = index == inst.pass_index
        if not inst.thing or not modal.any():  # no visible pixel: no modal mask to give COCO
            continue
        # modal pixels are Cycles' rays, at most 0.005 px off the centres the silhouette's rays go through:
        # a pixel on the very edge can differ, so the union keeps modal inside amodal exactly
        full = rays.amodal_mask(inst, view, W, H, visible=modal)
        instances.append(_thing(inst, rays.model_path(inst), modal, full, view, W, H))
        pan[modal] = inst.pass_index
        sem[modal] = 0
    window = rays.through_windows(view, W, H, depth) & (sem != 0)  # a thing in a window stays itself
    stuff = []
    for cid in categories.stuff_ids(meta.config.classes):
        m = index == categories.STUFF_PASS_BASE + cid
        m = (m | window) if cid == categories.WINDOW else (m & ~window)
        if m.any():
            pan[m] = categories.STUFF_PASS_BASE + cid
            sem[m] = categories.stuff_index(cid)
            stuff.append(shard.Stuff(categories.STUFF_PASS_BASE + cid, cid, int(m.sum()), masks.bbox(m)))
    save_panoptic(pan, ds.path("panoptic", split, s))
    save_gray(sem, ds.path("panoptic_stuff", split, s))
    w2c = np.array(view.world_to_camera)
    return shard.View(stem=s, house_uid=meta.house, view_index=view.index, width=W, height=H, K=view.K,
                      world_to_camera=view.world_to_camera, camera_to_world=camera_to_world(w2c).round(9).tolist(),
                      near=view.near, far=view.far, instances=instances, stuff=stuff, optional=[],
                      lighting=lighting or None), ids


def _scale(o2w: np.ndarray) -> list[float]:
    return np.linalg.norm(o2w[:3, :3], axis=0).round(6).tolist()


def wanted(meta: RenderedHouse, post_outputs: dict[str, dict | None]) -> list[outputs.ViewOutput]:
    """The optional outputs this house gets: those its render config asked for (their passes were rendered)
    and those post was asked for."""
    return [o for o in outputs.VIEW_OUTPUTS if o.kind in PRODUCERS and (getattr(meta.config, o.dest)
                                                                        if o.render_pass else o.kind in post_outputs)]


def _shard_ok(ds: Layout, house: str, split: str, done: dict, post_outputs: dict[str, dict | None]) -> bool:
    """The shard was made from this DONE for this split, and every file it wrote is still there, unchanged
    (the sizes and digests it recorded: a truncated copy, a deleted file or one flipped byte is made again
    from raw)."""
    p = ds.shard(house)
    if not p.exists() or p.stat().st_mtime < ds.raw(house).done.stat().st_mtime:
        return False
    try:
        old = shard.Shard.read(p)
    except (InputError, TypeError):  # unreadable, or of another layout: made again
        return False
    if (old.version != shard.VERSION or old.split != split or old.fingerprint != done.get("fingerprint")
            or (old.outputs or {}) != post_outputs):
        return False
    paths = [(ds.path(kind, split, im.stem), rec) for im in old.images for kind, rec in im.files.items()]
    return (all(_size(p) == rec.get("size") for p, rec in paths)  # sizes first: no file read for a missing one
            and all(file_record(p) == rec for p, rec in paths))


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except OSError:
        return -1


def process_house(ds: Layout, house: str, split: str, future_root: str,
                  post_outputs: dict[str, dict | None] | None = None) -> shard.Shard:
    """`post_outputs`: the post outputs asked for (outputs.POST), each with its settings (or None)."""
    post_outputs = post_outputs or {}
    done = ds.raw(house).read_done() or {}
    if _shard_ok(ds, house, split, done, post_outputs):
        return shard.Shard.read(ds.shard(house))
    meta = RenderedHouse.load(ds.raw(house).meta)
    job = Job.load(ds.raw(house).job)
    rays = HouseRays(job, future_root)
    extra = wanted(meta, post_outputs)
    per_house: dict[str, Any] = {}
    images = []
    for v in meta.views:
        im, passes = process_view(ds, meta, v, split, rays)
        for o in extra:
            ctx = ViewContext(ds, meta, job, v, split, im, rays, passes, post_outputs.get(o.kind), per_house)
            if (record := PRODUCERS[o.kind](ctx)) is not None:
                im.records = {**(im.records or {}), o.kind: record}
            im.optional.append(o.kind)
        im.files = {kind: file_record(ds.path(kind, split, im.stem)) for kind in ds.VIEW_KINDS + tuple(im.optional)}
        images.append(im)
    out = shard.Shard(house, split, images, fingerprint=done.get("fingerprint"), outputs=post_outputs or None)
    out.write(ds.shard(house))
    return out
