"""Mesh R-CNN trained as the seed trains it: every visible thing in 2D, shape losses on usable things.

The seed's partial loss is L_box + L_class + L_mask + 1 · (L_z + L_voxel + L_mesh), with 1 = 1 for a thing
that is usable for shape (centred, its model not shared with test, not a sliver). Mesh R-CNN's own
trainer runs unchanged around three pieces here:

- `register(root)`: `<prefix>_<split>` from `meshrcnn_<split>_all.json` (every visible thing, its
  `usable` flag and annotation id), `<prefix>_<split>_usable` (only the usable ones: the seed's baseline,
  which trains every head on them) and `<prefix>_<split>_eval1` (one thing per image, for
  Pix3DEvaluator). Run `front-render export --format meshrcnn OUT` first.
- `Mapper`: Mesh R-CNN's mapper, plus `gt_usable` and `gt_ann_ids` on each image's instances.
- `FrontMeshRCNNROIHeads` (in detectron2's ROI_HEADS_REGISTRY): Mesh R-CNN's ROI heads whose z, voxel
  and mesh losses see only foreground proposals matched to usable things, with ground-truth voxels and
  meshes of different sizes padded per image (its target code stacks them, written for Pix3D's one
  object per image). Padding repeats a point or an unreferenced vertex, which changes no target.

`config(...)` sets what the data needs (34 classes, native resolution, no flips: the exported camera is
exact at the exported size) and a from-scratch setup that trains finite on the CPU. detectron2,
pytorch3d and Mesh R-CNN are imported only when these are called (README: "Mesh R-CNN" for the install).
"""

from __future__ import annotations

from pathlib import Path

from ..core import categories
from ..core.jsonio import read_object
from ..core.paths import SPLITS, Layout

INSTALL_HINT = ("detectron2, pytorch3d and Mesh R-CNN are built from their sources: `make meshrcnn-stack` "
                "(~45 min; README, 'Training Mesh R-CNN')")
ROI_HEADS = "FrontMeshRCNNROIHeads"


def available() -> str | None:
    """None when the stack imports, else the reason (for skips and errors)."""
    try:
        import detectron2  # noqa: F401
        import meshrcnn  # noqa: F401
        import pytorch3d._C  # noqa: F401
    except ImportError as e:
        return f"{e}; {INSTALL_HINT}"
    return None


def load(json_file: Path, root: Path) -> list[dict]:
    """detectron2 dataset dicts in the form Mesh R-CNN's loader makes, with `usable` and `ann_id` kept;
    crowd (sliver) things are left out here, as Mesh R-CNN's mapper would drop them."""
    from detectron2.structures import BoxMode

    d = read_object(Path(json_file))
    contiguous = {c: k for k, c in enumerate(categories.THING_IDS)}
    per_image: dict[int, list[dict]] = {im["id"]: [] for im in d["images"]}
    for a in d["annotations"]:
        if a["iscrowd"] or a["bbox"][2] <= 0 or a["bbox"][3] <= 0:
            continue
        per_image[a["image_id"]].append({
            "iscrowd": 0, "bbox": a["bbox"], "bbox_mode": BoxMode.XYWH_ABS,
            "category_id": contiguous[a["category_id"]], "segmentation": str(root / a["segmentation"]),
            "voxel": str(root / a["voxel"]), "mesh": a["model"], "K": a["K"], "R": a["rot_mat"],
            "t": a["trans_mat"], "usable": bool(a["usable"]), "ann_id": a["id"]})
    return [{"file_name": str(root / im["file_name"]), "height": im["height"], "width": im["width"],
             "image_id": im["id"], "focal": im["focal"], "annotations": per_image[im["id"]]} for im in d["images"]]


REGISTERED = {"all": "{prefix}_{split}", "train": "{prefix}_{split}_usable", "eval1": "{prefix}_{split}_eval1"}


def register(root: str | Path, prefix: str = "front3d_meshrcnn", ds: Layout | None = None) -> list[str]:
    """`ds`: a pinned Layout of `root`, so that what trains is the version it holds."""
    from detectron2.data import DatasetCatalog, MetadataCatalog

    from .integrations import thing_metadata

    root = Path(root).resolve()
    ds, names = ds or Layout(root), []
    for split in SPLITS:
        for kind, pattern in REGISTERED.items():
            name = pattern.format(prefix=prefix, split=split)
            json_file = ds.meshrcnn(split, kind)
            if not json_file.is_file():
                raise FileNotFoundError(f"{json_file}: run `front-render export --format meshrcnn {root}` first")
            if name in DatasetCatalog.list():
                DatasetCatalog.remove(name)
                MetadataCatalog.remove(name)
            DatasetCatalog.register(name, lambda j=json_file: load(j, root))
            MetadataCatalog.get(name).set(json_file=str(json_file), image_root=str(root), evaluator_type="pix3d",
                                          **thing_metadata())
            names.append(name)
    return names


def config(train: str, test: str | None = None, *, size: tuple[int, int], iterations: int = 100,
           output_dir: str | Path = "output/meshrcnn", depth: int = 18, lr: float = 0.005, batch: int = 2,
           device: str = "cpu", seed: int = -1):
    """A Mesh R-CNN config for our data, from scratch (no pretrained weights), CPU unless changed.

    `size` is the exported (width, height): training and testing run at that size so the exported camera
    stays exact (the mapper's resize and flip would move its targets by pixels)."""
    from detectron2.config import get_cfg
    from meshrcnn.config import get_meshrcnn_cfg_defaults

    _register_heads()
    cfg = get_cfg()
    get_meshrcnn_cfg_defaults(cfg)
    m = cfg.MODEL
    m.MASK_ON = m.VOXEL_ON = m.MESH_ON = m.ZPRED_ON = True
    from_scratch(cfg, size, depth, device)
    m.ROI_HEADS.NAME = ROI_HEADS
    m.ROI_HEADS.IOU_THRESHOLDS, m.ROI_HEADS.IOU_LABELS = [0.2, 0.5], [-1, 0, 1]  # Mesh R-CNN's Pix3D values
    m.ROI_BOX_HEAD.NAME, m.ROI_BOX_HEAD.NUM_FC, m.ROI_BOX_HEAD.POOLER_RESOLUTION = "FastRCNNConvFCHead", 2, 7
    m.ROI_MASK_HEAD.NAME, m.ROI_MASK_HEAD.NUM_CONV, m.ROI_MASK_HEAD.POOLER_RESOLUTION = \
        "MaskRCNNConvUpsampleHead", 2, 14
    m.ROI_Z_HEAD.NAME, m.ROI_Z_HEAD.Z_REG_WEIGHT, m.ROI_Z_HEAD.SMOOTH_L1_BETA = "FastRCNNFCHead", 1.0, 1.0
    v = m.ROI_VOXEL_HEAD
    v.NAME, v.POOLER_RESOLUTION, v.NUM_CONV, v.NUM_DEPTH = "VoxelRCNNConvUpsampleHead", 12, 2, 24
    v.CLS_AGNOSTIC_VOXEL, v.LOSS_WEIGHT, v.CUBIFY_THRESH = True, 3.0, 0.2
    h = m.ROI_MESH_HEAD
    h.NAME, h.POOLER_RESOLUTION, h.NUM_STAGES, h.NUM_GRAPH_CONVS, h.GRAPH_CONV_DIM = \
        "MeshRCNNGraphConvHead", 14, 1, 1, 64
    h.GT_COORD_THRESH, h.CHAMFER_LOSS_WEIGHT, h.NORMALS_LOSS_WEIGHT, h.EDGE_LOSS_WEIGHT = 5.0, 1.0, 0.1, 1.0
    h.GT_NUM_SAMPLES = h.PRED_NUM_SAMPLES = 1000
    schedule(cfg, train, test, iterations=iterations, lr=lr, batch=batch, seed=seed, output_dir=output_dir)
    return cfg


def from_scratch(cfg, size: tuple[int, int], depth: int = 18, device: str = "cpu") -> None:
    """What any detectron2 model here shares (Mesh R-CNN, Panoptic FPN): a ResNet-FPN with group norm and
    no pretrained weights, anchors for small images, our 34 thing classes, the native size without flips."""
    m = cfg.MODEL
    m.DEVICE, m.WEIGHTS = device, ""
    m.BACKBONE.NAME, m.BACKBONE.FREEZE_AT = "build_resnet_fpn_backbone", 0
    m.RESNETS.DEPTH, m.RESNETS.NORM = depth, "GN"  # GN: no frozen statistics to learn without weights
    m.RESNETS.RES2_OUT_CHANNELS = 64 if depth < 50 else 256
    m.RESNETS.OUT_FEATURES = m.FPN.IN_FEATURES = ["res2", "res3", "res4", "res5"]
    m.FPN.NORM = "GN"
    m.ANCHOR_GENERATOR.SIZES = [[8], [16], [32], [64], [128]]
    m.RPN.IN_FEATURES = ["p2", "p3", "p4", "p5", "p6"]
    m.RPN.POST_NMS_TOPK_TRAIN = m.RPN.POST_NMS_TOPK_TEST = 200
    m.ROI_HEADS.IN_FEATURES = ["p2", "p3", "p4", "p5"]
    m.ROI_HEADS.NUM_CLASSES, m.ROI_HEADS.BATCH_SIZE_PER_IMAGE = len(categories.THING_IDS), 64
    w, hgt = size
    cfg.INPUT.MIN_SIZE_TRAIN, cfg.INPUT.MIN_SIZE_TEST = (min(w, hgt),), min(w, hgt)
    cfg.INPUT.MAX_SIZE_TRAIN = cfg.INPUT.MAX_SIZE_TEST = max(w, hgt)
    cfg.INPUT.RANDOM_FLIP = "none"
    cfg.INPUT.MASK_FORMAT = "bitmask"
    cfg.DATALOADER.NUM_WORKERS = 0


def schedule(cfg, train: str, test: str | None, *, iterations: int, lr: float, batch: int, seed: int,
             output_dir: str | Path) -> None:
    """The solver: constant lr after a warm-up, clipped gradients, no checkpoints but the final one; with
    `test`, detectron2's loop evaluates on it after the last step (`trainer`'s evaluator)."""
    cfg.DATASETS.TRAIN, cfg.DATASETS.TEST = (train,), ((test,) if test else ())
    s = cfg.SOLVER
    s.IMS_PER_BATCH, s.BASE_LR, s.MAX_ITER, s.STEPS = batch, lr, iterations, ()
    s.WARMUP_ITERS = min(50, iterations)
    s.CLIP_GRADIENTS.ENABLED, s.CLIP_GRADIENTS.CLIP_VALUE = True, 1.0
    s.CHECKPOINT_PERIOD = 10**9
    cfg.TEST.EVAL_PERIOD = 0
    cfg.SEED = seed
    cfg.OUTPUT_DIR = str(output_dir)


def evaluator(dataset_name: str, cfg):
    """Mesh R-CNN's Pix3DEvaluator, whose closing table lists only the categories with test things: its own
    looks up the AP of every category of the file (all 34), computed only for those present, and raises
    KeyError ('box_ap@0.5 - Children Cabinet') at the end of any training on a split without some class."""
    from meshrcnn.evaluation import Pix3DEvaluator, pix3d_evaluation

    class PresentCategories(Pix3DEvaluator):
        def _eval_predictions(self):
            table = pix3d_evaluation.vis_utils.print_instances_class_histogram

            def present(counts, names, results):
                kept = [i for i, n in enumerate(counts) if n > 0]
                table([counts[i] for i in kept], [names[i] for i in kept], results)

            pix3d_evaluation.vis_utils.print_instances_class_histogram = present  # its module's name for it
            try:
                super()._eval_predictions()
            finally:
                pix3d_evaluation.vis_utils.print_instances_class_histogram = table

    return PresentCategories(dataset_name, cfg, False)


def trainer(cfg):
    """Mesh R-CNN's trainer (tools/train_net.py's: DefaultTrainer, its mapper, Pix3DEvaluator, here one that
    skips categories without test things) with our mapper."""
    from detectron2.data import build_detection_test_loader, build_detection_train_loader
    from detectron2.engine import DefaultTrainer

    class Trainer(DefaultTrainer):
        @classmethod
        def build_train_loader(cls, cfg):
            return build_detection_train_loader(cfg, mapper=mapper(cfg, True, cfg.DATASETS.TRAIN))

        @classmethod
        def build_test_loader(cls, cfg, dataset_name):
            return build_detection_test_loader(cfg, dataset_name, mapper=mapper(cfg, False, (dataset_name,)))

        @classmethod
        def build_evaluator(cls, cfg, dataset_name):
            return evaluator(dataset_name, cfg)

    return Trainer(cfg)


def mapper(cfg, is_train: bool, dataset_names):
    import torch
    from meshrcnn.data import MeshRCNNMapper

    class Mapper(MeshRCNNMapper):
        def __call__(self, dataset_dict):
            flags = [(a["usable"], a["ann_id"]) for a in dataset_dict.get("annotations", [])]
            out = super().__call__(dataset_dict)
            if "instances" in out:
                inst = out["instances"]
                if len(inst) != len(flags):
                    raise RuntimeError(f"{dataset_dict['file_name']}: {len(flags)} things, {len(inst)} instances")
                inst.gt_usable = torch.tensor([u for u, _ in flags], dtype=torch.bool)
                inst.gt_ann_ids = torch.tensor([i for _, i in flags], dtype=torch.int64)
            return out

    return Mapper(cfg, is_train, dataset_names=dataset_names)


def _register_heads() -> None:
    from detectron2.modeling import ROI_HEADS_REGISTRY

    if ROI_HEADS in ROI_HEADS_REGISTRY:
        return
    from detectron2.modeling.roi_heads.roi_heads import select_foreground_proposals
    from meshrcnn.modeling.roi_heads.roi_heads import MeshRCNNROIHeads

    class FrontMeshRCNNROIHeads(MeshRCNNROIHeads):
        """`seen` counts, per training step, the annotation ids of the targets (2D heads) and of the
        things behind the proposals the shape losses used."""

        seen: dict[str, set[int]]

        def forward(self, images, features, proposals, targets=None):
            if self.training:
                self.seen = {"targets": {int(i) for t in targets for i in t.gt_ann_ids},
                             "usable_targets": {int(i) for t in targets for i in t.gt_ann_ids[t.gt_usable]}}
            return super().forward(images, features, proposals, targets)

        def _usable(self, proposals):
            fg, _ = select_foreground_proposals(proposals, self.num_classes)
            kept = [_select(p, p.gt_usable) for p in fg]
            self.seen["foreground"] = {int(i) for p in fg for i in p.gt_ann_ids}
            self.seen["shape"] = {int(i) for p in kept for i in p.gt_ann_ids}
            return kept

        def _forward_z(self, features, instances):
            if self.training:
                instances = self._usable(instances)
            return super()._forward_z(features, instances)

        def _forward_shape(self, features, instances):
            if not self.training:
                return super()._forward_shape(features, instances)
            instances = [_padded(p) for p in self._usable(instances)]
            if sum(len(p) for p in instances) == 0:  # no usable thing in the batch: zero shape losses
                zero = sum(p.sum() for p in self.parameters()) * 0.0
                return {k: zero for k in ("loss_voxel", "loss_chamfer", "loss_normals", "loss_edge")}
            return super()._forward_shape(features, instances)

    ROI_HEADS_REGISTRY.register(FrontMeshRCNNROIHeads)


MESH_SCORE = 0.3  # predict's default: a mesh per detection with at least this score


def predict(cfg, model, dataset: str, folder: str | Path, mesh_score: float = MESH_SCORE) -> list[dict]:
    """Run a trained model on a registered split and return `front-render evaluate` detections; the
    predicted meshes of detections scoring at least `mesh_score` are written as camera-frame OBJs under
    `folder` (object_to_camera = identity; ~200 kB each, where 100 detections per image made 397 MB for 19
    images). A detection without a mesh still counts for box and mask AP, and as a miss for mesh AP.
    Depth is placed at z-centre 1 m: Mesh R-CNN does not predict it, and evaluate puts it at the truth's."""
    import numpy as np
    import torch
    from detectron2.data import build_detection_test_loader
    from meshrcnn.evaluation.pix3d_evaluation import transform_meshes_to_camera_coord_system
    from pytorch3d.structures import Meshes

    from ..core import masks
    from ..core.atomic import atomic_path
    from ..export.consumer_exports import CV_TO_P3D, one_pixel

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    things = categories.THING_IDS
    out: list[dict] = []
    model.eval()
    with torch.no_grad():
        for batch in build_detection_test_loader(cfg, dataset, mapper=mapper(cfg, False, (dataset,))):
            (inp,) = batch
            inst = model(batch)[0]["instances"].to("cpu")
            if not len(inst):
                continue
            h, w = inst.image_size
            f = float(inp["focal"])
            boxes = inst.pred_boxes.tensor
            pdz = inst.pred_dz[:, 0] * (boxes[:, 3] - boxes[:, 1])
            zr = torch.stack([1 - pdz / (2 * f), 1 + pdz / (2 * f)], dim=1)
            K = torch.tensor([[f, w / 2, h / 2]]).expand(len(inst), 3)
            cams = None
            if inst.has("pred_meshes"):
                unit = Meshes(verts=[v for v, _ in inst.pred_meshes], faces=[t for _, t in inst.pred_meshes])
                cams = transform_meshes_to_camera_coord_system(unit, boxes, zr, K, (h, w))
            to_cv = np.linalg.inv(one_pixel(f) @ CV_TO_P3D)
            for k in range(len(inst)):
                x1, y1, x2, y2 = (float(c) for c in boxes[k])
                det = {"image_id": inp["image_id"], "category_id": things[int(inst.pred_classes[k])],
                       "score": float(inst.scores[k]), "bbox": [x1, y1, x2 - x1, y2 - y1],
                       "segmentation": masks.encode(inst.pred_masks[k].numpy())}
                if cams is not None and det["score"] >= mesh_score:
                    v, t = cams.get_mesh_verts_faces(k)
                    obj = folder / f"{inp['image_id']}_{k}.obj"
                    with atomic_path(obj) as tmp, open(tmp, "w") as fh:
                        fh.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v.numpy() @ to_cv.T)
                        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in t.numpy())
                    det |= {"object_to_camera": np.eye(4).tolist(), "model": str(obj.resolve())}
                out.append(det)
    return out


def _select(p, keep):
    """p[keep], also when nothing is kept (Mesh R-CNN's shape lists cannot be empty: left out then,
    as its losses skip images without proposals)."""
    from detectron2.structures import Instances
    from meshrcnn.structures import MeshInstances, VoxelInstances

    idx = keep.nonzero().flatten().tolist()
    out = Instances(p.image_size)
    for k, v in p.get_fields().items():
        if isinstance(v, (VoxelInstances, MeshInstances)):
            if idx:
                out.set(k, type(v)([v.data[i] for i in idx]))
        else:
            out.set(k, v[keep])
    return out

def _padded(p):
    """Ground-truth voxels and meshes of one image's proposals at one size (Mesh R-CNN stacks them):
    a repeated first point, an unreferenced copy of the first vertex — no target changes."""
    import torch
    from meshrcnn.structures import MeshInstances, VoxelInstances

    if len(p) == 0:
        return p
    n = max(len(v) for v in p.gt_voxels)
    p.gt_voxels = VoxelInstances([torch.cat([v, v[:1].expand(n - len(v), 3)]) for v in p.gt_voxels])
    n = max(len(v) for v, _ in p.gt_meshes)
    p.gt_meshes = MeshInstances([(torch.cat([v, v[:1].expand(n - len(v), 3)]), f) for v, f in p.gt_meshes])
    return p
