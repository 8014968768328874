"""`front-render validate OUT`: every file against the contract (DESIGN.md §4), one report per check."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from . import categories, masks, objio, raster
from .exrio import read_depth
from .imageio import rgb_to_id
from .layout import SPLITS, Dataset

IMAGE_KEYS = {"id": int, "file_name": str, "width": int, "height": int, "house_uid": str, "view_index": int,
              "K": list, "world_to_camera": list, "camera_to_world": list, "depth_file": str, "layout_depth_file": str}
ANN_KEYS = {"id": int, "image_id": int, "category_id": int, "segmentation": dict, "area": (int, float), "bbox": list,
            "iscrowd": int, "jid": str, "model": str, "object_to_camera": list, "scale": list, "bbox3d": list,
            "z_center": (int, float), "depth_extent": (int, float), "boundary": bool, "valid_3d": bool}
AMODAL_KEYS = ANN_KEYS | {"visible_mask": dict, "invisible_mask": dict, "occlude_rate": (int, float)}
SEGMENT_KEYS = {"id": int, "category_id": int, "area": int, "bbox": list, "iscrowd": int}
CHECKS = ("files", "json_fields", "categories", "ids", "rle", "panoptic", "thing_segments", "modal_in_amodal",
          "depth", "layout_vs_depth", "pose_reprojection")


@dataclass
class Check:
    checked: int = 0
    failures: list[str] = field(default_factory=list)

    def __call__(self, ok: bool, what: Callable[[], str]) -> bool:
        self.checked += 1
        if not ok:
            self.failures.append(what())
        return ok


@dataclass
class Report:
    checks: dict[str, Check] = field(default_factory=lambda: {c: Check() for c in CHECKS})

    @property
    def ok(self) -> bool:
        return not any(c.failures for c in self.checks.values())

    def as_dict(self) -> dict:
        return {k: {"checked": c.checked, "failed": len(c.failures), "examples": c.failures[:5]}
                for k, c in self.checks.items()}


def _types(obj: dict, spec: dict, where: str, chk: Check) -> bool:
    ok = True
    for k, t in spec.items():
        ok &= chk(k in obj and isinstance(obj[k], t) and not (t is int and isinstance(obj[k], bool)),
                  lambda k=k, t=t: f"{where}: field {k!r} missing or not {t}")
    return ok


def validate(out: Path, future: Path | None = None, iou_min: float = 0.8) -> Report:
    ds = Dataset(Path(out))
    rep = Report()
    c = rep.checks
    info = None
    for p in (ds.dataset_info, ds.splits):
        try:
            d = json.loads(p.read_text())
            c["files"](True, str)
            info = d if p == ds.dataset_info else info
        except (OSError, json.JSONDecodeError) as e:
            c["files"](False, lambda p=p, e=e: f"{p}: {e}")
    if future is None and info:
        future = info.get("config", {}).get("future_root")
    img_ids, ann_ids = set(), set()
    for split in SPLITS:
        files = {}
        for kind in ("instances", "amodal", "panoptic"):
            p = ds.annotations(kind, split)
            try:
                files[kind] = json.loads(p.read_text())
                c["files"](True, str)
            except (OSError, json.JSONDecodeError) as e:
                c["files"](False, lambda p=p, e=e: f"{p}: {e}")
        if len(files) < 3:
            continue
        _split(ds, split, files, rep, img_ids, ann_ids, Path(future) if future else None, iou_min)
    return rep


def _split(ds, split, files, rep, img_ids, ann_ids, future, iou_min):
    c = rep.checks
    inst, amod, pan = files["instances"], files["amodal"], files["panoptic"]
    c["ids"](inst["images"] == amod["images"] == pan["images"], lambda: f"{split}: image lists differ between files")
    for cat in pan["categories"]:
        ref = categories.BY_ID.get(cat.get("id"))
        c["categories"](ref is not None and ref.name == cat.get("name") and bool(cat.get("isthing")) == ref.isthing,
                        lambda cat=cat: f"panoptic_{split}: category {cat} does not match the table")
    images = {}
    for im in inst["images"]:
        if not _types(im, IMAGE_KEYS, f"instances_{split} image {im.get('id')}", c["json_fields"]):
            continue
        c["ids"](im["id"] >= 1 and im["id"] not in img_ids, lambda im=im: f"image id {im['id']} < 1 or duplicated")
        img_ids.add(im["id"])
        images[im["id"]] = im
    amodal_by_id = {a.get("id"): a for a in amod["annotations"]}
    inst_by_id = {}
    for a in inst["annotations"]:
        if not _types(a, ANN_KEYS, f"instances_{split} annotation {a.get('id')}", c["json_fields"]):
            continue
        c["ids"](a["id"] >= 1 and a["id"] not in ann_ids, lambda a=a: f"annotation id {a['id']} < 1 or duplicated")
        c["ids"](a["image_id"] in images, lambda a=a: f"annotation {a['id']}: unknown image_id {a['image_id']}")
        c["categories"](a["category_id"] in categories.THING_IDS,
                        lambda a=a: f"annotation {a['id']}: category {a['category_id']} is not a thing")
        ann_ids.add(a["id"])
        inst_by_id[a["id"]] = a
        c["ids"](a["id"] in amodal_by_id, lambda a=a: f"annotation {a['id']} missing from amodal_{split}")
    for a in amod["annotations"]:
        _types(a, AMODAL_KEYS, f"amodal_{split} annotation {a.get('id')}", c["json_fields"])
    for im in images.values():
        _image_files(ds, split, im, c)
    for a in inst_by_id.values():
        im = images.get(a["image_id"])
        if im is None:
            continue
        m = _rle(a["segmentation"], a, im, c["rle"], f"instances_{split} {a['id']}")
        am = amodal_by_id.get(a["id"])
        if am is None or m is None:
            continue
        full = _rle(am["segmentation"], am, im, c["rle"], f"amodal_{split} {a['id']}")
        vis = masks.decode(am["visible_mask"]) if isinstance(am.get("visible_mask"), dict) else None
        inv = masks.decode(am["invisible_mask"]) if isinstance(am.get("invisible_mask"), dict) else None
        if full is None or vis is None or inv is None:
            continue
        c["modal_in_amodal"](np.array_equal(vis, m), lambda a=a: f"amodal {a['id']}: visible_mask != instance mask")
        c["modal_in_amodal"](not (vis & ~full).any(), lambda a=a: f"amodal {a['id']}: visible pixels outside amodal")
        c["modal_in_amodal"](np.array_equal(inv, full & ~vis), lambda a=a: f"amodal {a['id']}: invisible != amodal - visible")
        if future is not None:
            try:
                v, t = objio.read_mesh(Path(future) / a["model"])
            except (OSError, ValueError) as e:
                c["pose_reprojection"](False, lambda a=a, e=e: f"annotation {a['id']}: model unreadable: {e}")
                continue
            sil = raster.silhouette(v, t, np.array(a["object_to_camera"]), np.array(im["K"]), im["width"], im["height"])
            iou = (sil & full).sum() / max((sil | full).sum(), 1)
            c["pose_reprojection"](iou >= iou_min, lambda a=a, iou=iou: f"annotation {a['id']}: pose re-projects "
                                   f"onto its amodal mask with IoU {iou:.2f} < {iou_min}")
    for pa in pan["annotations"]:
        im = images.get(pa.get("image_id"))
        if im is None:
            c["ids"](False, lambda pa=pa: f"panoptic_{split}: unknown image_id {pa.get('image_id')}")
            continue
        p = ds.root / "panoptic" / split / pa["file_name"]
        try:
            ids = rgb_to_id(np.array(Image.open(p).convert("RGB")))
        except OSError as e:
            c["files"](False, lambda p=p, e=e: f"{p}: {e}")
            continue
        segs = {}
        for s in pa["segments_info"]:
            if _types(s, SEGMENT_KEYS, f"panoptic_{split} image {im['id']} segment {s.get('id')}", c["json_fields"]):
                segs[s["id"]] = s
        present = set(np.unique(ids).tolist()) - {0}
        c["panoptic"](present == set(segs), lambda im=im, present=present, segs=segs:
                      f"panoptic image {im['id']}: PNG ids {sorted(present - set(segs))} not in segments_info, "
                      f"segments {sorted(set(segs) - present)} not in PNG")
        for sid, s in segs.items():
            sm = ids == sid
            c["panoptic"](int(sm.sum()) == s["area"], lambda im=im, s=s, sm=sm:
                          f"panoptic image {im['id']} segment {s['id']}: area {s['area']} != {int(sm.sum())} pixels")
            if "instance_id" in s:
                a = inst_by_id.get(s["instance_id"])
                if not c["ids"](a is not None and a["image_id"] == im["id"], lambda s=s: f"segment {s['id']}: "
                                f"instance_id {s.get('instance_id')} is no instance of this image"):
                    continue
                c["thing_segments"](np.array_equal(masks.decode(a["segmentation"]), sm),
                                    lambda a=a: f"annotation {a['id']}: panoptic segment != instance mask")


def _image_files(ds, split, im, c) -> None:
    """Every per-view file opens; the depth pair is read once and checked."""
    stem = Path(im["file_name"]).stem
    depths = []
    for kind in ds.VIEW_KINDS:
        p = ds.path(kind, split, stem)
        try:
            if p.suffix == ".exr":
                depths.append(read_depth(p))  # depth, then layout_depth
            else:
                Image.open(p).verify()
            c["files"](True, str)
        except (OSError, KeyError, SyntaxError) as e:
            c["files"](False, lambda p=p, e=e: f"{p}: {e}")
    if len(depths) != 2:
        return
    d, lay = depths
    ok = c["depth"](d.shape == (im["height"], im["width"]) and bool(np.all(np.isfinite(d)) and np.all(d >= 0)),
                    lambda: f"{im['depth_file']}: depth not finite, negative or wrong shape")
    c["depth"](bool(np.all(np.isfinite(lay)) and np.all(lay >= 0)), lambda: f"{im['layout_depth_file']}: not finite or < 0")
    if ok:
        both = (d > 0) & (lay > 0)
        bad = int((lay[both] < d[both] - 0.01).sum())
        c["layout_vs_depth"](bad == 0, lambda: f"{im['layout_depth_file']}: {bad} pixels where layout depth is in "
                             "front of the modal depth by more than 1 cm")


def _rle(rle, ann, im, chk, where):
    try:
        m = masks.decode(rle)
    except (TypeError, ValueError, KeyError) as e:
        msg = f"{where}: RLE does not decode: {e}"
        chk(False, lambda: msg)
        return None
    chk(list(rle.get("size", [])) == [im["height"], im["width"]], lambda: f"{where}: RLE size {rle.get('size')} != "
        f"image {im['height']}x{im['width']}")
    chk(int(m.sum()) == ann["area"], lambda: f"{where}: area {ann['area']} != {int(m.sum())} mask pixels")
    chk(np.allclose(masks.bbox(m), ann["bbox"]), lambda: f"{where}: bbox {ann['bbox']} != mask bbox {masks.bbox(m)}")
    return m
