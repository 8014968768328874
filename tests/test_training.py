"""A training library learns from the dataset: torchvision's Mask R-CNN, from scratch on the CPU, 20
iterations of examples/train_maskrcnn.py (two images a step, four images) on the tiny sample build, with
real torch and torchvision: the loss over those images falls by more than half."""

import importlib.util
from pathlib import Path

from front_render.consume.dataset import FrontPanoptic3D
from front_render.core.categories import THING_IDS

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "train_maskrcnn.py"


def _example():
    spec = importlib.util.spec_from_file_location("train_maskrcnn", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_training_target_is_well_formed(built_dataset):
    ex = _example()
    view = FrontPanoptic3D(built_dataset.root, "train", fields=("image", "instances")).torch()
    for i in range(len(view)):
        s = view[i]
        t = ex.targets(s)
        _, h, w = s["image"].shape
        n = len(t["boxes"])
        assert t["labels"].shape == (n,) and t["masks"].shape == (n, h, w)
        assert all(int(c) in THING_IDS for c in t["labels"])
        assert bool((t["boxes"][:, 2:] > t["boxes"][:, :2]).all())
        for box, m in zip(t["boxes"], t["masks"], strict=True):
            ys, xs = m.nonzero(as_tuple=True)
            assert len(xs) > 0  # every target mask shows its thing, inside its box
            assert box[0] <= xs.min() and xs.max() < box[2] and box[1] <= ys.min() and ys.max() < box[3]


def test_mask_rcnn_loss_falls_in_twenty_iterations(built_dataset):
    res = _example().train(built_dataset.root, iterations=20, images=4)
    assert all(loss == loss and loss < 1e4 for loss in res["steps"])  # finite
    assert res["after"] < 0.5 * res["before"], res  # measured: 7.25 -> 1.64
