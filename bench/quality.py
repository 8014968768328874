"""Quality for time on real-sized textured rooms: PSNR of the beauty render against an undenoised
high-sample reference, and seconds per view, over samples, bounces, light tree, path guiding, the
denoiser's prefilter and quality, adaptive sampling and (natural light) window portals. The default
(RenderConfig) is the fastest setting with >= 38 dB mean and >= 35 dB on the worst view; every row
also gives its time per view over the camera light's default on the same views.

    make quality                     # dense sample houses (make bench makes them), 320x240, 1 view each
    make quality ARGS="--lighting natural"   # picks config.NATURAL_SAMPLES (320x240, like the camera study)
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
from pathlib import Path

import bench_data
import numpy as np
from PIL import Image

from front_render.core.config import LIGHTING, RenderConfig, parse_resolution
from front_render.core.exrio import read_passes
from front_render.core.image_files import dataset_srgb
from front_render.core.paths import Layout

# label -> the settings that differ from RenderConfig's defaults
SETTINGS = {  # every row names its samples: the default moved from 16 to 12 spp after this study
    "8 spp": {"samples": 8},
    "16 spp": {"samples": 16},
    "32 spp": {"samples": 32},
    "16 spp, 4/3 bounces": {"samples": 16, "max_bounces": 4, "diffuse_bounces": 3},
    "16 spp, 12/8 bounces": {"samples": 16, "max_bounces": 12, "diffuse_bounces": 8},
    "16 spp, no light tree": {"samples": 16, "light_tree": False},
    "16 spp, path guiding": {"samples": 16, "path_guiding": True},
    "16 spp, prefilter fast": {"samples": 16, "denoise_prefilter": "FAST"},
    "16 spp, prefilter none": {"samples": 16, "denoise_prefilter": "NONE"},
    "16 spp, denoiser balanced": {"samples": 16, "denoise_quality": "BALANCED"},
    "32 spp, adaptive 0.02": {"samples": 32, "adaptive_threshold": 0.02},
    "12 spp": {"samples": 12},
    "64 spp, no denoiser": {"samples": 64, "denoise": False},
}
# natural/mixed lighting: lamps, sky and sun through openings converge slower than a camera light, and
# Cycles' light tree over the lamps' many emitting triangles costs more than it saves (first study:
# 32 spp 3.24 s/view with it, 2.15 s without, and 0.35 dB better). Second study: rows with a portal in
# every window (RenderConfig.portals), which guides paths to the sky through it.
SETTINGS_NATURAL = {f"{n} spp": {"samples": n} for n in (12, 16, 20, 24, 32)} | {
    f"{n} spp, portals": {"samples": n, "portals": True} for n in (16, 24)}
REFERENCE = {"samples": 1024, "denoise": False, "max_bounces": 12, "diffuse_bounces": 8}
# 1024 undenoised samples leave daylight through a window grainy (every candidate from 32 to 64 spp
# scored 33-34 dB against it: the reference's own noise): the natural reference is denoised
REFERENCE_NATURAL = REFERENCE | {"denoise": True}
MIN_MEAN, MIN_WORST = 38.0, 35.0


def render_set(data: Path, out: Path, houses: list[str], cfg: RenderConfig) -> tuple[dict, float]:
    imgs, secs, n = {}, 0.0, 0
    for r in bench_data.render(data, out, cfg, houses=houses):
        raw = Layout(out).raw(r.house)
        meta = json.loads(raw.meta.read_text())
        secs += meta["timing_s"]["beauty"]
        for v in meta["views"]:
            combined = read_passes(raw.beauty(v["index"]))["Combined"]  # as post turns it into the dataset's RGB
            imgs[(r.house, v["index"])] = dataset_srgb(combined, cfg.lights().exposure)[0]
            n += 1
    return imgs, secs / max(n, 1)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / max(mse, 1e-12)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/bench"))
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--views", type=int, default=1, help="views per house")
    ap.add_argument("--lighting", choices=LIGHTING, default="camera")
    ap.add_argument("--out", type=Path, help="default: bench/results/quality.json (quality_<lighting>.json)")
    a = ap.parse_args()
    a.out = a.out or Path("bench/results") / ("quality.json" if a.lighting == "camera" else f"quality_{a.lighting}.json")
    settings = SETTINGS if a.lighting == "camera" else SETTINGS_NATURAL
    logging.basicConfig(level=logging.WARNING)
    w, h = parse_resolution(a.resolution)
    houses = sorted(p.stem for p in (a.data / "3D-FRONT").glob("*.json"))
    tmp = Path(tempfile.mkdtemp(prefix="fr-quality-"))
    try:
        base = dict(width=w, height=h, views_per_house=a.views, lighting=a.lighting)
        reference = REFERENCE if a.lighting == "camera" else REFERENCE_NATURAL
        ref, ref_s = render_set(a.data, tmp / "ref", houses, RenderConfig(**base, **reference))
        # the cost rule's unit: the camera light's default render of the same views
        _, camera_s = render_set(a.data, tmp / "camera", houses, RenderConfig(**(base | {"lighting": "camera"})))
        rows, strips = [], [np.concatenate([ref[k] for k in sorted(ref)], axis=1)]
        for i, (label, extra) in enumerate(settings.items()):
            imgs, s = render_set(a.data, tmp / f"s{i}", houses, RenderConfig(**base, **extra))
            p = [psnr(imgs[k], ref[k]) for k in ref]
            rows.append({"label": label, "settings": extra, "s_per_view": round(s, 2),
                         "vs_camera_default": round(s / camera_s, 3),
                         "psnr_mean": round(float(np.mean(p)), 2), "psnr_min": round(float(np.min(p)), 2)})
            strips.append(np.concatenate([imgs[k] for k in sorted(ref)], axis=1))
            print(json.dumps(rows[-1]), flush=True)
        good = [r for r in rows if r["psnr_mean"] >= MIN_MEAN and r["psnr_min"] >= MIN_WORST]
        pick = min(good, key=lambda r: r["s_per_view"])["label"] if good else None
        # one row per setting (first row: the reference), to look at blotches and fireflies
        Image.fromarray(np.concatenate(strips, axis=0)).save(a.out.with_suffix(".jpg"), quality=90)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({
            "command": f"make quality ARGS='--resolution {a.resolution} --views {a.views} --lighting {a.lighting}'"
                       f" (data: {a.data})", "lighting": a.lighting,
            "resolution": a.resolution, "reference": reference | {"s_per_view": round(ref_s, 1)},
            "camera_default_s_per_view": round(camera_s, 2),
            "views": len(ref), "rule": f"fastest with mean >= {MIN_MEAN} dB and worst >= {MIN_WORST} dB",
            "fastest_passing": pick, "rows": rows, "image": str(a.out.with_suffix(".jpg"))}, indent=1))
        print(f"reference: {ref_s:.1f} s/view; fastest passing: {pick}; wrote {a.out}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
