"""Quality for time: PSNR of the denoised beauty render against a high-sample reference, and seconds
per view, over sample counts and adaptive thresholds. Picks the default (RenderConfig.samples).

    .venv/bin/python bench/quality.py --data data/sample [--resolution 320x240] [--views 3]
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from front_render.config import RenderConfig, parse_resolution
from front_render.exrio import read_passes
from front_render.image_files import beauty_to_srgb
from front_render.paths import Dataset
from front_render.render import render_houses
from front_render.textures import TextureLibrary

SETTINGS = [  # (samples, adaptive threshold, denoise, max / diffuse bounces)
    (8, 0.0, True, 4, 3), (16, 0.0, True, 4, 3), (32, 0.02, True, 4, 3), (64, 0.02, True, 4, 3),
    (128, 0.01, True, 4, 3), (64, 0.02, False, 4, 3), (16, 0.0, True, 8, 6), (32, 0.02, True, 8, 6),
]
REFERENCE = dict(samples=1024, adaptive_threshold=0.0, denoise=True, max_bounces=12, diffuse_bounces=8)


def render_set(data: Path, out: Path, views: dict, cfg: RenderConfig) -> tuple[dict, float]:
    res = render_houses(data / "3D-FRONT", data / "3D-FUTURE-model", out, cfg, houses=sorted(views),
                        cameras=data / "camera_data.json", progress=False, texture_lib=TextureLibrary())
    imgs, secs, n = {}, 0.0, 0
    for r in res:
        assert r.status == "ok", r
        raw = Dataset(out).raw(r.house)
        meta = json.loads(raw.meta.read_text())
        secs += meta["timing_s"]["beauty"]
        for v in meta["views"]:
            imgs[(r.house, v["index"])] = beauty_to_srgb(read_passes(raw.beauty(v["index"]))["Combined"])
            n += 1
    return imgs, secs / max(n, 1)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / max(mse, 1e-12)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/sample"))
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--views", type=int, default=1, help="views per house")
    ap.add_argument("--out", type=Path, default=Path("bench/results/quality.json"))
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    w, h = parse_resolution(a.resolution)
    houses = sorted(p.stem for p in (a.data / "3D-FRONT").glob("*.json"))
    views = {hh: a.views for hh in houses}
    tmp = Path(tempfile.mkdtemp(prefix="fr-quality-"))
    try:
        base = dict(width=w, height=h, views_per_house=a.views)
        ref, ref_s = render_set(a.data, tmp / "ref", views, RenderConfig(**base, **REFERENCE))
        rows = []
        strips = [np.concatenate([ref[k] for k in sorted(ref)], axis=1)]
        for spp, thr, den, mb, db in SETTINGS:
            imgs, s = render_set(a.data, tmp / f"s{spp}_{thr}_{den}_{mb}", views,
                                 RenderConfig(**base, samples=spp, adaptive_threshold=thr, denoise=den,
                                              max_bounces=mb, diffuse_bounces=db))
            p = [psnr(imgs[k], ref[k]) for k in ref]
            rows.append({"samples": spp, "adaptive_threshold": thr, "denoise": den, "max_bounces": mb,
                         "diffuse_bounces": db, "s_per_view": round(s, 2),
                         "psnr_mean": round(float(np.mean(p)), 2), "psnr_min": round(float(np.min(p)), 2)})
            strips.append(np.concatenate([imgs[k] for k in sorted(ref)], axis=1))
            print(json.dumps(rows[-1]), flush=True)
        # one row per setting (first row: the reference), to look at blotches and fireflies
        Image.fromarray(np.concatenate(strips, axis=0)).save(a.out.with_suffix(".jpg"))
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"resolution": a.resolution, "reference": REFERENCE | {"s_per_view": ref_s},
                                     "views": len(ref), "rows": rows,
                                     "image": str(a.out.with_suffix(".jpg"))}, indent=1))
        print(f"reference: {ref_s:.1f} s/view; wrote {a.out}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
