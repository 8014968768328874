"""Speed of every stage as ratios against a bare Cycles beauty render of the same views, in the same run
(bench/results/render.json; the goal: render stage + post within 1.05 x the bare beauty render), plus validate's
annotations per second and the camera sampler's seconds per room.

    make bench                       # dense real-sized sample houses (generated once), all their views
    make bench ARGS="--views 2 --resolution 320x240"

Real 3D-FRONT houses have 250-270k triangles in 20-30 models; the plain sample houses have a few
thousand, which hides every per-triangle cost. `make bench` therefore renders houses generated with
`front-render sample --model-faces 15000` (about 200k triangles and 1024² textures per house).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench_data

from front_render.consume.validate import validate
from front_render.core.config import RenderConfig, parse_resolution
from front_render.core.paths import Layout
from front_render.load.cameras import CameraFile
from front_render.load.front3d import load_house, load_model_info
from front_render.load.textures import TextureLibrary
from front_render.post.post import run_post
from front_render.post.splits import SplitOptions
from front_render.render.camera_sampler import SamplerConfig, sample_views
from front_render.render.jobs import JobWriter
from front_render.render.report import stage_seconds


def run(data: Path, out: Path, cfg: RenderConfig) -> dict:
    t = time.perf_counter()
    res = bench_data.render(data, out, cfg)
    wall = time.perf_counter() - t
    views = sum(r.views for r in res)
    return {"wall": wall, "worker_wall": sum(r.seconds for r in res), "views": views, **stage_seconds(res),
            "peak_rss_mb": max(r.peak_rss_mb for r in res)}


def bare_run(data: Path, out: Path, cfg: RenderConfig) -> dict:
    """The same houses' jobs, each executed by bench/bare_beauty.py: their beauty renders and nothing else."""
    front, future = data / "3D-FRONT", data / "3D-FUTURE-model"
    cams, mi = CameraFile(data / "camera_data.json"), load_model_info(future / "model_info.json")
    threads = cfg.threads or os.cpu_count() or 1
    cfg_w = dataclasses.replace(cfg, threads=threads)
    writer = JobWriter(front, future, mi, cfg_w, Layout(out), TextureLibrary())
    jobs = [str(writer.write(house, cams.views(house))) for house in sorted(p.stem for p in front.glob("*.json"))]
    r = subprocess.run([sys.executable, str(Path(__file__).with_name("bare_beauty.py")), *jobs],
                       capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS=str(threads)))
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def render_ratio(data: Path, cfg: RenderConfig, repeat: int, tmp: Path) -> tuple[dict, Path]:
    """Bare and full runs alternate, so drift of the machine hits both modes alike; the fastest is kept."""
    bares, fulls, posts = [], [], []
    for i in range(repeat):
        bares.append(bare_run(data, tmp / f"bare{i}", cfg))
        fulls.append(run(data, tmp / f"full{i}", cfg))
        t = time.perf_counter()
        run_post(tmp / f"full{i}", SplitOptions(workers=os.cpu_count() or 1), progress=False)
        posts.append(time.perf_counter() - t)
    bare = min(bares, key=lambda r: r["beauty"])
    k = min(range(repeat), key=lambda i: fulls[i]["wall"] + posts[i])
    full, post_s = fulls[k], posts[k]
    n = full["views"]
    base = bare["beauty"] / n
    stage = (full["wall"] + post_s) / n  # the whole render command, parent included
    extra = {  # each measured on its own in the fastest full run; the beauty delta is mostly machine noise
        "parent (plan, load houses, write jobs)": (full["wall"] - full["worker_wall"]) / n,
        "scene build": full["build"] / n, "id pass": full["id_pass"] / n,
        "beauty EXR write": (full["beauty"] - bare["beauty"]) / n,
        "Blender start, import, IO": (full["worker_wall"] - full["build"] - full["beauty"] - full["id_pass"]) / n,
        "post (incl. ray-cast layout depth and amodal masks)": post_s / n,
    }
    measured = sum(v for k, v in extra.items() if k != "beauty EXR write")
    return {"views": n, "repeat": repeat,
            # each extra timed on its own: robust where the ratio is not (the beauty alone varies +-10 %
            # from run to run on a busy 2-core machine)
            "measured_extras_s_per_view": round(measured, 3),
            "measured_extras_pct_of_bare": round(100 * measured / base, 2),
            "bare_runs_beauty_s_per_view": [round(b["beauty"] / n, 3) for b in bares],
            "full_runs_stage_s_per_view": [round((f["wall"] + p) / n, 3) for f, p in zip(fulls, posts, strict=True)],
            "bare_beauty_s_per_view": round(base, 3), "render_stage_and_post_s_per_view": round(stage, 3),
            "ratio": round(stage / base, 4), "overhead_pct": round(100 * (stage / base - 1), 2),
            "breakdown_s_per_view": {k: round(v, 3) for k, v in extra.items()},
            "peak_rss_mb": round(full["peak_rss_mb"], 1)}, tmp / f"full{k}"


def validate_speed(out: Path, workers: int) -> dict:
    t = time.perf_counter()
    rep = validate(out, workers=workers)
    dt = time.perf_counter() - t
    n = rep.checks["pose_reprojection"].checked
    return {"workers": workers, "annotations": n, "seconds": round(dt, 2), "annotations_per_s": round(n / dt, 1),
            "valid": rep.ok}


def sampler_speed(data: Path, aspect: float, views_per_room: int) -> dict:
    """Per room: seconds and whether it got the views it asked for (or why not)."""
    mi = load_model_info(data / "3D-FUTURE-model" / "model_info.json")
    rooms, tris = [], 0
    for house in sorted((data / "3D-FRONT").glob("*.json")):
        scene = load_house(house, data / "3D-FUTURE-model", mi)
        tris += sum(len(m.faces) for m in scene.stuff)
        sample_views(scene, SamplerConfig(views_per_room=views_per_room), aspect, rooms)
    timed = [r for r in rooms if "seconds" in r]
    return {"rooms": len(rooms), "rooms_sampled": len(timed), "views_per_room": views_per_room,
            "max_s_per_room": max(r["seconds"] for r in timed), "mean_s_per_room":
            round(sum(r["seconds"] for r in timed) / len(timed), 3),
            "rooms_short": [r for r in rooms if r["found"] < r["asked"]]}


def quality_table() -> str:
    """The camera light's study and the natural lighting's (make quality, make quality ARGS=--lighting natural)."""
    rows = []
    for name in ("quality.json", "quality_natural.json"):
        p = Path(__file__).parent / "results" / name
        if not p.exists():
            rows.append(f"(no bench/results/{name} yet: make quality)")
            continue
        q = json.loads(p.read_text())
        rows.append(f"quality ({q.get('command', 'make quality')}); reference {q.get('reference')}; "
                    f"fastest passing the rule: {q.get('fastest_passing')}")
        rows += [f"  {r.get('label', r.get('samples')):<32} {r['s_per_view']:>6.2f} s/view  PSNR mean "
                 f"{r['psnr_mean']:.1f}  min {r['psnr_min']:.1f}" for r in q["rows"]]
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/bench"))
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--samples", type=int, help="default: RenderConfig's for the lighting")
    ap.add_argument("--views", type=int, help="views per house (default: all of the camera file)")
    ap.add_argument("--repeat", type=int, default=1, help="alternate bare/full runs this often; keep the fastest")
    ap.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    ap.add_argument("--out", type=Path, default=Path("bench/results/render.json"))
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    w, h = parse_resolution(a.resolution)
    cfg = RenderConfig(width=w, height=h, samples=a.samples, views_per_house=a.views, device=a.device)
    tmp = Path(tempfile.mkdtemp(prefix="fr-bench-"))
    try:
        render, full = render_ratio(a.data, cfg, a.repeat, tmp)
        report = {"command": f"make bench ARGS='--resolution {a.resolution} --samples {cfg.samples}'"
                             f" (data: {a.data})", "resolution": a.resolution, "samples": cfg.samples,
                  "device": a.device, "render": render, "validate": validate_speed(full, 2),
                  "sampler": sampler_speed(a.data, w / h, 2)}
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(report, indent=1))
        print(json.dumps(report, indent=1))
        print(quality_table())
        r = report["render"]
        print(f"render stage + post = {r['ratio']:.3f} x bare beauty render ({r['overhead_pct']:+.1f} %); "
              f"validate {report['validate']['annotations_per_s']} annotations/s; "
              f"sampler {report['sampler']['max_s_per_room']} s/room at most")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
