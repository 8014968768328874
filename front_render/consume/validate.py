"""`front-render validate OUT`: every file against the output contract, one report per check.

It must never crash: a malformed file is a failed check with an example, not a traceback, because
a user asks validate exactly when something looks wrong.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeAlias, TypeVar

import numpy as np
from PIL import Image

from ..core import categories, masks, objio, outputs, raycast, records, typed_json
from ..core.atomic import is_temporary
from ..core.config import EXPOSURES, IOU_MIN, LIGHTING, MODES
from ..core.errors import InputError
from ..core.image_files import rgb_to_id
from ..core.jsonio import read_json
from ..core.paths import SPLITS, Layout
from ..core.pools import spawn_pool
from . import coco_stream, version_check
from .checks import Check, Report, seams_only
from .image_context import ImageContext
from .plugins import OUTPUT_CHECKS

T = TypeVar("T")
Thing: TypeAlias = records.ThingAnnotation
Amodal: TypeAlias = records.AmodalAnnotation


def _stuff_png_values(classes: str) -> set[int]:
    return {0, 255} | {categories.stuff_index(c) for c in categories.stuff_ids(classes)}


def _parse(cls: type[T], raw: object, where: str, chk: Check) -> T | None:
    """The `cls` record (records.py) `raw` is, when it has every field, each of its JSON type; else None and
    a finding. Every check after this one reads the typed record, never the dict."""
    found = records.problems(cls, raw)
    if not chk(not found, lambda: f"{where}: {'; '.join(found[:3])}"):
        return None
    assert isinstance(raw, dict)
    return records.from_json(cls, raw)


def _id(raw: object, key: str = "id") -> object:
    return raw.get(key) if isinstance(raw, dict) else None


def _load(path: Path, c: Check):
    try:
        d = read_json(path)
    except InputError as e:
        c(False, str(e))
        return None
    c(True, str)
    return d


def _structure(o: coco_stream.Outline, name: str, c: Check) -> bool:
    """Top level of a COCO file: an object with the three lists (their items are checked as they stream)."""
    ok = True
    for key in ("images", "annotations", "categories"):
        ok &= c(o.types.get(key) == "list", lambda key=key: f"{name}: ${key} is {o.types.get(key, 'missing')}, "
                "not a list")
    cats = o.values.get("categories") or []
    return ok and c(all(isinstance(x, dict) for x in cats), lambda: f"{name}: $categories holds a non-object")


def _worst(diff: np.ndarray, bad: np.ndarray, n: int = 3) -> str:
    vs, us = np.nonzero(bad)
    order = np.argsort(diff[vs, us])[:n]
    return "worst: " + ", ".join(f"v={vs[i]} u={us[i]} {diff[vs[i], us[i]]:+.3f} m" for i in order)



def validate(out: Path, future: Path | None = None, iou_min: float = IOU_MIN, workers: int = 1) -> Report:
    """Streamed (coco_stream.py): one image of the annotation files in memory at a time, and what must be
    compared across images (ids, houses, models, stems) as sets."""
    ds = Layout.pinned(out, check=False)
    rep = Report()
    c = rep.checks
    info = _load(ds.dataset_info, c["files"])
    splits_doc = _load(ds.splits, c["files"])
    future = ds.future_root(future) if isinstance(info, dict) else future
    _read_settings(info, rep)
    shared = set(splits_doc["shared_models"]) if _splits_doc_ok(splits_doc) else None
    seen = _Seen(shared, version_check.Shards(ds))
    per_split: dict[str, _SplitSeen] = {}
    with _Poses(iou_min, workers, c["pose_reprojection"]) as poses:
        for split in SPLITS:
            try:
                if (got := _split(ds, split, rep, seen, Path(future) if future else None, poses)) is not None:
                    per_split[split] = got
            except InputError as e:  # a file that breaks off after its first images
                c["files"](False, str(e))
            except Exception as e:  # the last safety net: a finding, never a traceback
                c["structure"](False, f"{split}: validation stopped early: {type(e).__name__}: {e}")
    pan_cats = _load(ds.panoptic_categories, c["files"])
    for split, got in per_split.items():
        c["categories"](pan_cats == got.categories, lambda split=split: "annotations/"
                        f"panoptic_categories.json differs from the categories of panoptic_{split}.json")
    _check_splits(splits_doc, per_split, c["splits"])
    rep.checks["structure"](bool(seen.images) or not per_split, "the dataset has no image")
    _check_orphans(ds, per_split, c["orphans"])
    _check_manifest(ds, per_split, c["manifest"])
    clash = sorted(set(rep.unseen_ids) & seen.annotations)
    c["id_links"](not clash and len(set(rep.unseen_ids)) == len(rep.unseen_ids), lambda: "ids of things no pixel "
                  f"sees (in --volume's records) repeat or are annotation ids ({clash[:3]})")
    return rep


@dataclass
class _Seen:
    """What validate keeps across images and splits."""

    shared: set[str] | None  # splits.json's shared models (None: splits.json is broken, its own finding)
    shards: version_check.Shards  # what post derived, to compare the annotations with
    images: set[int] = field(default_factory=set)
    annotations: set[int] = field(default_factory=set)


@dataclass
class _SplitSeen:
    """What the checks over a whole split need of it."""

    categories: list
    houses: set = field(default_factory=set)
    jids: set = field(default_factory=set)
    stems: dict[str, set[str]] = field(default_factory=dict)  # per kind of per-view file, the images naming one


class _Poses:
    """The pose re-projection jobs, run in batches (a full-size split has millions), on one pool."""

    BATCH = 2048

    def __init__(self, iou_min: float, workers: int, c: Check):
        self.iou_min, self.workers, self.c, self.pool = iou_min, workers, c, None
        self.jobs: list[tuple] = []

    def __enter__(self) -> _Poses:
        return self

    def add(self, job) -> None:
        self.jobs.append(job)
        if len(self.jobs) >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        if self.workers > 1 and len(self.jobs) > 1 and self.pool is None:
            self.pool = spawn_pool(self.workers)
        _pose_checks(self.jobs, self.iou_min, self.pool, self.workers, self.c)
        self.jobs = []

    def __exit__(self, *exc) -> None:
        try:
            if exc[0] is None:
                self.flush()
        finally:
            if self.pool is not None:
                self.pool.terminate()


def _read_settings(info, rep: Report) -> None:
    """The class set, lighting and exposure the dataset says it was built with: they decide what is expected."""
    config = info.get("config") if isinstance(info, dict) else None
    config = config if isinstance(config, dict) else {}
    for key, allowed in (("classes", categories.CLASS_SETS), ("lighting", LIGHTING), ("exposure", EXPOSURES)):
        value = config.get(key, getattr(rep, key))
        if rep.checks["structure"](value in allowed, f"dataset_info.json: config.{key} {value!r} is not one of "
                                   f"{', '.join(allowed)}"):
            setattr(rep, key, value)
    post = info.get("post") if isinstance(info, dict) else None
    post = post if isinstance(post, dict) else {}
    rep.sliver = (post.get("min_visible_px") or 0, post.get("min_visible_fraction") or 0.0)
    flags = post.get("outputs") or []
    if rep.checks["structure"](isinstance(flags, list) and set(flags) <= {o.kind for o in outputs.FLAGS},
                               lambda: f"dataset_info.json: post.outputs {flags!r} are not post outputs (outputs.py)"):
        rep.asked = outputs.asked(config, post) if isinstance(info, dict) else None
    try:
        rep.settings = outputs.recorded_settings(post)
    except typed_json.RecordError as e:
        rep.checks["structure"](False, f"dataset_info.json: {e}")


def _check_categories(split, cats: dict[str, list], c: Check, classes: str) -> None:
    want_all = [(x.id, x.name) for x in categories.class_set(classes)]
    want_things = [(x.id, x.name) for x in categories.CATEGORIES if x.isthing]
    for name, want in (("instances", want_things), ("amodal", want_things), ("panoptic", want_all)):
        got = [(x.get("id"), x.get("name")) for x in cats[name]]
        odd = next((g for g in got if g not in want), "some are missing")
        c(got == want, f"{name}_{split}: categories differ from the table (e.g. {odd})")
    for cat in cats["panoptic"]:
        ref = categories.BY_ID.get(cat.get("id"))
        c(ref is not None and bool(cat.get("isthing")) == ref.isthing,
          lambda cat=cat: f"panoptic_{split}: category {cat.get('id')} has the wrong isthing")


def _split(ds, split, rep, seen: _Seen, future, poses: _Poses) -> _SplitSeen | None:
    """The split's three files streamed side by side, image by image; None when one is unusable."""
    c = rep.checks
    paths = {k: ds.annotations(k, split) for k in coco_stream.KINDS}
    cats = {}
    for kind, p in paths.items():
        try:
            o = coco_stream.outline(p)
        except InputError as e:
            c["files"](False, str(e))
            continue
        c["files"](True, str)
        if _structure(o, p.name, c["structure"]):
            cats[kind] = o.values["categories"]
    if len(cats) < 3:
        return None
    _check_categories(split, cats, c["categories"], rep.classes)
    acc = _SplitSeen(cats["panoptic"])
    streams = {k: coco_stream.items(p, "annotations") for k, p in paths.items()}

    def stray(kind: str, index: int, rec) -> None:
        if c["structure"](isinstance(rec, dict), lambda: f"{kind}_{split}.json: $.annotations[{index}] is "
                          f"{type(rec).__name__}, not an object"):
            c["id_links"](False, f"{kind}_{split} annotation {rec.get('id')}: image_id {rec.get('image_id')!r} is no "
                          "image of the split, or comes out of the images' order")

    for im, got in coco_stream.join(_images(paths, split, rep, seen), streams, stray, lambda e: e.id):
        _image(ds, split, im, got, rep, seen, acc, future, poses)
    return acc


def _images(paths: dict[str, Path], split: str, rep: Report, seen: _Seen) -> Iterator[records.ImageEntry]:
    """The instances file's image entries that are well-formed and in increasing id order, as records; the
    amodal and panoptic files must hold the same list."""
    c = rep.checks
    differ, last = [], None
    trios = itertools.zip_longest(*(coco_stream.items(paths[k], "images") for k in coco_stream.KINDS))
    for i, (im, *others) in enumerate(trios):
        if any(o != im for o in others):
            differ.append(i)
        if not c["structure"](isinstance(im, dict) or (im is None and i > 0), lambda i=i, im=im: f"instances_"
                              f"{split}.json: $.images[{i}] is {type(im).__name__}, not an object") or im is None:
            continue
        if (e := _parse(records.ImageEntry, im, f"instances_{split} image {_id(im)}", c["json_fields"])) is None:
            continue
        if MODES[rep.lighting].exposed(rep.exposure):
            c["json_fields"](e.lighting is not None and e.lighting.get("mode") == rep.lighting
                             and isinstance(e.lighting.get("exposure"), (int, float)),
                             lambda e=e: f"instances_{split} image {e.id}: no lighting record (mode, exposure) "
                             f"of the {rep.lighting} lighting the dataset was built with")
        c["id_links"](e.id >= 1 and e.id not in seen.images, lambda e=e: f"image id {e.id} < 1 or duplicated")
        if not c["id_links"](last is None or e.id > last, lambda e=e, last=last: f"instances_{split} image "
                             f"{e.id} after {last}: images are not in increasing id order"):
            continue
        seen.images.add(e.id)
        last = e.id
        yield e
    c["id_links"](not differ, lambda: f"{split}: image lists differ between files ({len(differ)} entries, the "
                  f"first at $.images[{differ[0] if differ else 0}])")


def _image(ds, split, im: records.ImageEntry, got: dict[str, list], rep: Report, seen: _Seen, acc: _SplitSeen,
           future, poses: _Poses) -> None:
    """One image: its records in the three files parsed once (`_parse`), then checked as records."""
    c = rep.checks
    amodal = [r for raw in got["amodal"]
              if (r := _parse(Amodal, raw, f"amodal_{split} annotation {_id(raw)}", c["json_fields"]))]
    things = [t for raw in got["instances"]
              if (t := _parse(Thing, raw, f"instances_{split} annotation {_id(raw)}", c["json_fields"]))]
    panoptic = [p for raw in got["panoptic"] if (p := _parse(records.PanopticEntry, raw, f"panoptic_{split} entry "
                                                              f"{_id(raw, 'image_id')}", c["json_fields"]))]
    ctx = ImageContext(ds, split, im, {"instances": things, "amodal": amodal, "panoptic": panoptic}, report=rep,
                       settings=rep.settings)
    acc.houses.add(im.house_uid)
    for kind in outputs.BY_KIND:
        if im.written(kind):
            acc.stems.setdefault(kind, set()).add(ctx.stem)
    amodal_by_id = {a.id: a for a in amodal}
    inst_by_id = {}
    for a in things:
        _model_split(a, split, seen.shared, acc, c["splits"])
        if _annotation(a, split, im, amodal_by_id, seen.annotations, c, rep.sliver):
            inst_by_id[a.id] = a
    _image_files(ctx, rep)
    for a in inst_by_id.values():
        _masks_and_pose(a, amodal_by_id.get(a.id), im, split, future, poses, c)
    c["id_links"](len(got["panoptic"]) == 1, lambda: f"panoptic_{split}: image {im.id} has {len(got['panoptic'])} "
                  "entries, not 1")
    for pa in panoptic:
        _panoptic(ds, split, pa, im, inst_by_id, c, rep.classes)
    ctx.things = list(inst_by_id.values())
    _optional_outputs(ctx, rep)
    if len(things) == len(got["instances"]):  # else a record is not one: already a finding
        version_check.compare(seen.shards.view(im.house_uid, ctx.stem), things, f"instances_{split}", c["shard_3d"])


def _optional_outputs(ctx: ImageContext, rep: Report) -> None:
    """The image names exactly the optional outputs the build asked for, where the layout puts them, and
    each passes its check (outputs.py)."""
    c, where = rep.checks["json_fields"], f"{ctx.split} image {ctx.image.id}"
    for o in outputs.VIEW_OUTPUTS:
        if o.option is None:
            continue
        has = ctx.image.written(o.kind)
        if rep.asked is not None and not c(has == (o.kind in rep.asked), lambda o=o, has=has: f"{where}: "
                                           f"{'names' if has else 'does not name'} its {o.kind} file, but the build "
                                           f"{'did not ask' if has else 'asked'} for {o.option} (dataset_info.json)"):
            continue
        if not has:
            continue
        got, want = ctx.image.named(o.kind), ctx.ds.rel(o.kind, ctx.split, ctx.stem)
        if c(got == want, lambda o=o, got=got, want=want: f"{where}: its {o.kind} file is {got!r}, not {want!r}"):
            try:
                OUTPUT_CHECKS[o.kind](ctx, rep.checks[o.kind])
            except InputError as e:  # a damaged file (outputs.decode, SparseVolume.load): this image's finding
                rep.checks[o.kind](False, str(e))


def _model_split(a: Thing, split: str, shared: set[str] | None, acc: _SplitSeen, c: Check) -> None:
    """valid_3d is what splits.json's shared models say (False for a train thing of a shared model)."""
    acc.jids.add(a.jid)
    if shared is None:
        return
    want = not (split == "train" and a.jid in shared)
    c(a.valid_3d is want, lambda: f"{split} annotation {a.id}: valid_3d is {a.valid_3d}, but splits.json says "
      f"{want} for model {a.jid}")


def _annotation(a: Thing, split: str, im: records.ImageEntry, amodal_by_id: dict[int, Amodal], ann_ids: set[int],
                c, sliver: tuple[int, float]) -> bool:
    c["id_links"](a.id >= 1 and a.id not in ann_ids, lambda: f"annotation {a.id} < 1 or duplicated")
    ann_ids.add(a.id)
    c["categories"](a.category_id in categories.THING_IDS,
                    lambda: f"annotation {a.id}: category {a.category_id} is not a thing")
    c["json_fields"](a.model == f"{a.jid}/raw_model.obj",
                     lambda: f"annotation {a.id}: model {a.model!r} is not the model of jid {a.jid!r}")
    am = amodal_by_id.get(a.id)
    c["id_links"](am is not None, lambda: f"annotation {a.id} missing from amodal_{split}")
    if am is not None:
        same = {k: (getattr(a, k), getattr(am, k)) for k in ("image_id", "category_id", "jid", "valid_3d", "boundary",
                                                             "iscrowd") if getattr(a, k) != getattr(am, k)}
        c["id_links"](not same, lambda: f"annotation {a.id}: instances and amodal disagree on {sorted(same)}")
        want = int(records.is_sliver(a.area, am.area, *sliver))
        c["json_fields"](a.iscrowd == want, lambda: f"annotation {a.id}: iscrowd {a.iscrowd}, but the build's "
                         f"--min-visible-px / --min-visible-fraction {sliver} give {want}")
    return c["id_links"](a.image_id == im.id, lambda: f"annotation {a.id}: unknown image_id {a.image_id}")


def _masks_and_pose(a: Thing, am: Amodal | None, im: records.ImageEntry, split: str, future, poses: _Poses,
                    c) -> None:
    m = _rle(a.segmentation, a, im, c["rle"], f"instances_{split} {a.id}")
    if am is None or m is None:
        return
    full = _rle(am.segmentation, am, im, c["rle"], f"amodal_{split} {a.id}")
    vis = _rle(am.visible_mask, None, im, c["rle"], f"amodal_{split} {a.id} visible_mask")
    inv = _rle(am.invisible_mask, None, im, c["rle"], f"amodal_{split} {a.id} invisible_mask")
    if full is None or vis is None or inv is None:
        return
    c["modal_in_amodal"](np.array_equal(vis, m), lambda: f"amodal {a.id}: visible_mask != instance mask")
    c["modal_in_amodal"](not (vis & ~full).any(), lambda: f"amodal {a.id}: visible pixels outside amodal")
    c["modal_in_amodal"](np.array_equal(inv, full & ~vis), lambda: f"amodal {a.id}: invisible != amodal - visible")
    if future is None:
        return
    try:
        o2c = np.array(a.object_to_camera, dtype=float).reshape(4, 4)
        K = np.array(im.K, dtype=float).reshape(3, 3)
    except (TypeError, ValueError):
        c["json_fields"](False, lambda: f"annotation {a.id}: object_to_camera or K is not a matrix")
        return
    poses.add((a.id, str(Path(future) / a.model), o2c, K, im.width, im.height, float(im.near), am.segmentation,
               a.bbox3d))


def _pose_iou(job) -> tuple[int, float | str, str]:
    """IoU of the model placed by the annotation's pose, ray cast through the pixel centres, with its
    amodal mask (or why the model cannot be read); and what is wrong with its bbox3d ("" when it is the
    model's box placed by the pose)."""
    ann_id, model, o2c, K, w, h, near, rle, bbox3d = job
    try:
        v, t = objio.read_mesh(Path(model))
    except (OSError, ValueError) as e:
        return ann_id, f"model unreadable: {e}", ""
    sil = raycast.mesh_silhouette(v, t, o2c, K, w, h, near)
    full = masks.decode(rle)
    return ann_id, float((sil & full).sum() / max((sil | full).sum(), 1)), _bbox3d_problem(bbox3d, o2c, v)


def _bbox3d_problem(bbox3d, o2c: np.ndarray, v: np.ndarray) -> str:
    try:
        corners = np.array(bbox3d, dtype=float)
    except (TypeError, ValueError):
        return "bbox3d is not a list of points"
    if corners.shape != (8, 3) or not np.isfinite(corners).all():
        return f"bbox3d has shape {corners.shape}, not 8 finite corners"
    back = np.c_[corners, np.ones(8)] @ np.linalg.inv(o2c).T  # camera -> model frame
    lo, hi = v.min(0), v.max(0)
    tol = 1e-4 * max(1.0, float(np.abs(v).max()))
    on_box = np.all((np.abs(back[:, :3] - lo) < tol) | (np.abs(back[:, :3] - hi) < tol))
    spans = np.allclose(back[:, :3].min(0), lo, atol=tol) and np.allclose(back[:, :3].max(0), hi, atol=tol)
    return "" if on_box and spans else "bbox3d is not the corners of the model's box placed by object_to_camera"


def _pose_checks(jobs: list, iou_min: float, pool, workers: int, c: Check) -> None:
    if pool is not None and len(jobs) > 1:
        results = pool.map(_pose_iou, jobs, chunksize=max(1, len(jobs) // (8 * workers)))
    else:
        results = map(_pose_iou, jobs)
    for ann_id, iou, box in results:
        if isinstance(iou, str):
            c(False, f"annotation {ann_id}: {iou}")
            continue
        c(iou >= iou_min, lambda ann_id=ann_id, iou=iou: f"annotation {ann_id}: pose re-projects onto its "
          f"amodal mask with IoU {iou:.3f} < {iou_min}")
        c(not box, lambda ann_id=ann_id, box=box: f"annotation {ann_id}: {box}")


def _panoptic(ds, split, pa: records.PanopticEntry, im: records.ImageEntry, inst_by_id: dict[int, Thing], c,
              classes: str) -> None:
    if not c["id_links"](pa.image_id == im.id, lambda: f"panoptic_{split}: unknown image_id {pa.image_id}"):
        return
    p = ds.folder("panoptic", split) / Path(pa.file_name).name
    try:
        ids = rgb_to_id(np.array(Image.open(p).convert("RGB")))
    except (OSError, ValueError) as e:
        c["files"](False, f"{p}: {e}")
        return
    if not c["image_sizes"](ids.shape == (im.height, im.width), lambda: f"{p}: {ids.shape[1]}x{ids.shape[0]} "
                            f"!= image {im.width}x{im.height}"):
        return
    segs = {s.id: s for s in pa.segments_info}
    _stuff_matches_panoptic(ds, split, p, ids, pa.segments_info, c["panoptic"], classes)
    present = set(np.unique(ids).tolist()) - {0}
    c["panoptic"](present == set(segs), lambda: f"panoptic image {im.id}: PNG ids {sorted(present - set(segs))} "
                  f"not in segments_info, segments {sorted(set(segs) - present)} not in PNG")
    for sid, s in segs.items():
        sm = ids == sid
        c["panoptic"](int(sm.sum()) == s.area, lambda s=s, sm=sm: f"panoptic image {im.id} segment "
                      f"{s.id}: area {s.area} != {int(sm.sum())} pixels")
        is_thing = s.instance_id is not None
        c["categories"](s.category_id in (categories.THING_IDS if is_thing else categories.stuff_ids(classes)),
                        lambda s=s, is_thing=is_thing: f"panoptic image {im.id} segment {s.id}: category "
                        f"{s.category_id} is not a {'thing' if is_thing else 'stuff'} class")
        if s.instance_id is not None:
            a = inst_by_id.get(s.instance_id)
            if not c["id_links"](a is not None and a.image_id == im.id and a.category_id == s.category_id,
                                 lambda s=s: f"segment {s.id}: instance_id {s.instance_id} is no instance of "
                                 "this image with this category"):
                continue
            assert a is not None
            m = _rle(a.segmentation, None, im, c["rle"], f"annotation {a.id}")
            c["thing_segments"](m is not None and np.array_equal(m, sm),
                                lambda a=a: f"annotation {a.id}: panoptic segment != instance mask")
            c["thing_segments"](s.iscrowd == a.iscrowd, lambda a=a, s=s: f"annotation {a.id}: "
                                f"panoptic segment iscrowd {s.iscrowd!r} != the instance's {a.iscrowd!r}")


def _stuff_matches_panoptic(ds, split, pan_png: Path, ids: np.ndarray, segments: list[records.Segment], c: Check,
                            classes: str) -> None:
    """panoptic_stuff holds what the panoptic PNG says: each stuff segment's index, 0 on things, 255 on void."""
    p = ds.folder("panoptic_stuff", split) / pan_png.name
    try:
        st = np.asarray(Image.open(p))
    except (OSError, ValueError):
        return  # a missing or unreadable file is the files check's finding
    if st.shape != ids.shape:
        return
    want = np.full(ids.shape, 255, np.int64)
    for seg in segments:
        thing = seg.instance_id is not None
        if seg.category_id in categories.BY_ID and (thing or seg.category_id in categories.stuff_ids(classes)):
            want[ids == seg.id] = 0 if thing else categories.stuff_index(seg.category_id)
    off = int((st != want).sum())
    c(off == 0, lambda: f"{p}: {off} pixels disagree with {pan_png.name} (stuff index, 0 on things, 255 on void)")


def _open_image(p: Path, c: Check):
    try:
        with Image.open(p) as f:
            f.load()
            c(True, str)
            return f.copy()
    except (OSError, ValueError, SyntaxError) as e:
        c(False, f"{p}: {type(e).__name__}: {e}")
        return None


def _image_files(ctx: ImageContext, rep: Report) -> None:
    """Every per-view file opens, has the image's size and sane content."""
    c, ds, split, im, stem = rep.checks, ctx.ds, ctx.split, ctx.image, ctx.stem
    W, H = im.width, im.height
    rgb = _open_image(ds.path("images", split, stem), c["files"])
    if rgb is not None and c["image_sizes"](rgb.size == (W, H), lambda: f"{im.file_name}: {rgb.size} != {(W, H)}"):
        arr = np.asarray(rgb.convert("RGB"))
        c["files"](int(arr.max()) > 8 and float(arr.std()) > 1.0,
                   lambda: f"images/{split}/{im.file_name}: image is black or uniform")
    depth = {kind: _depth_file(ctx, kind, W, H, c) for kind in ("depth", "layout_depth")}
    mm = _png(ds.path("depth_mm", split, stem), W, H, c)
    if mm is not None and depth["depth"] is not None:
        want = np.clip(np.round(depth["depth"] * 1000.0), 0, 65535)
        off = int((np.abs(mm.astype(np.int64) - want) > 1).sum())
        c["depth"](off == 0, lambda: f"depth_mm/{split}/{stem}.png: {off} pixels differ from the depth EXR by more "
                   "than 1 mm")
    st = _png(ds.path("panoptic_stuff", split, stem), W, H, c)
    if st is not None:
        odd = set(np.unique(st).tolist()) - _stuff_png_values(rep.classes)
        c["panoptic"](not odd, lambda: f"panoptic_stuff/{split}/{stem}.png: values {sorted(odd)[:5]} are not 0, a "
                      "stuff index or 255")
    d, lay = depth["depth"], depth["layout_depth"]
    if d is not None and lay is not None:
        both = (d > 0) & (lay > 0)
        bad = both & (lay < d - 0.01)
        c["layout_vs_depth"](seams_only(bad, int(both.sum())), lambda: f"{im.layout_depth_file}: "
                             f"{int(bad.sum())} pixels where layout depth is in front of the modal depth by more "
                             f"than 1 cm, not isolated seam pixels ({_worst(lay - d, bad)})")
        if bad.any():
            rep.notes.append(f"{im.layout_depth_file}: {int(bad.sum())} seam pixels allowed ({_worst(lay - d, bad)})")


def _depth_file(ctx: ImageContext, kind: str, W: int, H: int, c) -> np.ndarray | None:
    """The depth EXR when it opens, has the size and holds finite, non-negative values."""
    p = ctx.path(kind)
    try:
        d = ctx.read(kind)
    except outputs.BadDepthError as e:
        c["depth"](False, f"{e}: depth not finite or negative")
        return None
    except Exception as e:  # OpenEXR raises several types for missing / foreign files
        c["files"](False, f"{p}: {type(e).__name__}: {e}")
        return None
    c["files"](True, str)
    if not c["image_sizes"](d.shape == (H, W), lambda: f"{p}: {d.shape[1]}x{d.shape[0]} != {W}x{H}"):
        return None
    ok = c["depth"](bool(np.all(np.isfinite(d)) and np.all(d >= 0)), lambda: f"{p}: depth not finite or negative")
    c["depth"](bool((d > 0).any()), lambda: f"{p}: depth is 0 everywhere (no surface at all)")
    return d if ok else None


def _png(p: Path, W: int, H: int, c) -> np.ndarray | None:
    img = _open_image(p, c["files"])
    if img is None or not c["image_sizes"](img.size == (W, H), lambda: f"{p}: {img.size} != {(W, H)}"):
        return None
    return np.asarray(img)


def _rle(rle: dict, ann: Thing | Amodal | None, im: records.ImageEntry, chk: Check, where: str) -> np.ndarray | None:
    """Decode a COCO RLE defensively (compressed, str counts, the image's size); None when it is bad."""
    size = rle.get("size")
    if not chk(isinstance(rle.get("counts"), str) and isinstance(size, list) and len(size) == 2
               and all(isinstance(v, int) for v in size),
               lambda: f"{where}: not a compressed RLE with str counts and an [h, w] size"):
        return None
    if not chk(size == [im.height, im.width], lambda: f"{where}: RLE size {size} != image {im.height}x{im.width}"):
        return None
    try:
        m = masks.decode(rle)
    except (TypeError, ValueError, KeyError) as e:
        chk(False, f"{where}: RLE does not decode: {e}")
        return None
    if ann is not None:
        chk(int(m.sum()) == ann.area, lambda: f"{where}: area {ann.area} != {int(m.sum())} mask pixels")
        ok_bbox = len(ann.bbox) == 4 and np.allclose(masks.bbox(m), ann.bbox)
        chk(ok_bbox, lambda: f"{where}: bbox {ann.bbox} != mask bbox {masks.bbox(m)}")
    return m


def _splits_doc_ok(doc) -> bool:
    return isinstance(doc, dict) and all(isinstance(doc.get(k), list) for k in (*SPLITS, "shared_models"))


def _check_splits(doc, per_split: dict[str, _SplitSeen], c: Check) -> None:
    """splits.json agrees with the annotations: houses per split, shared models (valid_3d: `_model_split`)."""
    if not c(_splits_doc_ok(doc), lambda: "splits.json: expected lists train, test and shared_models"):
        return
    c(not set(doc["train"]) & set(doc["test"]), lambda: f"splits.json: houses in both splits: "
      f"{sorted(set(doc['train']) & set(doc['test']))[:3]}")
    for split, got in per_split.items():
        c(got.houses <= set(doc[split]), lambda got=got, split=split: f"splits.json: {split} images come from "
          f"houses it does not list: {sorted(map(str, got.houses - set(doc[split])))[:3]}")
    if len(per_split) == 2:
        in_both = per_split["train"].jids & per_split["test"].jids
        c(in_both <= set(doc["shared_models"]), lambda: "splits.json: models in both splits but not in "
          f"shared_models: {sorted(map(str, in_both - set(doc['shared_models'])))[:3]}")


def _check_manifest(ds: Layout, per_split: dict[str, _SplitSeen], c: Check) -> None:
    """Every file of the version matches its manifest, which names exactly the per-view files the entries do."""
    views = version_check.manifest_files(ds, c)
    if views is None or len(per_split) < len(SPLITS):
        return
    named = {ds.rel(kind, split, s) for split, got in per_split.items() for kind, stems in got.stems.items()
             for s in stems}
    c(named == views, lambda: f"{ds.manifest}: names {len(views - named)} per-view files no image entry names and "
      f"misses {len(named - views)} that entries name, e.g. {sorted(views ^ named)[0]}")


def _check_orphans(ds: Layout, per_split: dict, c: Check) -> None:
    """Per-view files that no image entry refers to (stale files of a dropped view or removed house), but for
    those of an older version still being read (publish.py keeps them until its reader ends)."""
    older = version_check.older_views(ds)
    for kind in ds.VIEW_KINDS + ds.OPTIONAL_KINDS:
        folder = ds.root / kind
        if not folder.is_dir():
            continue
        for sub in sorted(folder.iterdir()):
            got = per_split.get(sub.name)
            if sub.name in SPLITS and got is None:
                continue  # that split's annotation files are broken: already a failure, nothing to compare
            stems = got.stems.get(kind, set()) if got else set()
            for p in sorted(sub.iterdir()) if sub.is_dir() else [sub]:
                if is_temporary(p.name):  # a dead writer's, no reader's: the next post removes it
                    continue
                c((sub.name in SPLITS and p.stem in stems) or f"{kind}/{sub.name}/{p.name}" in older,
                  lambda p=p: f"{p.relative_to(ds.root)}: no image entry refers to it")
