"""The seed's experiment with the real stack: Mesh R-CNN (built from source with detectron2 and pytorch3d)
trains through the adapter on every image of the tiny build, its own target code lands on our masks, and
`evaluate` equals its Pix3DEvaluator on one thing per image. Skipped, with the install route, where the
stack is not installed (CI: it has no wheels)."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from front_render.core import masks
from front_render.export.consumer_exports import export_meshrcnn, meshrcnn_pose
from front_render.train import meshrcnn_adapter

REASON = meshrcnn_adapter.available()
pytestmark = [pytest.mark.render, pytest.mark.skipif(REASON is not None, reason=f"Mesh R-CNN stack: {REASON}")]


@pytest.fixture(scope="module")
def exported(built_dataset, sample_data):
    export_meshrcnn(built_dataset.root, sample_data / "3D-FUTURE-model")
    return built_dataset.root


def _export(root, split, kind="all"):
    return json.loads((root / "annotations" / f"meshrcnn_{split}{'' if kind == 'train' else '_' + kind}.json").read_text())


def _train(root, prefix, iterations, out):
    """Mesh R-CNN's trainer through the adapter; per step the batch's image ids, the ROI heads' counts
    and the losses."""
    from detectron2.engine import HookBase

    meshrcnn_adapter.register(root, prefix=prefix)
    im = _export(root, "train")["images"][0]
    cfg = meshrcnn_adapter.config(f"{prefix}_train", size=(im["width"], im["height"]), iterations=iterations,
                                  output_dir=out)
    # every foreground proposal is sampled (at most 200 + the appended ground-truth boxes), so each thing's own
    # box (IoU 1) is a foreground proposal of that thing: 16 of 64 per image, the default, can miss one
    cfg.MODEL.ROI_HEADS.BATCH_SIZE_PER_IMAGE, cfg.MODEL.ROI_HEADS.POSITIVE_FRACTION = 512, 1.0
    assert cfg.MODEL.ROI_HEADS.PROPOSAL_APPEND_GT
    trainer = meshrcnn_adapter.trainer(cfg)
    steps, batch = [], []
    trainer.model.register_forward_pre_hook(lambda m, args: batch.append([x["image_id"] for x in args[0]]))

    class Record(HookBase):
        def after_step(self):
            steps.append((batch[-1], dict(self.trainer.model.roi_heads.seen),
                          {k: v.latest() for k, v in self.trainer.storage.histories().items() if k.startswith("loss")}))

    trainer.register_hooks([Record()])
    trainer.train()
    assert len(steps) == iterations
    return steps


def _clipped(box, w, h):
    """The box as Mesh R-CNN's mapper keeps it (x1, y1, x2, y2 clipped to the image)."""
    x, y, bw, bh = box
    return min(max(x, 0), w), min(max(y, 0), h), min(max(x + bw, 0), w), min(max(y + bh, 0), h)


def test_mesh_rcnn_trains_on_every_visible_thing_with_shape_losses_on_usable_ones_only(exported, tmp_path):
    root = tmp_path / "ds"  # a copy whose even images have no usable thing: empty shape sets per image occur
    shutil.copytree(exported, root, ignore=shutil.ignore_patterns("raw", "shards", "preview"))
    d = _export(root, "train")
    for a in d["annotations"]:
        a["usable"] = a["usable"] and a["image_id"] % 2 == 1
    (root / "annotations" / "meshrcnn_train_all.json").write_text(json.dumps(d))
    visible, boxes = {}, {}  # image id -> its non-crowd things; (image, box) -> things with that box
    size = {im["id"]: (im["width"], im["height"]) for im in d["images"]}
    for a in d["annotations"]:
        if not a["iscrowd"]:
            visible.setdefault(a["image_id"], set()).add(a["id"])
            boxes.setdefault((a["image_id"], *_clipped(a["bbox"], *size[a["image_id"]])), []).append(a["id"])
    shadowed = {i for ids in boxes.values() for i in ids[1:]}  # a box twice: its proposal goes to one thing
    usable = {a["id"] for a in d["annotations"] if a["usable"]}
    assert usable and {a["id"] for a in d["annotations"]} - usable  # both kinds are there to tell apart
    shape_seen = set()
    for images, seen, losses in _train(root, "t_front", 8, tmp_path / "run"):
        things = set().union(*(visible.get(i, set()) for i in images))
        assert seen["targets"] == things  # the 2D heads are given every visible thing of the batch
        assert seen["usable_targets"] == things & usable
        assert seen["shape"] == seen["foreground"] & usable  # shape losses: the usable ones, exactly
        assert things - shadowed <= seen["foreground"] <= things  # every thing has its own box as a proposal
        assert all(math.isfinite(v) for v in losses.values()), losses
        assert {"loss_mask", "loss_voxel", "loss_chamfer", "loss_z_reg", "loss_cls"} <= set(losses)
        shape_seen |= seen["shape"]
    assert shape_seen and shape_seen <= usable
    for a in d["annotations"]:  # nothing usable at all: the shape losses are zero, the 2D ones train
        a["usable"] = False
    (root / "annotations" / "meshrcnn_train_all.json").write_text(json.dumps(d))
    for _, seen, losses in _train(root, "t_none", 2, tmp_path / "none"):
        assert seen["shape"] == set() and seen["targets"]
        assert losses["loss_voxel"] == losses["loss_chamfer"] == 0.0 and losses["loss_cls"] > 0


def test_mesh_rcnn_own_targets_land_on_our_masks(exported):
    from front_render.train.meshrcnn_targets import target_ious

    res = target_ious(exported, "train", prefix="t_targets")
    for k, v in res.items():
        print(f"{k}: IoU mean {np.mean(v):.4f} min {np.min(v):.4f} over {len(v)} usable things")
    assert len(res["mesh"]) == sum(a["usable"] for a in _export(exported, "train")["annotations"])
    assert np.mean(res["mesh"]) >= 0.98 and np.min(res["mesh"]) >= 0.95  # measured: 1.0000, 1.0000
    assert np.mean(res["voxel_vs_mesh"]) >= 0.98  # the voxel target sits where the mesh target is (0.990)


def _one_per_image(root, split):
    """Our records, one usable thing per image, numbered as the export's eval1 file."""
    amodal = json.loads((root / "annotations" / f"amodal_{split}.json").read_text())
    ev = _export(root, split, "eval1")
    by_id = {a["id"]: a for a in amodal["annotations"]}
    src_images = {im["id"]: im for im in amodal["images"]}
    imgs, anns = [], []
    for im in ev["images"]:
        (a,) = [x for x in ev["annotations"] if x["image_id"] == im["id"]]
        imgs.append(src_images[im["source_image_id"]] | {"id": im["id"]})
        anns.append(by_id[a["id"]] | {"image_id": im["id"]})
    return {"images": imgs, "annotations": anns, "categories": amodal["categories"]}, ev


def test_evaluate_equals_pix3d_evaluator_on_one_thing_per_image(exported, tmp_path):
    import torch
    from detectron2.structures import Boxes, Instances
    from meshrcnn.utils import shape as shape_utils

    from front_render.core import objio
    from front_render.core.categories import THING_IDS
    from front_render.evaluate.evaluate import evaluate

    split = "train"  # the bigger split: more things, more cases
    ours_gt, ev = _one_per_image(exported, split)
    (tmp_path / "gt.json").write_text(json.dumps(ours_gt))
    future = Path(json.loads((exported / "dataset_info.json").read_text())["config"]["future_root"])
    rng = np.random.default_rng(0)
    contiguous = {c: k for k, c in enumerate(THING_IDS)}
    preds, pix3d_inputs = [], []
    for n, (im, a) in enumerate(zip(ours_gt["images"], ours_gt["annotations"], strict=True)):
        x, y, w, h = a["bbox"]
        case = n % 5  # 0 perfect, 1 box off (IoU ~0.4), 2 mesh moved by 30 %, 3 wrong class, 4 perfect + a second
        dets = []
        box = [x, y, w, h] if case != 1 else [x + 0.45 * w, y, w, h]
        o2c = np.array(a["object_to_camera"], float)
        if case == 2:  # 30 % of the longest edge to the side: F1@0.3 far below 0.5
            o2c[0, 3] += 0.3 * float(np.ptp(a["bbox3d"], axis=0).max())
        cat = a["category_id"] if case != 3 else THING_IDS[(THING_IDS.index(a["category_id"]) + 1) % len(THING_IDS)]
        seg = a["segmentation"] if case != 1 else masks.encode(np.roll(masks.decode(a["segmentation"]), int(0.45 * w), 1))
        dets.append({"image_id": im["id"], "category_id": cat, "score": float(0.5 + 0.4 * rng.random()),
                     "bbox": box, "segmentation": seg, "object_to_camera": o2c.tolist(), "model": a["model"]})
        if case == 4:
            dets.append(dets[0] | {"score": dets[0]["score"] / 2})
        preds += dets
        pix3d_inputs.append((im, dets))
    ours = evaluate(exported, preds, split, gt_file=tmp_path / "gt.json", against="amodal")

    # the same detections as Mesh R-CNN's model outputs: meshes in the unit box of their predicted box
    meta = f"t_front_{split}_eval1"
    meshrcnn_adapter.register(exported, prefix="t_front")
    cfg = meshrcnn_adapter.config(meta, size=(ours_gt["images"][0]["width"], ours_gt["images"][0]["height"]))
    # the trainer's own evaluator (detectron2 calls it after the last iteration): the eval1 file lists all 34
    # categories and not all have test things, which made Mesh R-CNN's closing table raise KeyError
    evaluator = meshrcnn_adapter.trainer(cfg).build_evaluator(cfg, meta)
    assert len({a["category_id"] for a in ours_gt["annotations"]}) < len(THING_IDS)
    evaluator.reset()
    for im, dets in pix3d_inputs:
        inst = Instances((im["height"], im["width"]))
        boxes = torch.tensor([[d["bbox"][0], d["bbox"][1], d["bbox"][0] + d["bbox"][2], d["bbox"][1] + d["bbox"][3]]
                              for d in dets], dtype=torch.float32)
        inst.pred_boxes = Boxes(boxes)
        inst.scores = torch.tensor([d["score"] for d in dets])
        inst.pred_classes = torch.tensor([contiguous[d["category_id"]] for d in dets])
        inst.pred_masks = torch.tensor(np.stack([masks.decode(d["segmentation"]) for d in dets]))
        f = float(im["K"][0][0])
        meshes, dz = [], []
        for d, b in zip(dets, boxes, strict=True):
            v, t = objio.read_mesh(future / d["model"])
            R, tt = meshrcnn_pose(np.array(d["object_to_camera"]), np.zeros(3), 1.0, f)
            p3d = torch.tensor(v @ R.T + tt, dtype=torch.float32)
            zr = torch.stack([p3d[:, 2].min(), p3d[:, 2].max()])
            K = torch.tensor([[f, im["width"] / 2, im["height"] / 2]])
            cub = shape_utils.box2D_to_cuboid3D(zr.view(1, 2), K, b.view(1, 4), torch.tensor([[im["width"], im["height"]]]))
            txz, tyz = shape_utils.cuboid3D_to_unitbox3D(cub)
            pxz = txz(p3d[:, [0, 2]].view(1, -1, 2))[0]
            pyz = tyz(p3d[:, [1, 2]].view(1, -1, 2))[0]
            unit = torch.stack([-pxz[:, 0], -pyz[:, 0], pxz[:, 1]], dim=1)
            meshes.append((unit, torch.tensor(t, dtype=torch.int64)))
            tc = float(zr.mean())
            dz.append([f * float(zr[1] - zr[0]) / tc / float(b[3] - b[1])])
        inst.pred_meshes = meshes
        inst.pred_dz = torch.tensor(dz)
        evaluator.process([{"image_id": im["id"]}], [{"instances": inst}])
    theirs = evaluator.evaluate()["shape"]
    for k in ("box", "mask", "mesh"):
        assert ours[f"{k}_ap50"] == pytest.approx(float(theirs[f"{k}_ap@0.5"]), abs=1e-3), (k, ours, theirs)
    print({k: (ours[f"{k}_ap50"], float(theirs[f"{k}_ap@0.5"])) for k in ("box", "mask", "mesh")})
    assert 0.2 < ours["box_ap50"] < 1 and 0.2 < ours["mesh_ap50"] < 1  # imperfect, not degenerate


def test_experiment_trains_both_models_each_ending_with_its_evaluation(sample_data, tmp_path):
    """One command on a fresh build (tests/fake_worker.py's, not yet exported): export, three trainings,
    the table."""
    from detectron2.data import DatasetCatalog

    from front_render.cli import main
    from front_render.core.paths import Layout
    from front_render.render import workers
    from front_render.train import experiment, experiment_train

    from .conftest import FAKE_WORKER

    root = tmp_path / "ds"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workers, "WORKER", FAKE_WORKER)
        assert main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                     "--cameras", str(sample_data / "camera_data.json"), "--out", str(root), "--resolution", "96x72",
                     "--samples", "1", "--views-per-house", "4"]) == 0
    assert main(["experiment", str(root), "--iterations", "2", "--work", str(tmp_path / "w")]) == 0
    table = json.loads((root / "experiment" / "experiment.json").read_text())
    ds = Layout.pinned(root)
    assert table["version"] == ds.published_version() and table["test_images"] == len(ds.load("amodal", "test")["images"])
    for name in ("baseline", "partial"):
        m = table["models"][name]
        assert "box_ap@0.5" in m["pix3d_evaluator"]  # detectron2's loop evaluated after the last step
        assert all(0 <= m["evaluate"][k] <= 1 for k in ("box_ap50", "mask_ap50", "mesh_ap50"))
        assert m["evaluate"]["things"] == sum(not a["iscrowd"] for a in ds.load("amodal", "test")["annotations"])
    assert all(isinstance(table["models"]["panoptic"]["evaluate"][k], float) for k in ("pq", "sq", "rq"))
    # the two models differ in what trains, nothing else
    schedule = experiment.SCHEDULES["cpu"]
    cfgs = {k: experiment_train.meshrcnn_config(ds, k, tmp_path / k, schedule, 1) for k in ("train", "all")}
    same = cfgs["train"].clone()
    same.DATASETS.TRAIN, same.OUTPUT_DIR = cfgs["all"].DATASETS.TRAIN, cfgs["all"].OUTPUT_DIR
    assert same.dump() == cfgs["all"].dump() and cfgs["train"].DATASETS.TRAIN != cfgs["all"].DATASETS.TRAIN
    trained = {k: [a for d in DatasetCatalog.get(c.DATASETS.TRAIN[0]) for a in d["annotations"]] for k, c in cfgs.items()}
    assert all(a["usable"] for a in trained["train"]) and not all(a["usable"] for a in trained["all"])
    assert {a["ann_id"] for a in trained["train"]} == {a["ann_id"] for a in trained["all"] if a["usable"]}
