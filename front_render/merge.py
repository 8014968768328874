"""All shards -> the annotation files: what only the whole dataset can decide (models shared between
splits, images without a usable thing dropped, global ids) and the files written once: annotations/*,
panoptic_categories.json, splits.json, dataset_info.json."""

from __future__ import annotations

import dataclasses

from . import __version__, categories, records
from .atomic import write_json
from .conventions import CONVENTIONS
from .paths import SPLITS, Layout
from .publish import publish
from .splits import SplitOptions


def _categories(things_only: bool, classes: str) -> list[dict]:
    cats = [c.as_coco() for c in categories.class_set(classes) if c.isthing or not things_only]
    if things_only:
        for c in cats:
            c.pop("isthing"), c.pop("color")
    return cats


def _image_entries(ds: Layout, sp: str, im: dict, img_id: int, first_ann_id: int) -> dict[str, list | dict]:
    """One kept image in all three files (records.py); annotation ids count up from `first_ann_id`, one
    id per instance shared by instances, amodal and the panoptic segment's instance_id."""
    opt = im.get("optional", [])
    image = records.ImageEntry(
        id=img_id, file_name=f"{im['stem']}.jpg", width=im["width"], height=im["height"], house_uid=im["house_uid"],
        view_index=im["view_index"], K=im["K"], world_to_camera=im["world_to_camera"],
        camera_to_world=im["camera_to_world"], near=im["near"], far=im["far"],
        depth_file=ds.rel("depth", sp, im["stem"]), layout_depth_file=ds.rel("layout_depth", sp, im["stem"]),
        normal_file=ds.rel("normals", sp, im["stem"]) if "normals" in opt else None,
        albedo_file=ds.rel("albedo", sp, im["stem"]) if "albedo" in opt else None, lighting=im.get("lighting"))
    instances, amodal, segments = [], [], []
    for ann_id, inst in enumerate(im["instances"], start=first_ann_id):
        geo = {f.name: inst[f.name] for f in dataclasses.fields(records.Geometry3D)}
        base = {"id": ann_id, "image_id": img_id, "category_id": inst["category_id"], "iscrowd": inst["iscrowd"]}
        instances.append(records.ThingAnnotation(**base, segmentation=inst["segmentation"], area=inst["area"],
                                                 bbox=inst["bbox"], **geo))
        amodal.append(records.AmodalAnnotation(**base, segmentation=inst["amodal_segmentation"],
                                               area=inst["amodal_area"], bbox=inst["amodal_bbox"],
                                               visible_mask=inst["segmentation"], invisible_mask=inst["invisible_mask"],
                                               occlude_rate=inst["occlude_rate"], **geo))
        segments.append(records.Segment(id=inst["pass_index"], category_id=inst["category_id"], area=inst["area"],
                                        bbox=inst["bbox"], iscrowd=inst["iscrowd"], instance_id=ann_id))
    segments += [records.Segment(**s, iscrowd=0) for s in im["stuff"]]
    pan = records.PanopticEntry(image_id=img_id, file_name=f"{im['stem']}.png", segments_info=segments)
    return {"images": records.to_json(image), "instances": [records.to_json(a) for a in instances],
            "amodal": [records.to_json(a) for a in amodal], "panoptic": records.to_json(pan)}


def merge(ds: Layout, shards: list[dict], opt: SplitOptions, config: dict | None = None,
          settings_fp: str | None = None) -> dict:
    """Global decisions and ids; publishes annotations/*, splits.json, dataset_info.json as one set, then
    removes the per-view files of the images it dropped."""
    shards = sorted(shards, key=lambda s: (SPLITS.index(s["split"]), s["house"]))
    jids = {split: {i["jid"] for s in shards if s["split"] == split for im in s["images"] for i in im["instances"]}
            for split in SPLITS}
    shared = sorted(jids["train"] & jids["test"])
    files: dict[str, dict[str, list]] = {sp: {"images": [], "instances": [], "amodal": [], "panoptic": []} for sp in SPLITS}
    img_id = ann_id = 0
    dropped: list[tuple[str, str]] = []
    counts = {sp: {"images": 0, "dropped": 0, "instances": 0, "usable_for_shape": 0, "ignored": 0} for sp in SPLITS}
    for shard in shards:
        sp = shard["split"]
        for im in shard["images"]:
            for inst in im["instances"]:
                inst["valid_3d"] = not (sp == "train" and inst["jid"] in shared)
                inst["iscrowd"] = int(opt.ignored(inst))
            usable = [i for i in im["instances"] if records.usable_for_shape(i)]
            if not usable and not opt.keep_empty:
                counts[sp]["dropped"] += 1
                dropped.append((sp, im["stem"]))
                continue
            img_id += 1
            for kind, entry in _image_entries(ds, sp, im, img_id, ann_id + 1).items():
                files[sp][kind] += entry if isinstance(entry, list) else [entry]
            ann_id += len(im["instances"])
            counts[sp]["images"] += 1
            counts[sp]["instances"] += len(im["instances"])
            counts[sp]["usable_for_shape"] += len(usable)
            counts[sp]["ignored"] += sum(i["iscrowd"] for i in im["instances"])
    houses = {sp: sorted(s["house"] for s in shards if s["split"] == sp) for sp in SPLITS}
    publish(ds, lambda version: _write(version, files, houses, shared, counts, opt, config, settings_fp))
    for sp, stem in dropped:  # only now: until the switch the old set may still show them
        ds.remove_view_files(sp, stem)
    return {"counts": counts, "shared_models": shared, "houses": houses}


def _write(ds: Layout, files, houses, shared, counts, opt: SplitOptions, config, settings_fp) -> None:
    info = {"description": "Panoptic 3D 3D-FRONT (front-render)", "version": __version__}
    classes = (config or {}).get("classes", "seed")
    for sp in SPLITS:
        f = files[sp]
        for kind, things_only in (("instances", True), ("amodal", True), ("panoptic", False)):
            write_json(ds.annotations(kind, sp), {"info": info, "licenses": [], "images": f["images"],
                                                  "annotations": f[kind], "categories": _categories(things_only, classes)})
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
                                         "ignored": "things below either minimum: iscrowd 1 in instances, amodal "
                                                    "and panoptic segments, not usable for shape"},
        "settings_fingerprint": settings_fp,
        "conventions": CONVENTIONS, "categories": _categories(False, classes), "counts": counts,
        "shared_models": len(shared), **_class_notes(classes),
    }, indent=1)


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
