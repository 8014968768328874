"""`front-render export --format instpifu OUT`: a build in the files of the holistic single-view family
(InstPIFu's `dataset/front3d_recon_dataset.py`, the boxes of Total3D / Im3D, net_utils/bins.py), under
`OUT/instpifu/`, with per-model occupancy cached by content under `OUT/occupancy/` (occupancy.py):

    prepare_data/<split>/<task>.pkl      per image: rgb_img, camera (K at twice the image's scale, as their
                                         loader halves it; wrd2cam_matrix; pitch, roll), layout, boxes
    mask/<task>_<obj>.png                each box's visible mask, 0 / 255, the image's size
    split/<split>/<class>.json, all.json [task, obj] per box, their 9 classes
    3dfuture-mean_size.pkl               {class: mean box size (x, y, z of the model, m)} of the train boxes:
                                         their bins.py reads data/3dfront/3dfuture-mean_size.pkl
    OUT/occupancy/<jid>/                 inside_points.obj, outside_points.obj, watertight.obj

Their frames: `wrd2cam_matrix` maps the 3D-FRONT world (y up) to a camera with x left, y up, z forward
(their loader negates x and y to project with K); a box's `tran_matrix` is the model's rotation and its
placement (the scale apart, in `scale`), `cam_center` the centre of the model's box in the OpenCV camera
frame, `size_reg` its size against the class mean (`(size_reg + 1) * mean = size`), `yaw` the model's x
axis in their camera frame (arctan2(z, x)), `bdb2D_pos` the amodal box at twice the image's scale. Their
loader sets `tran_matrix[1, 3] = 0`: a model is placed at the floor, so a thing above it (a wall cabinet)
would land in the wrong place and is left out (counted). Camera pitch and roll follow their
yaw_pitch_roll_from_R over the camera's toward, up and right vectors. The layout box is the axis-aligned
world box of the view's layout depth (walls, floor, ceiling; 1st to 99th percentile per axis). Things of
other classes are left out, as their class set leaves them out; a model with no solid is left out with
its things, one line each, and the export then exits non-zero.
"""

from __future__ import annotations

import logging
import math
import pickle
from pathlib import Path

import numpy as np
from PIL import Image

from ..core import categories, derived, masks
from ..core.atomic import atomic_path, write_json
from ..core.errors import FrontRenderError, UsageError
from ..core.exrio import read_depth
from ..core.objio import bounds
from ..core.paths import SPLITS, Layout, by_image
from .occupancy import NotWatertight, write_occupancy

log = logging.getLogger(__name__)

CLASSES = ("table", "sofa", "cabinet", "night_stand", "chair", "bookshelf", "bed", "desk", "dresser")
# ours -> theirs by name (their label ids: category_label_mapping); stools and lamps are none of theirs
_BY_NAME = {"Tea Table": 0, "Corner/Side Table": 0, "Round End Table": 0, "Dining Table": 0,
            "Three-Seat / Multi-person sofa": 1, "armchair": 1, "Two-seat Sofa": 1, "L-shaped Sofa": 1,
            "Lazy Sofa": 1, "Chaise Longue Sofa": 1,
            "Children Cabinet": 2, "Wardrobe": 2, "Sideboard / Side Cabinet / Console": 2, "Wine Cooler": 2,
            "TV Stand": 2, "Drawer Chest / Corner cabinet": 2, "Nightstand": 3,
            "Dining Chair": 4, "Lounge Chair / Book-chair / Computer Chair": 4, "Dressing Chair": 4,
            "Classic Chinese Chair": 4, "Barstool": 4, "Bookcase / jewelry Armoire": 5, "Shelf": 5,
            "Double Bed": 6, "Bunk Bed": 6, "Bed Frame": 6, "Single bed": 6, "Kids Bed": 6, "Desk": 7,
            "Dressing Table": 8}
THEIRS = {c.id: _BY_NAME[c.name] for c in categories.CATEGORIES if c.name in _BY_NAME}
CV_TO_THEIRS = np.diag([-1.0, -1.0, 1.0, 1.0])  # OpenCV camera -> x left, y up, z forward
ON_FLOOR = 0.01  # m: a model's origin this close to y = 0 stands on the floor


class ExportIncomplete(FrontRenderError):
    """Written, but some models had no solid: their things are not in the export."""


def task_id(im: dict) -> str:
    """Their loader splits `<task>_<obj>` at "_": a house uid and a view, joined by "-"."""
    return f"{im['house_uid']}-{im['view_index']:04d}"


def pitch_roll(world_to_camera) -> tuple[float, float]:
    """Their yaw_pitch_roll_from_R over R = [toward, up, right] (columns, world frame)."""
    c2w = np.linalg.inv(np.asarray(world_to_camera, float))
    toward, up, right = c2w[:3, 2], -c2w[:3, 1], c2w[:3, 0]
    R = np.column_stack([toward, up, right])
    return float(np.arctan(R[1, 0] / math.hypot(R[0, 0], R[2, 0]))), float(np.arctan(-R[1, 2] / R[1, 1]))


def _box(model: Path, o2c: np.ndarray, w2c: np.ndarray, scale: np.ndarray, cls: int) -> dict:
    lo, hi = bounds(model)
    c2w = np.linalg.inv(w2c)
    o2w = c2w @ o2c
    tran = np.eye(4)
    tran[:3, :3] = o2w[:3, :3] / scale  # columns: the rotation, the scale apart
    tran[:3, 3] = o2w[:3, 3]
    wrd2cam = CV_TO_THEIRS @ w2c
    x_axis = (wrd2cam[:3, :3] @ tran[:3, :3])[:, 0]
    return {"tran_matrix": tran, "scale": scale, "size": (hi - lo) * scale, "size_cls": cls,
            "cam_center": (o2c @ np.r_[(lo + hi) / 2, 1.0])[:3], "yaw": float(np.arctan2(x_axis[2], x_axis[0]))}


def _layout(ds: Layout, im: dict) -> dict:
    d = read_depth(ds.root / im["layout_depth_file"])
    rows, cols = np.nonzero(d > 0)
    z = d[rows, cols].astype(np.float64)
    cam = np.column_stack([cols * z, rows * z, z]) @ np.linalg.inv(np.asarray(im["K"], float)).T
    c2w = np.asarray(im["camera_to_world"], float)
    world = cam @ c2w[:3, :3].T + c2w[:3, 3]
    lo, hi = np.percentile(world, 1, axis=0), np.percentile(world, 99, axis=0)
    corners = np.array([[x, y, zz, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for zz in (lo[2], hi[2])])
    pitch, roll = pitch_roll(im["world_to_camera"])
    return {"centroid": (lo + hi) / 2, "size": hi - lo, "pitch": pitch, "roll": roll,
            "bdb3D": (corners @ (CV_TO_THEIRS @ np.asarray(im["world_to_camera"], float)).T)[:, :3]}


def export_instpifu(out: Path, future: Path | None = None, progress: bool = True) -> tuple[Path, list[str]]:
    """The folder, and one line per model left out for having no solid."""
    ds = Layout.pinned(out)
    future = ds.future_root(future)
    if future is None:
        raise UsageError(f"{ds.root}: the build recorded no 3D-FUTURE root; give --future")
    root = ds.root / "instpifu"
    with derived.writing(ds, root) as w:
        w.record, failed = _write(ds, root, future, progress)
    return root, failed


def _write(ds: Layout, root: Path, future: Path, progress: bool) -> tuple[dict, list[str]]:
    from tqdm import tqdm

    occ, failed, solid = ds.occupancy_root, [], {}
    counts = {"boxes": 0, "left_out_off_the_floor": 0, "left_out_class_unseen_in_train": 0}
    per_split = {sp: _boxes(ds, sp, future, counts) for sp in SPLITS}
    jids = sorted({b["jid"] for sp in SPLITS for _, boxes in per_split[sp] for b in boxes})
    for jid in tqdm(jids, desc="instpifu occupancy", unit="model", disable=not progress):
        try:
            write_occupancy(future / jid / "raw_model.obj", occ / jid)
            solid[jid] = True
        except (NotWatertight, ValueError, OSError) as e:
            failed.append(f"{jid}: {e}")
    train = [b for _, boxes in per_split["train"] for b in boxes if b["jid"] in solid]
    mean = {CLASSES[c]: np.mean([b["size"] for b in train if b["size_cls"] == c], axis=0)
            for c in sorted({b["size_cls"] for b in train})}
    with atomic_path(root / "3dfuture-mean_size.pkl") as tmp, open(tmp, "wb") as f:
        pickle.dump(mean, f)
    for sp in SPLITS:
        lists: dict[str, list] = {c: [] for c in CLASSES}
        for im, boxes in per_split[sp]:
            keep = [b for b in boxes if b["jid"] in solid and CLASSES[b["size_cls"]] in mean]
            counts["left_out_class_unseen_in_train"] += sum(b["jid"] in solid for b in boxes) - len(keep)
            if keep:
                _task(ds, root, sp, im, keep, mean, lists)
                counts["boxes"] += len(keep)
        for c, items in lists.items():
            write_json(root / "split" / sp / f"{c}.json", items)
        write_json(root / "split" / sp / "all.json", [x for c in CLASSES for x in lists[c]])
    return {"occupancy": str(occ), "classes": list(CLASSES), "mean_size": {k: v.tolist() for k, v in mean.items()},
            "left_out_models": failed, **counts}, failed


def _boxes(ds: Layout, split: str, future: Path, counts: dict) -> list[tuple[dict, list[dict]]]:
    """Per image, its things of their classes standing on the floor (the others counted in `counts`)."""
    doc, amodal = ds.load("instances", split), ds.load("amodal", split)
    boxes_of = by_image(amodal["annotations"])
    out = []
    for im in doc["images"]:
        w2c = np.asarray(im["world_to_camera"], float)
        rows = []
        for a in boxes_of.get(im["id"], []):
            if a["category_id"] not in THEIRS or a.get("iscrowd"):
                continue
            o2c = np.asarray(a["object_to_camera"], float)
            if abs((np.linalg.inv(w2c) @ o2c)[1, 3]) > ON_FLOOR:
                counts["left_out_off_the_floor"] += 1  # their loader puts every model on the floor
                continue
            b = _box(future / a["model"], o2c, w2c, np.asarray(a["scale"], float), THEIRS[a["category_id"]])
            x, y, bw, bh = a["bbox"]
            rows.append(b | {"jid": a["jid"], "id": a["id"], "bdb2D_pos": 2 * np.array([x, y, x + bw, y + bh]),
                             "mask": a["visible_mask"]})
        out.append((im, rows))
    return out


def _task(ds: Layout, root: Path, split: str, im: dict, boxes: list[dict], mean: dict, lists: dict) -> None:
    task = task_id(im)
    K = np.asarray(im["K"], float).copy()
    K[:2] *= 2  # their loader halves it: the image is "downsampled by 2"
    rgb = np.array(Image.open(ds.path("images", split, Path(im["file_name"]).stem)).convert("RGB"))
    for k, b in enumerate(boxes):
        with atomic_path(root / "mask" / f"{task}_{k}.png") as tmp:
            Image.fromarray(masks.decode(b["mask"]).astype(np.uint8) * 255).save(tmp, format="PNG")
        lists[CLASSES[b["size_cls"]]].append([task, k])
    seq = {"rgb_img": rgb, "sequence_id": task, "scene_id": im["house_uid"], "layout": _layout(ds, im),
           "camera": {"K": K, "scale_factor": 2, "wrd2cam_matrix": CV_TO_THEIRS @ np.asarray(im["world_to_camera"], float)},
           "boxes": {key: np.array([b[key] for b in boxes]) for key in ("jid", "scale", "size_cls", "tran_matrix",
                                                                        "cam_center", "bdb2D_pos", "yaw", "id")}}
    seq["boxes"]["size_reg"] = np.array([b["size"] / mean[CLASSES[b["size_cls"]]] - 1 for b in boxes])
    seq["camera"]["pitch"], seq["camera"]["roll"] = seq["layout"]["pitch"], seq["layout"]["roll"]
    with atomic_path(root / "prepare_data" / split / f"{task}.pkl") as tmp, open(tmp, "wb") as f:
        pickle.dump(seq, f)


def run(out: Path, a) -> list[Path]:
    """`export --format instpifu` (exporters.py)."""
    root, failed = export_instpifu(out, getattr(a, "future", None))
    if failed:
        for line in failed:
            log.error("instpifu: left out (no solid): %s", line)
        raise ExportIncomplete(f"{root}: written without {len(failed)} models that have no solid (their things "
                               "are left out; listed above and in front-render.json)")
    return [root]
