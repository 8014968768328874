"""`front-render evaluate`: the seed's metrics on one split, over every visible thing.

- Detections (a JSON list, one entry per detected thing: `image_id`, `category_id`, `score`, `bbox` xywh,
  `segmentation` as compressed or uncompressed RLE or polygons, and for the 3D metric
  `object_to_camera` (4×4, model → OpenCV camera) with `model`, an OBJ path absolute or relative to the
  3D-FUTURE root): AP^box, AP^mask and AP^mesh at 0.5 with Mesh R-CNN's protocol (`seed_metrics`,
  `shape_metrics`), and COCO's AP@[.5:.95] for box and mask (pycocotools' COCOeval) beside them.
- Panoptic predictions (COCO panoptic results JSON and its PNG folder): PQ, SQ, RQ (`panoptic_quality`).
- Layout depth predictions (a folder of `<stem>.npy|.exr|.png`): AbsRel, RMSE, δ < 1.25 (`depth_metrics`).
- Predicted volumes of a `--volume` build (a folder of `<stem>.npz`, each with `distance` in voxels,
  `instance` and `semantic` in PAN3D's 13 labels, dense over the image's grid): PRQ, RSQ, RRQ
  (`reconstruction_quality`).
- Predicted object meshes of an `export --format instpifu` build (a folder of `<task>_<obj>.ply|.obj` in
  each box's canonical frame): InstPIFu's F-score and chamfer (`holistic_metrics`).

Ground truth is the instances file, or with `against="amodal"` the amodal one (for models trained on
amodal boxes and masks, as the Mesh R-CNN adapter is by default).
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from ..core import categories, exrio, masks, records
from ..core.errors import InputError
from ..core.jsonio import read_json, read_object
from ..core.paths import Layout
from ..core.records import check_document
from ..core.volume_grid import SparseVolume
from . import depth_metrics, reconstruction_quality, seed_metrics, shape_metrics
from .panoptic_quality import PQStat, read_ids


def evaluate(out: Path, predictions: list[dict] | None, split: str = "test", future: Path | None = None,
             panoptic: Path | None = None, layout_depth: Path | None = None, against: str = "instances",
             mesh_z: str = "gt", gt_file: Path | None = None, source: str | Path = "predictions",
             models: Path | None = None, volumes: Path | None = None, objects: Path | None = None) -> dict:
    """`gt_file` replaces the split's instances (or amodal) file by another file of the same records (a
    subset, or one thing per image as Mesh R-CNN's evaluator wants); `source` names the detections in
    errors (their file). Predicted meshes (`model`) must lie under the 3D-FUTURE root, the folder of
    `source`, or `models`."""
    ds = Layout.pinned(out)
    ds.require()
    res: dict = {"split": split, "against": against}
    if predictions is not None:
        gt_path = Path(gt_file) if gt_file else ds.annotations(against, split)
        gt = check_document(gt_path, read_object(gt_path), against)
        root = ds.future_root(future)
        roots = [r for r in (root, Path(source).parent if isinstance(source, Path) else None, models) if r]
        res |= _detection_metrics(gt, predictions, root, roots, mesh_z, source)
    if panoptic is not None:
        res["panoptic"] = panoptic_metrics(ds, panoptic, split)
    if layout_depth is not None:
        res["layout_depth"] = depth_errors(ds, Path(layout_depth), split)
    if volumes is not None:
        res["reconstruction"] = reconstruction_metrics(ds, Path(volumes), split)
    if objects is not None:
        from .holistic_metrics import evaluate_objects

        res["objects"] = evaluate_objects(ds, Path(objects), split)
    return res


def load_predictions(path: Path) -> list[dict]:
    preds = read_json(path)
    if not isinstance(preds, list) or not all(isinstance(p, dict) for p in preds):
        raise InputError(path, "$", "expected a list of detections (objects)")
    return preds


def _detection_metrics(gt_doc: dict, predictions: list[dict], root: Path | None, roots: list[Path], mesh_z: str,
                       source: str | Path) -> dict:
    gt = COCO()
    gt.dataset = gt_doc
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        gt.createIndex()
    dets = [_detection(k, p, gt.imgs, source) for k, p in enumerate(predictions)]
    models = {k: _model(p["model"], roots, f"$[{k}].model", source) for k, p in enumerate(predictions)
              if "object_to_camera" in p and root is not None}
    truths = [seed_metrics.Truth(a["id"], a["image_id"], a["category_id"], _xyxy(a["bbox"]), a["segmentation"],
                                 records.usable_for_shape(a), bool(a.get("iscrowd", 0))) for a in gt.dataset["annotations"]]
    anns = gt.anns

    def mesh_f1(d: seed_metrics.Detection, t: seed_metrics.Truth) -> float:
        p = predictions[d.index]
        if d.index not in models or root is None:
            return 0.0  # no 3D prediction, or no ground-truth models to compare with
        pv, pt = shape_metrics.placed(models[d.index], np.array(p["object_to_camera"], float))
        gv, gtf = shape_metrics.placed(root / anns[t.id]["model"], np.array(anns[t.id]["object_to_camera"], float))
        return shape_metrics.f1(pv, pt, gv, gtf, mesh_z)

    ap = seed_metrics.ap50(truths, dets, mesh_f1)
    coco_preds = [dict(p, segmentation=d.rle) for p, d in zip(predictions, dets, strict=True)]
    with contextlib.redirect_stdout(io.StringIO()):
        coco = {kind: _coco_ap(gt, coco_preds, kind) for kind in ("bbox", "segm")}
    name = {c.id: c.name for c in categories.CATEGORIES}
    per_cat = {name[c]: {f"{k}_ap50": ap[k][c] for k in ap if c in ap[k]} for c in ap["box"]}
    return {"box_ap50": seed_metrics.mean(ap["box"]), "mask_ap50": seed_metrics.mean(ap["mask"]),
            "mesh_ap50": seed_metrics.mean(ap["mesh"]), "box_ap": coco["bbox"], "mask_ap": coco["segm"],
            "per_category": per_cat, "detections": len(predictions), "things": len(truths),
            "usable_things": sum(t.usable for t in truths)}


def _detection(k: int, p: dict, images: dict, source: str | Path) -> seed_metrics.Detection:
    """One prediction, checked field by field (errors name the entry and the field)."""
    where = f"$[{k}]"
    for key in ("image_id", "category_id", "score", "bbox", "segmentation"):
        if key not in p:
            raise InputError(source, f"{where}.{key}", "missing")
    if not isinstance(p["image_id"], int) or p["image_id"] not in images:
        raise InputError(source, f"{where}.image_id", f"image {p['image_id']!r} is not in this split; "
                         "predictions of another split? (--split)")
    if not isinstance(p["category_id"], int) or p["category_id"] not in categories.THING_IDS:
        raise InputError(source, f"{where}.category_id", f"{p['category_id']!r} is not a thing class id (1-34)")
    if not _finite_number(p["score"]):
        raise InputError(source, f"{where}.score", f"{p['score']!r} is not a finite number")
    box = p["bbox"]
    if not (isinstance(box, list) and len(box) == 4 and all(map(_finite_number, box)) and box[2] >= 0 <= box[3]):
        raise InputError(source, f"{where}.bbox", f"{box!r} is not [x, y, w, h] of finite numbers, w, h >= 0")
    im = images[p["image_id"]]
    rle = to_rle(p["segmentation"], im["height"], im["width"], f"{where}.segmentation", source)
    if "object_to_camera" in p:
        m = p["object_to_camera"]
        if not (isinstance(m, list) and len(m) == 4 and all(isinstance(r, list) and len(r) == 4
                                                            and all(map(_finite_number, r)) for r in m)):
            raise InputError(source, f"{where}.object_to_camera", "not a 4x4 matrix of finite numbers")
        if not isinstance(p.get("model"), str):
            raise InputError(source, f"{where}.model", "object_to_camera needs a model (an OBJ path)")
    return seed_metrics.Detection(k, p["image_id"], p["category_id"], float(p["score"]), _xyxy(box), rle)


def to_rle(seg, height: int, width: int, where: str = "segmentation", source: str | Path = "predictions") -> dict:
    """Compressed RLE of a COCO segmentation: compressed or uncompressed RLE, or polygons."""
    if isinstance(seg, list):
        if not seg or not all(isinstance(poly, list) and len(poly) >= 6 and len(poly) % 2 == 0
                              and all(map(_finite_number, poly)) for poly in seg):
            raise InputError(source, where, "polygons must be lists of x, y pairs (at least 3 points)")
        return _str_counts(mask_utils.merge(mask_utils.frPyObjects(seg, height, width)))
    if not isinstance(seg, dict) or "counts" not in seg or "size" not in seg:
        raise InputError(source, where, "expected an RLE {size, counts} or a list of polygons")
    if list(seg["size"]) != [height, width]:
        raise InputError(source, f"{where}.size", f"{seg['size']!r} is not the image's [{height}, {width}]")
    counts = seg["counts"]
    if isinstance(counts, list):
        if not all(isinstance(c, int) and c >= 0 for c in counts) or sum(counts) != height * width:
            raise InputError(source, f"{where}.counts", f"uncompressed counts must be non-negative ints "
                             f"summing to {height * width}")
        return _str_counts(mask_utils.frPyObjects(seg, height, width))
    if not isinstance(counts, str):
        raise InputError(source, f"{where}.counts", "expected a string (compressed) or a list of ints")
    if why := masks.rle_problem(counts, height, width):
        raise InputError(source, f"{where}.counts", f"not a compressed RLE of a {height}x{width} mask: {why}")
    return {"size": [height, width], "counts": counts}


def _str_counts(rle: dict) -> dict:
    c = rle["counts"]
    return {"size": list(rle["size"]), "counts": c.decode("ascii") if isinstance(c, bytes) else c}


def _finite_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _xyxy(b) -> tuple[float, float, float, float]:
    return float(b[0]), float(b[1]), float(b[0] + b[2]), float(b[1] + b[3])


MAX_MODEL_BYTES = 256 << 20  # a predicted mesh bigger than any 3D-FUTURE model is refused unread


MAX_COORDINATE = 1e4  # metres: a predicted vertex farther out is damage (1e300 would overflow the metrics)


def _model(model: str, roots: list[Path], where: str, source: str | Path) -> Path:
    """A predicted mesh: a regular file under one of `roots` (the 3D-FUTURE root, the predictions' folder,
    --models), never anything else the process could read (/etc/passwd, /dev/zero), holding faces and
    finite vertices."""
    p = _model_path(model, roots, where, source)
    try:
        v, _ = shape_metrics.read(str(p))
    except (OSError, ValueError) as e:
        raise InputError(source, where, f"{p}: not a mesh ({e})") from None
    if not np.isfinite(v).all() or np.abs(v).max() > MAX_COORDINATE:
        raise InputError(source, where, f"{p}: vertices not finite or beyond {MAX_COORDINATE:g} m")
    return p


def _model_path(model: str, roots: list[Path], where: str, source: str | Path) -> Path:
    if "\0" in model:
        raise InputError(source, where, f"{model[:80]!r} holds a NUL byte")
    p = (Path(model) if Path(model).is_absolute() else roots[0] / model).resolve()
    if not any(p.is_relative_to(r.resolve()) for r in roots):
        raise InputError(source, where, f"{model!r} is outside the 3D-FUTURE root and the predictions' folders "
                         f"({', '.join(map(str, roots))}); --models names another")
    if not p.is_file():
        raise InputError(source, where, f"{p} is not a file")
    if p.stat().st_size > MAX_MODEL_BYTES:
        raise InputError(source, where, f"{p} has {p.stat().st_size} bytes, more than {MAX_MODEL_BYTES}")
    return p


def _coco_ap(gt: COCO, predictions: list[dict], kind: str) -> float:
    if not predictions:
        return 0.0
    ev = COCOeval(gt, gt.loadRes([dict(p) for p in predictions]), kind)
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    return float(ev.stats[0])


def panoptic_metrics(ds: Layout, pred_json: Path, split: str, pred_folder: Path | None = None) -> dict:
    """PQ / SQ / RQ of COCO panoptic results (`pred_folder` defaults to the JSON's path without .json)."""
    pred = read_object(pred_json)
    folder = pred_folder or pred_json.with_suffix("")
    gt = ds.load("panoptic", split)
    by_image = {a["image_id"]: a for a in pred.get("annotations", [])}
    known = {c.id for c in categories.CATEGORIES}
    stat = PQStat()
    for entry in gt["annotations"]:
        p = by_image.get(entry["image_id"])
        if p is None:
            raise InputError(pred_json, "annotations", f"no prediction for image {entry['image_id']}")
        png = folder / p["file_name"]
        if not png.is_file():
            raise InputError(pred_json, f"image {entry['image_id']}.file_name", f"{png} is not a file")
        pred_ids = read_ids(png)
        segs = p.get("segments_info", [])
        listed = {s["id"] for s in segs}
        stray = set(np.unique(pred_ids).tolist()) - listed - {0}
        if stray:
            raise InputError(png, "segments_info", f"segment ids {sorted(stray)[:5]} are in the PNG but not listed")
        bad = [s["category_id"] for s in segs if s.get("category_id") not in known]
        if bad:
            raise InputError(pred_json, f"image {entry['image_id']}.segments_info", f"unknown category {bad[0]!r}")
        gt_ids = read_ids(ds.root / "panoptic" / split / entry["file_name"])
        if gt_ids.shape != pred_ids.shape:
            raise InputError(png, "size", f"{pred_ids.shape} is not the ground truth's {gt_ids.shape}")
        stat.add_image(gt_ids, entry["segments_info"], pred_ids, segs)
    return stat.summary({c.id: c.isthing for c in categories.CATEGORIES})


def depth_errors(ds: Layout, folder: Path, split: str) -> dict:
    per_image = []
    for im in ds.load("instances", split)["images"]:
        gt = exrio.read_depth(ds.root / im["layout_depth_file"])
        pred = depth_metrics.read_prediction(folder, Path(im["file_name"]).stem, (gt.shape[0], gt.shape[1]))
        e = depth_metrics.image_errors(pred, gt)
        if e is not None:
            per_image.append(e)
    return depth_metrics.summarise(per_image)


def reconstruction_metrics(ds: Layout, folder: Path, split: str) -> dict:
    """PRQ / RSQ / RRQ of predicted volumes against the build's, image by image in PAN3D's labels."""
    from ..core.outputs import npz_arrays
    from ..export.pan3d_export import pan3d_class

    to_pan3d = np.zeros(256, np.uint8)
    for c in categories.CATEGORIES:
        to_pan3d[c.id] = pan3d_class(c.id)
    metric = reconstruction_quality.ReconstructionQuality()
    for im in ds.load("instances", split)["images"]:
        rec = im.get("volume")
        if rec is None:
            raise InputError(ds.root, f"image {im['id']}.volume", "built without --volume: no volume to compare with")
        gt = SparseVolume.load(ds.root / rec["file"], rec["size"]).grids(rec, im["K"], im["width"], im["height"])
        path = folder / f"{Path(im['file_name']).stem}.npz"
        if not path.is_file():
            raise InputError(path, "file", f"no predicted volume for image {im['id']}")
        pred = npz_arrays(path, {"distance": ("fiu", 3), "instance": ("iu", 3), "semantic": ("iu", 3)})
        for key, a in pred.items():
            if a.shape != gt["distance"].shape:
                raise InputError(path, key, f"shape {a.shape} is not the image's grid {gt['distance'].shape}")
        fm = gt["frustum_mask"]
        metric.add(reconstruction_quality.segments(pred["distance"], pred["instance"], pred["semantic"], fm),
                   reconstruction_quality.segments(gt["distance"], gt["instance"], to_pan3d[gt["semantic"]], fm))
    return metric.summary()
