"""What natural light costs per house: seconds per view of every official view of each house with the
natural light's defaults against the camera light's defaults, same views, same run.

    .venv/bin/python bench/natural_cost.py --data data/bench [--resolution 320x240]

The rule (issue 21): natural light at most 1.5x the camera light's time per view, on every house.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
from pathlib import Path

import bench_data

from front_render.core.config import RenderConfig, parse_resolution
from front_render.core.paths import Layout


def per_house(data: Path, out: Path, cfg: RenderConfig) -> dict[str, dict]:
    rows = {}
    for r in bench_data.render(data, out, cfg):
        meta = json.loads(Layout(out).raw(r.house).meta.read_text())
        t, n = meta["timing_s"], len(meta["views"])
        rows[r.house] = {"views": n, "beauty_s_per_view": round(t["beauty"] / n, 3),
                         "house_s_per_view": round((t["build"] + t["beauty"] + t["id_pass"]) / n, 3)}
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/bench"))
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--out", type=Path, default=Path("bench/results/natural_cost.json"))
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    w, h = parse_resolution(a.resolution)
    tmp = Path(tempfile.mkdtemp(prefix="fr-natural-cost-"))
    try:
        modes = {m: per_house(a.data, tmp / m, RenderConfig(width=w, height=h, lighting=m)) for m in ("camera", "natural")}
        houses = [{"house": k, "camera": modes["camera"][k], "natural": modes["natural"][k],
                   "beauty_ratio": round(modes["natural"][k]["beauty_s_per_view"] / modes["camera"][k]["beauty_s_per_view"], 3),
                   "house_ratio": round(modes["natural"][k]["house_s_per_view"] / modes["camera"][k]["house_s_per_view"], 3)}
                  for k in sorted(modes["camera"])]
        result = {"command": f"python bench/natural_cost.py --data {a.data} --resolution {a.resolution}",
                  "natural_samples": RenderConfig(lighting="natural").samples, "camera_samples": RenderConfig().samples,
                  "worst_beauty_ratio": max(x["beauty_ratio"] for x in houses),
                  "worst_house_ratio": max(x["house_ratio"] for x in houses), "houses": houses}
        for x in houses:
            print(json.dumps(x), flush=True)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1))
        print(f"worst ratio: beauty {result['worst_beauty_ratio']}, whole house {result['worst_house_ratio']}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
