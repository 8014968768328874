"""Raw renders -> one house's dataset files and shard: per view the RGB (tone-mapped or exposed), depth,
layout depth, panoptic PNGs, optional normals and albedo, and each visible thing's masks and 3D
annotation (local ids; merge.py gives the global ones). A shard is reused while its DONE, its split and
every file it wrote (by size) are unchanged."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import categories, masks, outputs, shard
from .conventions import FRONT_TO_BLENDER, camera_to_world
from .errors import InputError
from .exrio import read_passes, write_vectors
from .house_rays import HouseRays
from .image_files import (
    dataset_srgb,
    linear_to_srgb,
    save_depth,
    save_gray,
    save_jpeg,
    save_panoptic,
    save_png_rgb,
)
from .instance3d import instance_3d
from .objio import read_vertices
from .paths import Layout, stem
from .raw_contract import InstanceSpec, Job, RenderedHouse, ViewSpec
from .volume import LabelledSurfaces, view_volume
from .volume_grid import VolumeSettings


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


def process_view(ds: Layout, meta: RenderedHouse, view: ViewSpec, split: str, rays: HouseRays) -> shard.View:
    raw = ds.raw(meta.house)
    W, H = meta.config.width, meta.config.height
    s = stem(meta.house, view.index)
    beauty = read_passes(raw.root / view.files[0])
    ids = read_passes(raw.root / view.files[1])
    index = ids["IndexOB"]
    rgb, exposure = dataset_srgb(beauty["Combined"], meta.config.lighting, meta.config.lights().exposure)
    lighting = {}
    if exposure:  # an exposed view records its exposure (and, natural or mixed, its sun and sky)
        lighting = {**(dataclasses.asdict(view.lighting) if view.lighting else {"mode": "camera"}), **exposure}
    save_jpeg(rgb, ds.path("images", split, s))
    depth = _depth(ids["Depth"], view.far)
    save_depth(depth, ds.path("depth", split, s), ds.path("depth_mm", split, s))
    save_depth(rays.layout_depth(view, W, H), ds.path("layout_depth", split, s))
    extra = _optional_files(ds, meta, view, split, s, beauty, ids)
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
                      near=view.near, far=view.far, instances=instances, stuff=stuff, optional=extra,
                      lighting=lighting or None)


def _optional_files(ds: Layout, meta: RenderedHouse, view: ViewSpec, split: str, s: str, beauty: dict, ids: dict) -> list:
    """normals (turned into the OpenCV camera frame) and albedo (the diffuse colour), both from the id
    pass's rays through the pixel centres, when the config asks for them."""
    kinds = []
    if meta.config.normals:
        n = ids["Normal"].reshape(-1, 3) @ FRONT_TO_BLENDER[:3, :3]  # Blender world -> 3D-FRONT world
        n = n @ np.array(view.world_to_camera)[:3, :3].T  # -> OpenCV camera
        length = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.where(length > 1e-6, n / np.maximum(length, 1e-12), 0.0).reshape(ids["Normal"].shape)
        n[~((ids["Depth"] > 0) & (ids["Depth"] < view.far))] = 0.0  # no surface: 0
        write_vectors(ds.path("normals", split, s), n.astype(np.float32))
        kinds.append("normals")
    if meta.config.albedo:
        save_png_rgb(linear_to_srgb(ids["Diffuse Color"][..., :3]), ds.path("albedo", split, s))
        kinds.append("albedo")
    return kinds


def _scale(o2w: np.ndarray) -> list[float]:
    return np.linalg.norm(o2w[:3, :3], axis=0).round(6).tolist()


def _volume(ds: Layout, meta: RenderedHouse, view: ViewSpec, split: str, im: shard.View,
            surfaces: LabelledSurfaces, s: VolumeSettings) -> dict:
    """The view's grid file and its record: the transform, and every thing with voxels (its segment id,
    the one its panoptic pixels carry; `visible` when it has a modal mask: merge gives it the annotation's
    id, and the others ids of their own)."""
    vol, g2c = view_volume(surfaces, view, meta.config.width, meta.config.height, s)
    vol.save(ds.path("volume", split, im.stem), s.size, s.truncation)
    visible = {i.pass_index for i in im.instances}
    by_pass = {i.pass_index: i for i in meta.instances if i.thing}
    things = [{"segment_id": int(p), "category_id": by_pass[p].category_id, "jid": by_pass[p].jid,
               "visible": int(p) in visible} for p in np.unique(vol.segment) if p]
    return {"file": ds.rel("volume", split, im.stem), "grid_to_camera": g2c.round(9).tolist(),
            "voxel_size": s.voxel_size, "size": s.size, "truncation": s.truncation,
            "depth_range": [s.depth_min, s.depth_max], "voxels": len(vol.distance), "things": things}


@dataclass
class ViewContext:
    """What a post output's producer (outputs.py) gets for one view: the shard's image entry (`image`:
    `stem`, `instances` in annotation order with their masks) and the house's rays against the triangles
    Blender rendered."""

    ds: Layout
    meta: RenderedHouse
    view: ViewSpec
    split: str
    image: shard.View
    rays: HouseRays

    def path(self, kind: str) -> Path:
        return self.ds.path(kind, self.split, self.image.stem)


def _shard_ok(ds: Layout, house: str, split: str, done: dict, volume: dict | None = None,
              post_outputs: frozenset[str] = frozenset()) -> bool:
    """The shard was made from this DONE for this split, and every file it wrote is still there, whole
    (the sizes it recorded: a truncated copy or a half-deleted folder is made again from raw)."""
    p = ds.shard(house)
    if not p.exists() or p.stat().st_mtime < ds.raw(house).done.stat().st_mtime:
        return False
    try:
        old = shard.Shard.read(p)
    except (InputError, TypeError):  # unreadable, or of another layout: made again
        return False
    if (old.version != shard.VERSION or old.split != split or old.fingerprint != done.get("fingerprint")
            or old.volume != volume or (old.outputs or []) != sorted(post_outputs)):
        return False
    return all(_size(ds.path(kind, split, im.stem)) == size for im in old.images for kind, size in im.sizes.items())


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except OSError:
        return -1


def process_house(ds: Layout, house: str, split: str, future_root: str, volume: VolumeSettings | None = None,
                  post_outputs: frozenset[str] = frozenset()) -> shard.Shard:
    done = ds.raw(house).read_done() or {}
    want = volume.as_dict() if volume else None
    if _shard_ok(ds, house, split, done, want, post_outputs):
        return shard.Shard.read(ds.shard(house))
    ds.remove_house_outputs(house)  # in every split: nothing of an earlier build (other settings) survives
    meta = RenderedHouse.load(ds.raw(house).meta)
    job = Job.load(ds.raw(house).job)
    rays = HouseRays(job, future_root)
    surfaces = LabelledSurfaces.of_house(job, future_root) if volume else None
    images = []
    for v in meta.views:
        im = process_view(ds, meta, v, split, rays)
        if surfaces is not None and volume is not None:
            im.volume = _volume(ds, meta, v, split, im, surfaces, volume)
            im.optional.append("volume")
        for o in outputs.POST:
            if o.kind in post_outputs and o.producer:
                outputs.hook(o.producer)(ViewContext(ds, meta, v, split, im, rays))
                im.optional.append(o.kind)
        im.sizes = {kind: _size(ds.path(kind, split, im.stem)) for kind in ds.VIEW_KINDS + tuple(im.optional)}
        images.append(im)
    out = shard.Shard(house, split, images, fingerprint=done.get("fingerprint"), volume=want,
                      outputs=sorted(post_outputs) or None)
    out.write(ds.shard(house))
    return out
