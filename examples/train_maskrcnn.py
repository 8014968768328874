"""Train torchvision's Mask R-CNN on a built dataset for a few iterations (CPU is enough to see it learn).

    pip install -e ".[train]"          # torch 2.14.1 + torchvision 0.29.1
    python examples/train_maskrcnn.py out/dataset --iterations 20 --predictions preds.json
    front-render evaluate out/dataset preds.json   # AP box / mask at 0.5 (Mesh R-CNN's protocol) and COCO's

The torch view decodes only what Mask R-CNN needs (image and instances). Slivers a build marked
iscrowd 1 (--min-visible-px / --min-visible-fraction) are left out of the targets, as detectron2 does.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import torch
import torchvision

from front_render.core.categories import THING_IDS
from front_render.dataset import FrontPanoptic3D

log = logging.getLogger("train_maskrcnn")


def targets(sample: dict) -> dict:
    """torchvision's target dict from a torch-view sample: things not ignored, with a box of positive size."""
    keep = ~sample["iscrowd"]
    boxes = sample["boxes"][keep]
    keep_box = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
    return {"boxes": boxes[keep_box], "labels": sample["labels"][keep][keep_box],
            "masks": sample["masks"][keep][keep_box].to(torch.uint8)}


def model_for(height: int, width: int):
    """Mask R-CNN R50-FPN from scratch (no downloads), sized for the dataset's images."""
    return torchvision.models.detection.maskrcnn_resnet50_fpn(
        weights=None, weights_backbone=None, num_classes=max(THING_IDS) + 1, min_size=min(height, width),
        max_size=max(height, width))


def train(root: Path, iterations: int = 20, lr: float = 0.005, batch: int = 2, images: int | None = None,
          seed: int = 0) -> dict:
    """SGD on the train split (or its first `images` images), `batch` images a step. Returns the loss of
    each step and the loss over those images before and after training (no gradient)."""
    torch.manual_seed(seed)
    view = FrontPanoptic3D(root, "train", fields=("image", "instances")).torch()
    samples = [view[i] for i in range(min(images or len(view), len(view)))]
    model = model_for(*samples[0]["image"].shape[1:])
    model.train()
    opt = torch.optim.SGD(model.parameters(), lr=lr, momentum=0.9, weight_decay=1e-4)

    def loss_of(group: list[dict]):
        return sum(model([s["image"] for s in group], [targets(s) for s in group]).values())

    with torch.no_grad():
        before = float(loss_of(samples))
    losses = []
    for it in range(iterations):
        loss = loss_of([samples[(it * batch + k) % len(samples)] for k in range(batch)])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        log.info("iteration %d: loss %.3f", it, losses[-1])
    with torch.no_grad():
        after = float(loss_of(samples))
    return {"steps": losses, "before": before, "after": after, "model": model}


def predict(model, root: Path, split: str = "test", min_score: float = 0.05) -> list[dict]:
    """`front-render evaluate` detections of every image of a split (2D only: no mesh, mesh AP is 0)."""
    from front_render.core import masks

    view = FrontPanoptic3D(root, split, fields=("image",)).torch()
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(len(view)):
            s = view[i]
            pred = model([s["image"]])[0]
            for box, label, score, mask in zip(pred["boxes"], pred["labels"], pred["scores"], pred["masks"],
                                               strict=True):
                if float(score) < min_score or int(label) not in THING_IDS:
                    continue
                x1, y1, x2, y2 = (float(c) for c in box)
                out.append({"image_id": s["image_id"], "category_id": int(label), "score": float(score),
                            "bbox": [x1, y1, x2 - x1, y2 - y1], "segmentation": masks.encode(mask[0].numpy() > 0.5)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("root", type=Path)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--lr", type=float, default=0.005)
    ap.add_argument("--images", type=int, help="train on the first N images only (default: all)")
    ap.add_argument("--predictions", type=Path, help="write the test split's detections here (for evaluate)")
    a = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    res = train(a.root, a.iterations, a.lr, images=a.images)
    log.info("loss over the training images: %.3f before, %.3f after", res["before"], res["after"])
    if a.predictions:
        preds = predict(res["model"], a.root)
        a.predictions.write_text(json.dumps(preds))
        log.info("%d detections of the test split in %s", len(preds), a.predictions)


if __name__ == "__main__":
    main()
