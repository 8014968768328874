"""Camera-light exposure: mean brightness and clipped pixels of every view, with the seed's fixed tone
curve and with per-view exposure (`--exposure auto`), from one render (exposure is post's job).

    .venv/bin/python bench/exposure.py --data data/bench [--resolution 320x240] [--samples 16]

Clipped: a pixel whose brightest channel is 255 in the dataset's JPEG (quality 95, as post saves it).
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import shutil
import tempfile
from pathlib import Path

import bench_data
import numpy as np
from PIL import Image

from front_render.core.config import EXPOSURES, RenderConfig, parse_resolution
from front_render.core.exrio import read_passes
from front_render.core.image_files import dataset_srgb
from front_render.core.paths import Layout

BAND = (90.0, 130.0)  # mean sRGB brightness a view should have; natural light's views: 103-113


def _jpeg(rgb: np.ndarray) -> np.ndarray:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, "JPEG", quality=95)
    return np.asarray(Image.open(buf))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/bench"))
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--out", type=Path, default=Path("bench/results/exposure.json"))
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    w, h = parse_resolution(a.resolution)
    tmp = Path(tempfile.mkdtemp(prefix="fr-exposure-"))
    try:
        cfg = RenderConfig(width=w, height=h, samples=a.samples)
        res = bench_data.render(a.data, tmp, cfg)
        per_mode: dict[str, list] = {m: [] for m in EXPOSURES}
        for r in res:
            raw = Layout(tmp).raw(r.house)
            for v in json.loads(raw.meta.read_text())["views"]:
                combined = read_passes(raw.beauty(v["index"]))["Combined"]
                for mode in EXPOSURES:
                    j = _jpeg(dataset_srgb(combined, mode)[0])
                    per_mode[mode].append({"image": f"{r.house}_{v['index']}", "mean": round(float(j.mean()), 1),
                                           "clipped": round(float((j.max(-1) == 255).mean()), 5)})
        summary = {"resolution": a.resolution, "samples": a.samples, "band": BAND}
        for mode, rows in per_mode.items():
            means = [p["mean"] for p in rows]
            summary[mode] = {"views": len(rows), "min_mean": min(means), "max_mean": max(means),
                             "in_band": round(float(np.mean([BAND[0] <= m <= BAND[1] for m in means])), 4),
                             "max_clipped": max(p["clipped"] for p in rows), "images": rows}
            print(mode, json.dumps({k: v for k, v in summary[mode].items() if k != "images"}), flush=True)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(summary, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
