"""The post-processor (pure Python): raw renders -> the dataset of docs/output_contract.md.

Two phases so it scales and stays idempotent: each house becomes a shard (its per-view files plus a
JSON of its annotations with local ids) as soon as it is processed; one merge at the end decides
what only the whole dataset can (shared models, dropped images, global ids) and writes the
annotation files once.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import __version__, categories, failures, masks, records
from .atomic import write_json
from .config import output_settings
from .conventions import CONVENTIONS, FRONT_TO_BLENDER, camera_to_world
from .errors import InputError, SettingsChangedError
from .exrio import read_passes, write_vectors
from .front3d import read_json
from .house_rays import HouseRays
from .image_files import (
    beauty_to_srgb,
    exposed_to_srgb,
    linear_to_srgb,
    save_depth,
    save_gray,
    save_jpeg,
    save_panoptic,
    save_png_rgb,
)
from .instance3d import instance_3d
from .lock import OutLock
from .objio import read_vertices
from .paths import SPLITS, Dataset, NotADatasetError, stem
from .pools import spawn_pool
from .raw_contract import InstanceSpec, Job, Meta, ViewSpec

log = logging.getLogger(__name__)
SHARD_VERSION = 3


@dataclass
class SplitOptions:
    train_houses: int | None = None
    test_houses: int | None = None
    splits_file: Path | None = None
    keep_empty: bool = False
    subset: bool = False  # --splits may leave houses of OUT out; their files are removed
    workers: int = 1  # post processes (houses in parallel)


def assign_splits(houses: list[str], opt: SplitOptions) -> dict[str, str]:
    """Houses in uid order: first N train, last M test; default last 10 % (at least one) test.
    `houses` is every house OUT was asked to hold (failed ones included), so a failure never
    reshuffles the others between splits."""
    houses = sorted(houses)
    if opt.splits_file:
        return _splits_from_file(houses, opt)
    n = len(houses)
    for name, v in (("--train-houses", opt.train_houses), ("--test-houses", opt.test_houses)):
        if v is not None and not 0 <= v <= n:
            raise ValueError(f"{name}: must be in 0..{n} (the houses in OUT), got {v}")
    if opt.train_houses is None and opt.test_houses is None:
        n_test = max(1, round(n * 0.1)) if n else 0
        n_train = n - n_test
    else:
        n_train = opt.train_houses if opt.train_houses is not None else n - (opt.test_houses or 0)
        n_test = opt.test_houses if opt.test_houses is not None else n - n_train
        if n_train + n_test > n:
            raise ValueError(f"--train-houses {n_train} + --test-houses {n_test} > the {n} houses in OUT")
    out = {h: "train" for h in houses[:n_train]}
    out.update({h: "test" for h in houses[n - n_test:] if n_test})
    return out


def _splits_from_file(houses: list[str], opt: SplitOptions) -> dict[str, str]:
    data = read_json(Path(opt.splits_file))
    if not isinstance(data, dict):
        raise InputError(opt.splits_file, "$", "expected an object {\"train\": [uids], \"test\": [uids]}")
    if extra := sorted(set(data) - set(SPLITS) - {"shared_models"}):
        raise InputError(opt.splits_file, f"$.{extra[0]}", f"unknown split (expected {', '.join(SPLITS)})")
    known = set(houses)
    out: dict[str, str] = {}
    for split in SPLITS:
        listed = data.get(split, [])
        if not isinstance(listed, list) or not all(isinstance(h, str) for h in listed):
            raise InputError(opt.splits_file, f"$.{split}", "expected a list of house uids")
        for i, h in enumerate(listed):
            if out.setdefault(h, split) != split:
                raise InputError(opt.splits_file, f"$.{split}[{i}]", f"house {h} is listed in two splits")
            if h not in known:
                raise InputError(opt.splits_file, f"$.{split}[{i}]", f"house {h!r} is not in OUT (never rendered "
                                 "there); check the uid")
    unlisted = sorted(known - set(out))
    if unlisted and not opt.subset:
        raise InputError(opt.splits_file, "$", f"{len(unlisted)} houses of OUT are in no split (e.g. "
                         f"{unlisted[0]}); list them, or pass --splits-subset to leave them out of the dataset")
    return out


def _depth(z: np.ndarray, far: float) -> np.ndarray:
    z = np.where(np.isfinite(z) & (z > 0) & (z < far), z, 0.0)
    return z.astype(np.float32)


def _thing(inst: InstanceSpec, obj: Path, modal: np.ndarray, full: np.ndarray, view: ViewSpec, W: int,
           H: int) -> dict:
    """One thing's shard entry: its masks (modal, amodal, invisible) and its 3D annotation."""
    verts = read_vertices(obj)
    o2w = np.array(inst.object_to_world)
    geo = instance_3d(o2w, np.array(view.world_to_camera), np.array(view.K), verts, W, H, view.near)
    occl = full & ~modal
    a_area = int(full.sum())
    return {
        "pass_index": inst.pass_index, "instance_key": inst.instance_key, "category_id": inst.category_id,
        "jid": inst.jid, "model": inst.model,
        "segmentation": masks.encode(modal), "area": int(modal.sum()), "bbox": masks.bbox(modal),
        "amodal_segmentation": masks.encode(full), "amodal_area": a_area, "amodal_bbox": masks.bbox(full),
        "invisible_mask": masks.encode(occl), "occlude_rate": round(int(occl.sum()) / max(a_area, 1), 6),
        "scale": _scale(o2w), **geo,
    }


def process_view(ds: Dataset, meta: Meta, view: ViewSpec, split: str, rays: HouseRays) -> dict:
    raw = ds.raw(meta.house)
    W, H = meta.config.width, meta.config.height
    s = stem(meta.house, view.index)
    beauty = read_passes(raw.root / view.files[0])
    ids = read_passes(raw.root / view.files[1])
    index = ids["IndexOB"]
    lighting = dataclasses.asdict(view.lighting) if view.lighting else {}
    if lighting:  # natural or mixed: exposed per view, and the exposure is part of the record
        rgb, exposure = exposed_to_srgb(beauty["Combined"])
        lighting.update(exposure)
    else:
        rgb = beauty_to_srgb(beauty["Combined"])
    save_jpeg(rgb, ds.path("images", split, s))
    save_depth(_depth(ids["Depth"], view.far), ds.path("depth", split, s), ds.path("depth_mm", split, s))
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
        full = rays.silhouette(inst, view, W, H, visible=modal)
        instances.append(_thing(inst, rays.model_path(inst), modal, full, view, W, H))
        pan[modal] = inst.pass_index
        sem[modal] = 0
    stuff = []
    for cid in categories.stuff_ids(meta.config.classes):
        m = index == categories.STUFF_PASS_BASE + cid
        if m.any():
            pan[m] = categories.STUFF_PASS_BASE + cid
            sem[m] = categories.stuff_index(cid)
            stuff.append({"id": categories.STUFF_PASS_BASE + cid, "category_id": cid, "area": int(m.sum()), "bbox": masks.bbox(m)})
    save_panoptic(pan, ds.path("panoptic", split, s))
    save_gray(sem, ds.path("panoptic_stuff", split, s))
    w2c = np.array(view.world_to_camera)
    return {
        "stem": s, "house_uid": meta.house, "view_index": view.index, "width": W, "height": H,
        "K": view.K, "world_to_camera": view.world_to_camera,
        "camera_to_world": camera_to_world(w2c).round(9).tolist(),
        "near": view.near, "far": view.far, "instances": instances, "stuff": stuff, "optional": extra,
        **({"lighting": lighting} if lighting else {}),
    }


def _optional_files(ds: Dataset, meta: Meta, view: ViewSpec, split: str, s: str, beauty: dict, ids: dict) -> list:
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


def _shard_ok(ds: Dataset, house: str, split: str, done: dict) -> bool:
    """The shard was made from this DONE for this split, and every file it wrote is still there, whole
    (the sizes it recorded: a truncated copy or a half-deleted folder is made again from raw)."""
    p = ds.shard(house)
    if not p.exists() or p.stat().st_mtime < ds.raw(house).done.stat().st_mtime:
        return False
    try:
        shard = json.loads(p.read_text())
    except json.JSONDecodeError:
        return False
    if (shard.get("version") != SHARD_VERSION or shard.get("split") != split
            or shard.get("fingerprint") != done.get("fingerprint")):
        return False
    return all(_size(ds.path(kind, split, im["stem"])) == size for im in shard["images"]
               for kind, size in im["sizes"].items())


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except OSError:
        return -1


def process_house(ds: Dataset, house: str, split: str, future_root: str) -> dict:
    done = ds.raw(house).read_done() or {}
    if _shard_ok(ds, house, split, done):
        return json.loads(ds.shard(house).read_text())
    ds.remove_house_outputs(house)  # in every split: nothing of an earlier build (other settings) survives
    meta = Meta.load(ds.raw(house).meta)
    rays = HouseRays(Job.load(ds.raw(house).job), future_root)
    images = []
    for v in meta.views:
        im = process_view(ds, meta, v, split, rays)
        im["sizes"] = {kind: _size(ds.path(kind, split, im["stem"])) for kind in ds.VIEW_KINDS + tuple(im["optional"])}
        images.append(im)
    shard = {"version": SHARD_VERSION, "house": house, "split": split, "fingerprint": done.get("fingerprint"),
             "images": images}
    write_json(ds.shard(house), shard)
    return shard


def _categories(things_only: bool, classes: str) -> list[dict]:
    cats = [c.as_coco() for c in categories.class_set(classes) if c.isthing or not things_only]
    if things_only:
        for c in cats:
            c.pop("isthing"), c.pop("color")
    return cats


def _image_entries(ds: Dataset, sp: str, im: dict, img_id: int, first_ann_id: int) -> dict[str, list | dict]:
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
        base = {"id": ann_id, "image_id": img_id, "category_id": inst["category_id"], "iscrowd": 0}
        instances.append(records.ThingAnnotation(**base, segmentation=inst["segmentation"], area=inst["area"],
                                                 bbox=inst["bbox"], **geo))
        amodal.append(records.AmodalAnnotation(**base, segmentation=inst["amodal_segmentation"],
                                               area=inst["amodal_area"], bbox=inst["amodal_bbox"],
                                               visible_mask=inst["segmentation"], invisible_mask=inst["invisible_mask"],
                                               occlude_rate=inst["occlude_rate"], **geo))
        segments.append(records.Segment(id=inst["pass_index"], category_id=inst["category_id"], area=inst["area"],
                                        bbox=inst["bbox"], iscrowd=0, instance_id=ann_id))
    segments += [records.Segment(**s, iscrowd=0) for s in im["stuff"]]
    pan = records.PanopticEntry(image_id=img_id, file_name=f"{im['stem']}.png", segments_info=segments)
    return {"images": records.to_json(image), "instances": [records.to_json(a) for a in instances],
            "amodal": [records.to_json(a) for a in amodal], "panoptic": records.to_json(pan)}


def merge(ds: Dataset, shards: list[dict], opt: SplitOptions, config: dict | None = None,
          settings_fp: str | None = None) -> dict:
    """Global decisions and ids; writes annotations/*, splits.json, dataset_info.json."""
    shards = sorted(shards, key=lambda s: (SPLITS.index(s["split"]), s["house"]))
    jids = {split: {i["jid"] for s in shards if s["split"] == split for im in s["images"] for i in im["instances"]}
            for split in SPLITS}
    shared = sorted(jids["train"] & jids["test"])
    files: dict[str, dict[str, list]] = {sp: {"images": [], "instances": [], "amodal": [], "panoptic": []} for sp in SPLITS}
    img_id = ann_id = 0
    counts = {sp: {"images": 0, "dropped": 0, "instances": 0, "usable_for_shape": 0} for sp in SPLITS}
    for shard in shards:
        sp = shard["split"]
        for im in shard["images"]:
            for inst in im["instances"]:
                inst["valid_3d"] = not (sp == "train" and inst["jid"] in shared)
            usable = [i for i in im["instances"] if i["valid_3d"] and not i["boundary"]]
            if not usable and not opt.keep_empty:
                counts[sp]["dropped"] += 1
                ds.remove_view_files(sp, im["stem"])
                continue
            img_id += 1
            for kind, entry in _image_entries(ds, sp, im, img_id, ann_id + 1).items():
                files[sp][kind] += entry if isinstance(entry, list) else [entry]
            ann_id += len(im["instances"])
            counts[sp]["images"] += 1
            counts[sp]["instances"] += len(im["instances"])
            counts[sp]["usable_for_shape"] += len(usable)
    houses = {sp: sorted(s["house"] for s in shards if s["split"] == sp) for sp in SPLITS}
    _write(ds, files, houses, shared, counts, opt, config, settings_fp)
    return {"counts": counts, "shared_models": shared, "houses": houses}


def _write(ds: Dataset, files, houses, shared, counts, opt: SplitOptions, config, settings_fp) -> None:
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
                                         "keep_empty": opt.keep_empty, "splits_subset": opt.subset},
        "settings_fingerprint": settings_fp,
        "conventions": CONVENTIONS, "categories": _categories(False, classes), "counts": counts,
        "shared_models": len(shared), **_class_notes(classes),
    }, indent=1)


def _class_notes(classes: str) -> dict:
    """What `--classes extended` changes, stated where consumers look (docs/output_contract.md)."""
    if classes == "seed":
        return {}
    return {"classes": {"set": classes, "stuff": list(categories.stuff_ids(classes)),
                        "void": "id 0 in the panoptic PNGs and 255 in panoptic_stuff: sky seen through window and "
                                "door openings (no surface: depth 0), and meshes of no class (holes, baseboards, "
                                "built-in cabinets, objects outside the 34 things)",
                        "layout_depth": "walls, floors and ceilings only, as in the seed: doors and windows are "
                                        "openings in the layout"}}


def _resolved_config(metas: dict[str, Meta], future_root: str | None) -> dict:
    """The one render config of every house, plus the absolute 3D-FUTURE root the `model` paths are
    relative to: the last render's (settings.json), since house fingerprints cover the models' bytes and a
    moved root holds the same models; else the one the houses recorded. Houses that differ in anything
    their output depends on are an error."""
    configs: dict[str, list[str]] = {}
    for h, m in metas.items():
        key = [output_settings(m.config.as_dict()), future_root or m.future_root]
        configs.setdefault(json.dumps(key, sort_keys=True), []).append(h)
    if len(configs) > 1:
        a, b = (hs[0] for hs in list(configs.values())[:2])
        raise SettingsChangedError(f"raw/{a}/meta.json", "config", f"differs from raw/{b}/meta.json (other settings "
                                   "or 3D-FUTURE root); render them again with the same settings")
    first = next(iter(metas.values()), None)
    return dict(first.config.as_dict(), future_root=future_root or first.future_root) if first else {}


def _universe(ds: Dataset) -> tuple[list[str], str | None, str | None]:
    """Every house OUT was asked to hold (recorded by the render stage), the settings fingerprint and
    the 3D-FUTURE root of the last render."""
    if ds.settings.exists():
        s = read_json(ds.settings)
        if isinstance(s, dict) and isinstance(s.get("houses"), list):
            return sorted(s["houses"]), s.get("fingerprint"), s.get("future_root")
        raise InputError(ds.settings, "$.houses", "expected a list of house uids")
    return sorted(p.name for p in ds.raw_root.iterdir() if p.is_dir()), None, None


def run_post(out: Path, opt: SplitOptions, progress: bool = True) -> dict:
    ds = Dataset(Path(out))
    if not ds.raw_root.is_dir():
        raise NotADatasetError(f"{ds.root}: no render output here (no raw/ folder); check the path, or render "
                               "first with `front-render render` / `build`")
    with OutLock(ds.root):
        return _post_locked(ds, opt, progress)


def _shard_job(job: tuple[str, str, str, str]) -> tuple[str, dict | str]:
    """One house in a post worker: its shard, or what went wrong (an unforeseen error included)."""
    root, house, split, future_root = job
    try:
        return house, process_house(Dataset(Path(root)), house, split, future_root)
    except Exception as e:
        return house, f"{type(e).__name__}: {e}"


def _shards(jobs: list, workers: int):
    """Houses are independent: with several, post spreads them over processes (spawned, so no
    inherited threads or locks)."""
    if workers <= 1 or len(jobs) <= 1:
        yield from map(_shard_job, jobs)
        return
    with spawn_pool(min(workers, len(jobs))) as pool:
        yield from pool.imap_unordered(_shard_job, jobs)


def _post_locked(ds: Dataset, opt: SplitOptions, progress: bool) -> dict:
    houses, settings_fp, future_root = _universe(ds)
    splits = assign_splits(houses, opt)
    shards_dir = ds.shard("x").parent
    sharded = {p.stem for p in shards_dir.glob("*.json")} if shards_dir.is_dir() else set()
    for h in sorted((set(houses) | sharded) - set(splits)):  # left out (--splits-subset) or forgotten
        ds.remove_house_outputs(h)
    earlier = {f["house"]: f for f in failures.read(ds.failures)}
    missing, ready = [], []
    for h in sorted(splits):
        why = ds.raw(h).verify()
        if why is None:
            ready.append(h)
        else:
            if h in earlier:
                why = f"{earlier[h].get('stage')} failed: {earlier[h].get('reason', '')[:200]}"
            missing.append({"house": h, "reason": f"no complete render ({why})"})
    mixed = [h for h in ready if settings_fp and ds.raw(h).read_done().get("settings_fingerprint") != settings_fp]
    if mixed:
        raise SettingsChangedError(ds.root, "raw/", f"{len(mixed)} houses (e.g. {mixed[0]}) were rendered with "
                                   "other settings than the rest; render them again with --rerender-changed, or "
                                   "leave them out with --splits")
    config = _resolved_config({h: Meta.load(ds.raw(h).meta) for h in ready}, future_root)
    shards, failed = [], list(missing)
    jobs = [(str(ds.root), h, splits[h], config["future_root"]) for h in ready]
    for house, shard in tqdm(_shards(jobs, opt.workers), total=len(jobs), desc="post", unit="house",
                             disable=not progress):
        if isinstance(shard, dict):
            shards.append(shard)
        else:  # one bad house never stops the dataset
            log.error("post %s: %s", house, shard)
            failures.record(ds.failures, house, "post", shard)
            failed.append({"house": house, "reason": f"post failed: {shard}"})
    summary = merge(ds, shards, opt, config, settings_fp)
    summary["failed"] = failed
    summary["errors"] = []
    if not any(c["images"] for c in summary["counts"].values()):
        summary["errors"].append("the dataset has no image: no view shows a centred thing with a valid model "
                                 "(are the 3D-FUTURE models there? --keep-empty keeps such views)")
    return summary
