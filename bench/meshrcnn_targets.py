"""Where Mesh R-CNN's own ROI target code puts our things (front_render.train.meshrcnn_targets), on a build
exported with `front-render export --format meshrcnn OUT`; needs the Mesh R-CNN stack.

    python bench/meshrcnn_targets.py OUT [--split train] [--json bench/results/meshrcnn_targets.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from front_render.train.meshrcnn_targets import target_ious


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--split", default="train")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    t = time.monotonic()
    r = target_ious(a.out, a.split)
    seconds = time.monotonic() - t
    res = {k: {"mean": round(float(np.mean(v)), 4), "min": round(float(np.min(v)), 4), "things": len(v)}
           for k, v in r.items()}
    res["seconds_per_thing"] = round(seconds / max(1, len(r["mesh"])), 3)  # reported, never asserted
    text = json.dumps(res, indent=1)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
