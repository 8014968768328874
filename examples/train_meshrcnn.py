"""Train Mesh R-CNN with the seed's partial loss on a built dataset, then score it with the seed's metrics.

    front-render export --format meshrcnn out/dataset          # amodal boxes and masks (the default)
    python examples/train_meshrcnn.py out/dataset --iterations 300 --predictions mr.json
    front-render evaluate out/dataset mr.json --against amodal

Needs detectron2, pytorch3d and Mesh R-CNN built from source (README, "Training Mesh R-CNN"). From
scratch on the CPU: no pretrained weights are downloaded. Every visible thing trains the box, class and
mask heads; only things usable for shape train the z, voxel and mesh heads (front_render.meshrcnn_adapter).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from front_render.train import meshrcnn_adapter

log = logging.getLogger("train_meshrcnn")


def train(root: Path, iterations: int, output: Path, lr: float = 0.005):
    """The trained trainer (its `.model`), after `iterations` steps on the train split."""
    meshrcnn_adapter.register(root)
    im = json.loads((root / "annotations" / "meshrcnn_train_all.json").read_text())["images"][0]
    cfg = meshrcnn_adapter.config("front3d_meshrcnn_train", size=(im["width"], im["height"]),
                                  iterations=iterations, output_dir=output, lr=lr)
    trainer = meshrcnn_adapter.trainer(cfg)
    trainer.train()
    return cfg, trainer


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("root", type=Path)
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--lr", type=float, default=0.005)
    ap.add_argument("--output", type=Path, default=Path("output/meshrcnn"))
    ap.add_argument("--predictions", type=Path, help="write the test split's detections here (for evaluate)")
    a = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if reason := meshrcnn_adapter.available():
        raise SystemExit(reason)
    cfg, trainer = train(a.root, a.iterations, a.output, a.lr)
    if a.predictions:
        meshes = a.predictions.parent / f"{a.predictions.stem}_meshes"  # beside it: evaluate reads meshes there
        preds = meshrcnn_adapter.predict(cfg, trainer.model, "front3d_meshrcnn_test", meshes)
        a.predictions.write_text(json.dumps(preds))
        log.info("%d detections of the test split in %s", len(preds), a.predictions)


if __name__ == "__main__":
    main()
