"""Exposure of the camera-mounted point light: mean brightness and clipped fraction per image over the
sample houses' official views, for a few light energies. Picks RenderConfig.light_energy.

    .venv/bin/python bench/exposure.py --data data/sample [--energies 40,80,160] [--resolution 160x120]
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
from pathlib import Path

import numpy as np

from front_render.config import RenderConfig, parse_resolution
from front_render.exrio import read_passes
from front_render.image_files import beauty_to_srgb
from front_render.paths import Layout
from front_render.render import Execution, render_houses
from front_render.textures import TextureLibrary


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/sample"))
    ap.add_argument("--energies", default="40,80,160")
    ap.add_argument("--ambient", type=float, default=RenderConfig.ambient)
    ap.add_argument("--resolution", default="160x120")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--out", type=Path, default=Path("bench/results/exposure.json"))
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    w, h = parse_resolution(a.resolution)
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="fr-exposure-"))
    try:
        for e in (float(x) for x in a.energies.split(",")):
            cfg = RenderConfig(width=w, height=h, samples=a.samples, light_energy=e, ambient=a.ambient)
            out = tmp / f"e{e}"
            res = render_houses(a.data / "3D-FRONT", a.data / "3D-FUTURE-model", out, cfg,
                                cameras=a.data / "camera_data.json", execution=Execution(progress=False), texture_lib=TextureLibrary())
            per_image = []
            for r in res:
                raw = Layout(out).raw(r.house)
                for v in json.loads(raw.meta.read_text())["views"]:
                    rgb = beauty_to_srgb(read_passes(raw.beauty(v["index"]))["Combined"])
                    per_image.append({"image": f"{r.house}_{v['index']}", "mean": round(float(rgb.mean()), 1),
                                      "clipped": round(float((rgb.max(-1) >= 254).mean()), 4),
                                      "dark": round(float((rgb.max(-1) <= 10).mean()), 4)})
            means = [p["mean"] for p in per_image]
            rows.append({"light_energy": e, "ambient": a.ambient, "mean_brightness": round(float(np.mean(means)), 1),
                         "min_mean": min(means), "max_mean": max(means),
                         "max_clipped": max(p["clipped"] for p in per_image),
                         "mean_clipped": round(float(np.mean([p["clipped"] for p in per_image])), 4),
                         "max_dark": max(p["dark"] for p in per_image), "images": per_image})
            print(json.dumps({k: v for k, v in rows[-1].items() if k != "images"}), flush=True)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(rows, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
