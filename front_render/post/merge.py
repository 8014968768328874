"""All shards -> the annotation files: what only the whole dataset can decide (models shared between
splits, images without a usable thing dropped, global ids) and the files written once: annotations/*,
panoptic_categories.json, splits.json, dataset_info.json."""

from __future__ import annotations

import dataclasses
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import __version__
from ..core import categories, outputs, records, shard
from ..core.atomic import atomic_path, write_json
from ..core.conventions import CONVENTIONS
from ..core.paths import SPLITS, Layout
from .producers import GLOBAL_IDS
from .publish import publish
from .splits import SplitOptions


def _categories(things_only: bool, classes: str) -> list[dict]:
    cats = [c.as_coco() for c in categories.class_set(classes) if c.isthing or not things_only]
    if things_only:
        for c in cats:
            c.pop("isthing"), c.pop("color")
    return cats


def _image_entries(ds: Layout, sp: str, im: shard.View, kept: list[Kept], img_id: int,
                   first_ann_id: int) -> tuple[dict[str, list | dict], int]:
    """One kept image in all three files (records.py), and the ids it took; annotation ids count up from
    `first_ann_id`, one id per instance shared by instances, amodal and the panoptic segment's instance_id
    (then one per thing of a record that names things no pixel sees: producers.GLOBAL_IDS)."""
    named, next_id = _optional_outputs(ds, sp, im, first_ann_id)
    image = records.ImageEntry(
        id=img_id, file_name=f"{im.stem}.jpg", width=im.width, height=im.height, house_uid=im.house_uid,
        view_index=im.view_index, K=im.K, world_to_camera=im.world_to_camera, camera_to_world=im.camera_to_world,
        near=im.near, far=im.far, depth_file=ds.rel("depth", sp, im.stem),
        layout_depth_file=ds.rel("layout_depth", sp, im.stem), lighting=im.lighting, **named)
    instances, amodal, segments = [], [], []
    for ann_id, (t, k) in enumerate(zip(im.instances, kept, strict=True), start=first_ann_id):
        geo: dict[str, Any] = {f.name: getattr(t, f.name) for f in dataclasses.fields(records.Geometry3D)
                               if f.name != "valid_3d"}
        base: dict[str, Any] = {"id": ann_id, "image_id": img_id, "category_id": t.category_id, "iscrowd": k.iscrowd}
        instances.append(records.ThingAnnotation(**base, segmentation=t.segmentation, area=t.area, bbox=t.bbox,
                                                 **geo, valid_3d=k.valid_3d))
        amodal.append(records.AmodalAnnotation(**base, segmentation=t.amodal_segmentation, area=t.amodal_area,
                                               bbox=t.amodal_bbox, visible_mask=t.segmentation,
                                               invisible_mask=t.invisible_mask, occlude_rate=t.occlude_rate, **geo,
                                               valid_3d=k.valid_3d))
        segments.append(records.Segment(id=t.pass_index, category_id=t.category_id, area=t.area, bbox=t.bbox,
                                        iscrowd=k.iscrowd, instance_id=ann_id))
    segments += [records.Segment(id=s.id, category_id=s.category_id, area=s.area, bbox=s.bbox, iscrowd=0)
                 for s in im.stuff]
    pan = records.PanopticEntry(image_id=img_id, file_name=f"{im.stem}.png", segments_info=segments)
    return {"images": records.to_json(image), "instances": [records.to_json(a) for a in instances],
            "amodal": [records.to_json(a) for a in amodal], "panoptic": records.to_json(pan)}, next_id - first_ann_id


def _optional_outputs(ds: Layout, sp: str, im: shard.View, first_ann_id: int) -> tuple[dict[str, Any], int]:
    """The image entry's fields naming its optional outputs (their record, or their path: in `record_field`
    or `files`), and the next free annotation id."""
    ann_of = {inst.pass_index: k for k, inst in enumerate(im.instances, start=first_ann_id)}
    next_id, fields, files = first_ann_id + len(im.instances), {}, {}
    for kind in im.optional:
        o, record = outputs.BY_KIND[kind], (im.records or {}).get(kind)
        if record is not None and o.kind in GLOBAL_IDS:
            record, next_id = GLOBAL_IDS[o.kind](record, ann_of, next_id)
        value: str | dict = ds.rel(kind, sp, im.stem) if record is None else record
        if o.record_field:
            fields[o.record_field] = value
        else:
            files[kind] = value
    return {**fields, "files": files or None}, next_id


@dataclass(frozen=True)
class Kept:
    """What merge decides of a thing: whether its model may train shape (valid_3d) and whether it is an
    ignored sliver (iscrowd)."""

    valid_3d: bool
    iscrowd: int

    def usable_for_shape(self, boundary: bool) -> bool:
        return records.usable_for_shape({"valid_3d": self.valid_3d, "boundary": boundary, "iscrowd": self.iscrowd})


@dataclass(frozen=True)
class ShardSummary:
    """What merge needs of a house before reading its shard again: the models it shows (the shared-model
    rule needs every house's), so post holds this, never the shards themselves."""

    house: str
    split: str
    jids: frozenset[str]

    @classmethod
    def of(cls, sh: shard.Shard) -> ShardSummary:
        return cls(sh.house, sh.split, frozenset(t.jid for im in sh.images for t in im.instances))


class _Streams:
    """The annotation files of one split written as they come, one shard at a time: the images (shared by
    the three files) and each file's annotations go to part files, joined into the documents at the end.
    The bytes equal json.dump of the whole document."""

    KINDS = ("instances", "amodal", "panoptic")

    def __init__(self, ds: Layout, split: str):
        self.ds, self.split = ds, split
        folder = ds.annotations("instances", split).parent
        folder.mkdir(parents=True, exist_ok=True)
        self.parts = {k: folder / f".{k}_{split}.part" for k in ("images", *self.KINDS)}
        self.files = {k: open(p, "w", encoding="utf-8") for k, p in self.parts.items()}
        self.empty = dict.fromkeys(self.parts, True)

    def add(self, kind: str, items: list) -> None:
        for item in items:
            self.files[kind].write(("" if self.empty[kind] else ", ") + json.dumps(item, ensure_ascii=False))
            self.empty[kind] = False

    def close(self) -> None:
        for f in self.files.values():
            f.close()

    def finish(self, info: dict, cats: dict[str, list]) -> None:
        self.close()
        for kind in self.KINDS:
            head = json.dumps({"info": info, "licenses": []}, ensure_ascii=False)[:-1]
            with atomic_path(self.ds.annotations(kind, self.split)) as tmp, open(tmp, "wb") as out:
                out.write(f'{head}, "images": ['.encode())
                _copy(self.parts["images"], out)
                out.write(b'], "annotations": [')
                _copy(self.parts[kind], out)
                out.write(f'], "categories": {json.dumps(cats[kind], ensure_ascii=False)}}}'.encode())
        for p in self.parts.values():
            p.unlink()


def _copy(src: Path, out) -> None:
    with open(src, "rb") as f:
        shutil.copyfileobj(f, out, 1 << 20)


def merge(ds: Layout, shards: list[ShardSummary], opt: SplitOptions, config: dict | None = None,
          settings_fp: str | None = None) -> dict:
    """Global decisions and ids; publishes annotations/*, splits.json, dataset_info.json as one set with the
    manifest of the per-view files it names. Streamed: one shard in memory at a time."""
    shards = sorted(shards, key=lambda s: (SPLITS.index(s.split), s.house))
    jids = {split: set().union(*(s.jids for s in shards if s.split == split)) for split in SPLITS}
    shared = sorted(jids["train"] & jids["test"])
    houses = {sp: [s.house for s in shards if s.split == sp] for sp in SPLITS}
    counts = {sp: {"images": 0, "dropped": 0, "instances": 0, "usable_for_shape": 0, "ignored": 0} for sp in SPLITS}
    views: dict[str, dict] = {}  # every per-view file the set names, with its size and digest (the manifest)
    shared_set = set(shared)

    def write(version: Layout) -> None:
        streams = {sp: _Streams(version, sp) for sp in SPLITS}
        ids = [0, 0]  # the last image id, the last annotation id
        try:
            for s in shards:
                for im in shard.Shard.read(ds.shard(s.house)).images:
                    if entries := _keep(ds, s.split, im, shared_set, opt, ids, counts[s.split]):
                        for kind, entry in entries.items():
                            streams[s.split].add(kind, entry if isinstance(entry, list) else [entry])
                        views.update({ds.rel(kind, s.split, im.stem): rec for kind, rec in im.files.items()})
            _write(version, streams, houses, shared, counts, opt, config, settings_fp)
        finally:
            for st in streams.values():
                st.close()

    publish(ds, write, views)  # the dropped images' files go with the old version
    return {"counts": counts, "shared_models": shared, "houses": houses}


def _keep(ds: Layout, sp: str, im: shard.View, shared: set[str], opt: SplitOptions, ids: list[int],
          counts: dict) -> dict | None:
    """The image's entries with the next global ids, or None when it is dropped (no usable thing)."""
    kept = [Kept(not (sp == "train" and t.jid in shared), int(records.is_sliver(
        t.area, t.amodal_area, opt.min_visible_px, opt.min_visible_fraction))) for t in im.instances]
    usable = sum(k.usable_for_shape(t.boundary) for t, k in zip(im.instances, kept, strict=True))
    if not usable and not opt.keep_empty:
        counts["dropped"] += 1
        return None
    ids[0] += 1
    entries, taken = _image_entries(ds, sp, im, kept, ids[0], ids[1] + 1)
    ids[1] += taken
    counts["images"] += 1
    counts["instances"] += len(im.instances)
    counts["usable_for_shape"] += usable
    counts["ignored"] += sum(k.iscrowd for k in kept)
    return entries


def _write(ds: Layout, streams: dict[str, _Streams], houses, shared, counts, opt: SplitOptions, config,
           settings_fp) -> None:
    info = {"description": "Panoptic 3D 3D-FRONT (front-render)", "version": __version__}
    classes = (config or {}).get("classes", "seed")
    cats = {"instances": _categories(True, classes), "amodal": _categories(True, classes),
            "panoptic": _categories(False, classes)}
    for sp in SPLITS:
        streams[sp].finish(info, cats)
    write_json(ds.panoptic_categories, _categories(False, classes))
    write_json(ds.splits, {**houses, "shared_models": shared}, indent=1)
    write_json(ds.dataset_info, {
        "name": "Panoptic 3D 3D-FRONT", "generator": "front-render", "version": __version__,
        "config": config or {}, "post": {"train_houses": opt.train_houses, "test_houses": opt.test_houses,
                                         "splits_file": str(opt.splits_file) if opt.splits_file else None,
                                         "keep_empty": opt.keep_empty, "splits_subset": opt.subset,
                                         "allow_empty_split": opt.allow_empty_split,
                                         "min_visible_px": opt.min_visible_px,
                                         "min_visible_fraction": opt.min_visible_fraction,
                                         **_post_outputs_info(opt),
                                         "ignored": "things below either minimum: iscrowd 1 in instances, amodal "
                                                    "and panoptic segments, not usable for shape"},
        "settings_fingerprint": settings_fp,
        "conventions": CONVENTIONS, "categories": _categories(False, classes), "counts": counts,
        "shared_models": len(shared), **_class_notes(classes),
    }, indent=1)


def _post_outputs_info(opt: SplitOptions) -> dict:
    """dataset_info's `post` says which post outputs were asked for (outputs.asked reads it): one with
    settings under its kind, the others in `outputs` (when any). A built-in output with settings is named
    when not asked for too (None), as every dataset since it came has; a plug-in only when asked for, so
    that adding one changes no other dataset's bytes."""
    asked = opt.post_outputs()
    flags = sorted(o.kind for o in outputs.FLAGS if o.kind in asked)
    return {**{o.kind: asked.get(o.kind) for o in outputs.POST
               if o.settings and (o.kind in asked or o.kind not in outputs.PLUG_INS)},
            **({"outputs": flags} if flags else {})}


def _class_notes(classes: str) -> dict:
    """What `--classes extended` changes, stated where consumers look (docs/output_contract.md)."""
    if classes == "seed":
        return {}
    return {"classes": {"set": classes, "stuff": list(categories.stuff_ids(classes)),
                        "openings": "docs/openings.md: a window's pieces and whatever is seen through it (the "
                                    "outdoors, depth 0 where no surface) are window; a door's pieces are door; what "
                                    "is seen through a doorway keeps its own label",
                        "void": "id 0 in the panoptic PNGs and 255 in panoptic_stuff: sky seen through a doorway "
                                "(no surface: depth 0), and meshes of no class (built-in cabinets, cornices, "
                                "objects outside the 34 things)",
                        "layout_depth": "walls, floors and ceilings only, as in the seed: doors and windows are "
                                        "openings in the layout"}}
