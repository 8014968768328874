"""Seconds per sample of the torch view, per field and for common field sets, on a built dataset.

    python bench/loader_cost.py OUT [--split train] [--samples 20]
Writes bench/results/loader_cost.json. Each number is the mean over the split's first N images of a
`__getitem__` that decodes only that field (plus the always-present ids, K and pose).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from front_render.consume.dataset import FIELDS, FrontPanoptic3D  # noqa: E402

SETS = {"nothing (ids, K, pose)": (), "image + instances (Mask R-CNN)": ("image", "instances"),
        "image + instances + amodal": ("image", "instances", "amodal"), "everything": FIELDS}


def seconds_per_sample(out: Path, split: str, fields: tuple[str, ...], n: int) -> float:
    view = FrontPanoptic3D(out, split, fields=fields).torch()
    n = min(n, len(view))
    view[0]  # warm the file cache: measure decoding, not the first read from disk
    t = time.perf_counter()
    for i in range(n):
        view[i]
    return (time.perf_counter() - t) / n


def run() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--split", default="train")
    ap.add_argument("--samples", type=int, default=20)
    a = ap.parse_args()
    rows = {name: seconds_per_sample(a.out, a.split, fields, a.samples) for name, fields in SETS.items()}
    rows |= {f"{f} alone": seconds_per_sample(a.out, a.split, (f,), a.samples) for f in FIELDS}
    for name, s in rows.items():
        print(f"{name:<34} {s * 1000:7.1f} ms/sample")
    (REPO / "bench" / "results" / "loader_cost.json").write_text(json.dumps(
        {"command": "python " + " ".join(sys.argv), "s_per_sample": {k: round(v, 5) for k, v in rows.items()}},
        indent=1) + "\n")


if __name__ == "__main__":
    run()
