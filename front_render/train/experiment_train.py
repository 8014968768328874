"""The experiment's trainings (detectron2, pytorch3d and Mesh R-CNN imported here only): each trains from
one seed, ends with detectron2's own evaluation, predicts the test split and is scored by `evaluate`."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from ..core import categories
from ..core.atomic import write_bytes
from ..core.image_files import save_panoptic
from ..core.jsonio import read_object
from ..core.paths import Layout
from ..evaluate.evaluate import evaluate, panoptic_metrics
from . import integrations, meshrcnn_adapter

log = logging.getLogger(__name__)

PREFIX, PANOPTIC_PREFIX = "front3d_experiment", "front3d_experiment_panoptic"
AP_KEYS = ("box_ap50", "mask_ap50", "mesh_ap50", "box_ap", "mask_ap", "detections", "things", "usable_things")


def _numbers(results: dict) -> dict[str, float]:
    """Pix3DEvaluator's summary (some values are 0-d tensors), its per-class entries left out."""
    return {k: float(v) for k, v in results.items() if " - " not in k}


def _name(kind: str, split: str) -> str:
    """The registered name of one of the export's Mesh R-CNN files (meshrcnn_adapter.REGISTERED)."""
    return meshrcnn_adapter.REGISTERED[kind].format(prefix=PREFIX, split=split)


def _size(ds: Layout) -> tuple[int, int]:
    im = read_object(ds.meshrcnn("train", "all"))["images"][0]
    return im["width"], im["height"]


def _trained(trainer, seed: int) -> dict:
    """train() from `seed`: detectron2's closing evaluation (the results its loop keeps) and the seconds of
    the steps and of that evaluation."""
    from detectron2.engine import HookBase
    from detectron2.utils.env import seed_all_rng

    class Clock(HookBase):
        def after_step(self):
            self.steps_done = time.monotonic()

    clock = Clock()
    trainer.register_hooks([clock])
    seed_all_rng(seed)
    t = time.monotonic()
    trainer.train()
    results = getattr(trainer, "_last_eval_results", None) or {}  # DefaultTrainer.train's own check reads it
    return {"results": results, "train_seconds": clock.steps_done - t,
            "end_evaluation_seconds": time.monotonic() - clock.steps_done}


def meshrcnn_config(ds: Layout, kind: str, work: Path, schedule, seed: int):
    """The config of one Mesh R-CNN model: only DATASETS.TRAIN (and OUTPUT_DIR) tell the two apart."""
    meshrcnn_adapter.register(ds.root, PREFIX, ds)
    cfg = meshrcnn_adapter.config(_name(kind, "train"), _name("eval1", "test"), size=_size(ds),
                                  iterations=schedule.iterations, output_dir=work, depth=schedule.depth,
                                  lr=schedule.lr, batch=schedule.batch, device=schedule.device, seed=seed)
    cfg.TEST.DETECTIONS_PER_IMAGE = schedule.detections
    return cfg


def meshrcnn(ds: Layout, kind: str, work: Path, schedule, seed: int,
             mesh_score: float = meshrcnn_adapter.MESH_SCORE) -> dict:
    """Mesh R-CNN through the adapter on the export's `kind` train file (all: the partial loss; train,
    the usable things only: the baseline), evaluated after its last step by Pix3DEvaluator on the test
    split's one-thing images."""
    from detectron2.utils.env import seed_all_rng

    cfg = meshrcnn_config(ds, kind, work, schedule, seed)
    seed_all_rng(seed)  # the model's initial weights
    trainer = meshrcnn_adapter.trainer(cfg)
    run = _trained(trainer, seed)
    pix3d = run.pop("results")
    t = time.monotonic()
    preds = meshrcnn_adapter.predict(cfg, trainer.model, _name("all", "test"), work / "predictions_meshes",
                                     mesh_score)
    source = work / "predictions.json"
    write_bytes(source, json.dumps(preds).encode())
    res = evaluate(ds.root, preds, "test", against="amodal", source=source)
    return {"train": kind, "iterations": schedule.iterations, "batch": schedule.batch, **run,
            "evaluate_seconds": time.monotonic() - t, "mesh_score": mesh_score,
            "meshes": sum("model" in p for p in preds), "predictions": str(source),
            "pix3d_evaluator": _numbers(pix3d.get("shape", pix3d)),
            "evaluate": {k: res[k] for k in AP_KEYS}}


def panoptic_config(ds: Layout, work: Path, schedule, seed: int):
    """detectron2's Panoptic FPN on the separated panoptic files: the backbone and schedule of the Mesh R-CNN
    models, a semantic head for 'things' + our stuff classes, the stuff-area limit scaled to the image."""
    from detectron2.config import get_cfg

    cfg = get_cfg()
    size = _size(ds)
    meshrcnn_adapter.from_scratch(cfg, size, schedule.depth, schedule.device)
    m = cfg.MODEL
    m.META_ARCHITECTURE, m.MASK_ON, m.ROI_HEADS.NAME = "PanopticFPN", True, "StandardROIHeads"
    m.ROI_BOX_HEAD.NAME, m.ROI_BOX_HEAD.NUM_FC = "FastRCNNConvFCHead", 2
    m.ROI_MASK_HEAD.NAME, m.ROI_MASK_HEAD.NUM_CONV = "MaskRCNNConvUpsampleHead", 2
    meta = integrations.panoptic_separated_metadata(ds.built_with("classes", "seed"))
    m.SEM_SEG_HEAD.NUM_CLASSES = len(meta["stuff_classes"])
    # detectron2's 4096 px is for COCO's ~640x480: the same share of our image
    m.PANOPTIC_FPN.COMBINE.STUFF_AREA_LIMIT = max(1, round(4096 * size[0] * size[1] / (640 * 480)))
    meshrcnn_adapter.schedule(cfg, f"{PANOPTIC_PREFIX}_train_separated", None, iterations=schedule.iterations,
                              lr=schedule.lr, batch=schedule.batch, seed=seed, output_dir=work)
    cfg.TEST.DETECTIONS_PER_IMAGE = schedule.detections
    return cfg, meta


def panoptic(ds: Layout, work: Path, schedule, seed: int) -> dict:
    from detectron2.engine import DefaultTrainer
    from detectron2.utils.env import seed_all_rng

    integrations.register_panoptic_separated(ds.root, PANOPTIC_PREFIX, ds)
    cfg, meta = panoptic_config(ds, work, schedule, seed)
    seed_all_rng(seed)
    trainer = DefaultTrainer(cfg)
    run = _trained(trainer, seed)
    run.pop("results")
    t = time.monotonic()
    pred_json = predict_panoptic(cfg, trainer.model, f"{PANOPTIC_PREFIX}_test_separated", work / "panoptic_test", meta)
    res = panoptic_metrics(ds, pred_json, "test")
    return {"train": "panoptic", "iterations": schedule.iterations, "batch": schedule.batch, **run,
            "evaluate_seconds": time.monotonic() - t, "predictions": str(pred_json),
            "evaluate": {k: res["all"][k] for k in ("pq", "sq", "rq")} | {"things": res["things"], "stuff": res["stuff"]}}


def predict_panoptic(cfg, model, dataset: str, folder: Path, meta: dict) -> Path:
    """COCO panoptic results (`folder`.json and one PNG per image in `folder`) of a Panoptic FPN, its
    contiguous classes mapped back to our category ids."""
    import torch
    from detectron2.data import build_detection_test_loader

    stuff = {v: k for k, v in meta["stuff_dataset_id_to_contiguous_id"].items()}
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    model.eval()
    with torch.no_grad():
        for (inp,) in build_detection_test_loader(cfg, dataset):
            seg, segments = model([inp])[0]["panoptic_seg"]
            name = Path(inp["file_name"]).with_suffix(".png").name
            save_panoptic(seg.cpu().numpy().astype(np.uint32), folder / name)
            entries.append({"image_id": inp["image_id"], "file_name": name, "segments_info": [
                {"id": int(s["id"]), "category_id": categories.THING_IDS[s["category_id"]] if s["isthing"]
                 else stuff[s["category_id"]]} for s in segments]})
    path = folder.with_suffix(".json")
    write_bytes(path, json.dumps({"annotations": entries}).encode())
    return path

