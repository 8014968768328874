"""How many pixels real-style layered layout meshes make validate's layout_vs_depth rule see.

Renders tests/scenes.seam_house (a CustomizedCeiling under the ceiling and a feature wall in front of a
wall, both tiles with cracks and T-junctions) from many random views, per crack width, and counts per
view the pixels where layout depth lies more than 1 cm in front of the modal depth, and whether any two
touch. checks.SEAM_FRACTION is set from these numbers. Writes bench/results/seams.json.
    python bench/seams.py [--views 200] [--resolution 320x240] [--gaps 2e-5,2e-4,2e-3]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from front_render.cli import main  # noqa: E402
from front_render.consume.checks import seams_only  # noqa: E402
from front_render.core.exrio import read_depth  # noqa: E402
from tests import scenes  # noqa: E402


def measure(root: Path, views: int, resolution: str, gap: float) -> dict:
    front, future, cams = scenes.seam_house(root / "in", n_views=views, gap=gap)
    out = root / "out"
    rc = main(["build", "--front", str(front), "--future", str(future), "--cameras", str(cams), "--out", str(out),
               "--resolution", resolution, "--samples", "1", "--no-denoise", "--keep-empty"])
    counts, isolated = [], True
    for p in sorted((out / "depth").rglob("*.exr")):
        d, lay = read_depth(p), read_depth(out / "layout_depth" / p.parent.name / p.name)
        both = (d > 0) & (lay > 0)
        bad = both & (lay < d - 0.01)
        counts.append(int(bad.sum()))
        isolated &= seams_only(bad, 10**12)  # adjacency only: no count bound
    return {"gap_m": gap, "build_rc": rc, "views": len(counts), "max_per_view": max(counts),
            "mean_per_view": round(float(np.mean(counts)), 4), "views_with_any": sum(c > 0 for c in counts),
            "never_adjacent": bool(isolated), "pixels_per_view": int(d.size)}


def run() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=200)
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--gaps", default="2e-5,2e-4,2e-3")
    a = ap.parse_args()
    rows = []
    for gap in map(float, a.gaps.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            rows.append(measure(Path(tmp), a.views, a.resolution, gap))
            print(json.dumps(rows[-1]))
    res = REPO / "bench" / "results" / "seams.json"
    res.write_text(json.dumps({"command": "python " + " ".join(sys.argv), "resolution": a.resolution,
                               "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    run()
