"""Registering a built dataset with detectron2 (Mesh R-CNN, panoptic-separated) in one call.

detectron2 and Mesh R-CNN are imported only when a register function is called: reading and
exporting a dataset never needs them. Mesh R-CNN's own `register_pix3d` hard-codes Pix3D's 9
classes, so these register our 34 with the id maps their code expects.
"""

from __future__ import annotations

from pathlib import Path

from ..core import categories
from ..core.paths import SPLITS, Layout


def thing_metadata() -> dict:
    things = [c for c in categories.CATEGORIES if c.isthing]
    return {"thing_classes": [c.name for c in things], "thing_colors": [list(c.color) for c in things],
            "thing_dataset_id_to_contiguous_id": {c.id: k for k, c in enumerate(things)}}


def panoptic_separated_metadata(classes: str = "seed") -> dict:
    """detectron2's separated format: semantic class 0 is "things", stuff classes follow in the order of
    the values our panoptic_stuff PNGs hold (1..3, 4..5 with --classes extended; 255 = ignore)."""
    stuff = [categories.BY_ID[c] for c in categories.stuff_ids(classes)]
    return thing_metadata() | {
        "stuff_classes": ["things"] + [c.name for c in stuff],
        "stuff_colors": [[82, 18, 128]] + [list(c.color) for c in stuff],
        "stuff_dataset_id_to_contiguous_id": {c.id: categories.stuff_index(c.id) for c in stuff},
    }


def register_meshrcnn(root: str | Path, prefix: str = "front3d_meshrcnn") -> list[str]:
    """`<prefix>_train` (shape-usable things) and `<prefix>_test` (the one-annotation-per-image file
    Pix3DEvaluator needs). Run `front-render export --format meshrcnn` first."""
    from detectron2.data import DatasetCatalog, MetadataCatalog
    from meshrcnn.data.datasets.pix3d import load_pix3d_json

    root = Path(root).resolve()
    ds, names = Layout(root), []
    for split in SPLITS:
        kind = "train" if split == "train" else "eval1"
        json_file = ds.meshrcnn(split, kind)
        if not json_file.is_file():
            raise FileNotFoundError(f"{json_file}: run `front-render export --format meshrcnn {root}` first")
        name = f"{prefix}_{split}"
        DatasetCatalog.register(name, lambda j=json_file, n=name: load_pix3d_json(str(j), str(root), n))
        MetadataCatalog.get(name).set(json_file=str(json_file), image_root=str(root), evaluator_type="pix3d",
                                      **thing_metadata())
        names.append(name)
    return names


def register_panoptic_separated(root: str | Path, prefix: str = "front3d_panoptic",
                                ds: Layout | None = None) -> list[str]:
    """`<prefix>_<split>_separated` for Panoptic FPN (set INPUT.MASK_FORMAT=bitmask: masks are RLE); `ds`, a
    pinned Layout of `root`, names the version to read. A name registered before is replaced."""
    from detectron2.data import DatasetCatalog, MetadataCatalog
    from detectron2.data.datasets import register_coco_panoptic_separated

    ds = ds or Layout(Path(root).resolve())
    ds.require()
    names = []
    for split in SPLITS:
        for name in (f"{prefix}_{split}_separated", f"{prefix}_{split}_stuffonly"):
            if name in DatasetCatalog.list():
                DatasetCatalog.remove(name)
                MetadataCatalog.remove(name)
        register_coco_panoptic_separated(
            f"{prefix}_{split}", panoptic_separated_metadata(ds.built_with("classes", "seed")),
            str(ds.folder("images", split)), str(ds.folder("panoptic", split)), str(ds.annotations("panoptic", split)),
            str(ds.folder("panoptic_stuff", split)), str(ds.annotations("instances", split)))
        names.append(f"{prefix}_{split}_separated")
    return names
