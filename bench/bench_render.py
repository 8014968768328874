"""Speed of the render stage as a ratio against a bare Cycles beauty render of the same views, in the
same run (docs/architecture.md; target: everything else adds <= 10 %).

    make bench                      # sample houses, default settings, 2 views per house
    make bench ARGS="--views 1 --resolution 320x240"
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
import time
from pathlib import Path

from front_render.config import RenderConfig, parse_resolution
from front_render.post import SplitOptions, run_post
from front_render.render import render_houses
from front_render.report import stage_seconds
from front_render.textures import TextureLibrary


def run(data: Path, out: Path, cfg: RenderConfig, bare: bool):
    t = time.perf_counter()
    res = render_houses(data / "3D-FRONT", data / "3D-FUTURE-model", out, cfg, cameras=data / "camera_data.json",
                        progress=False, job_extra={"bare": True} if bare else None,
                        texture_lib=TextureLibrary())
    wall = time.perf_counter() - t
    assert all(r.status == "ok" for r in res), res
    timing = stage_seconds(res)
    views = sum(r.views for r in res)
    return {"wall": wall, "worker_wall": sum(r.seconds for r in res), "views": views, **timing,
            "peak_rss_mb": max(r.peak_rss_mb for r in res)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/sample"))
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--samples", type=int, default=RenderConfig.samples)
    ap.add_argument("--views", type=int, default=2, help="views per house")
    ap.add_argument("--repeat", type=int, default=3, help="alternate bare/full runs this often; keep the fastest")
    ap.add_argument("--out", type=Path, default=Path("bench/results/render.json"))
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    w, h = parse_resolution(a.resolution)
    cfg = RenderConfig(width=w, height=h, samples=a.samples, views_per_house=a.views)
    tmp = Path(tempfile.mkdtemp(prefix="fr-bench-"))
    try:
        bares, fulls, posts = [], [], []
        for i in range(a.repeat):  # alternating, so drift of the machine hits both modes alike
            bares.append(run(a.data, tmp / f"bare{i}", cfg, bare=True))
            fulls.append(run(a.data, tmp / f"full{i}", cfg, bare=False))
            t = time.perf_counter()
            run_post(tmp / f"full{i}", SplitOptions(), progress=False)
            posts.append(time.perf_counter() - t)
        bare = min(bares, key=lambda r: r["beauty"])
        k = min(range(a.repeat), key=lambda i: fulls[i]["worker_wall"] + posts[i])
        full, post_s = fulls[k], posts[k]
        n = full["views"]
        base = bare["beauty"] / n
        stage = (full["worker_wall"] + post_s) / n
        extra = {  # each measured on its own in the fastest full run; the beauty delta is mostly machine noise
            "scene build": full["build"] / n, "layout pass": full["layout"] / n, "amodal passes": full["amodal"] / n,
            "beauty EXR write + passes": (full["beauty"] - bare["beauty"]) / n,
            "Blender start, import, IO": (full["worker_wall"] - full["build"] - full["beauty"] - full["layout"]
                                          - full["amodal"]) / n,
            "post": post_s / n,
        }
        measured = sum(v for k, v in extra.items() if k != "beauty EXR write + passes")
        report = {"resolution": a.resolution, "samples": a.samples, "views": n, "repeat": a.repeat,
                  "measured_extras_pct_of_bare": round(100 * measured / base, 2),
                  "bare_runs_beauty_s_per_view": [round(b["beauty"] / n, 3) for b in bares],
                  "full_runs_stage_s_per_view": [round((f["worker_wall"] + p) / n, 3) for f, p in zip(fulls, posts, strict=True)],
                  "bare_beauty_s_per_view": round(base, 3), "render_stage_s_per_view": round(stage, 3),
                  "ratio": round(stage / base, 4), "overhead_pct": round(100 * (stage / base - 1), 2),
                  "breakdown_s_per_view": {k: round(v, 3) for k, v in extra.items()},
                  "peak_rss_mb": round(full["peak_rss_mb"], 1)}
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(report, indent=1))
        print(json.dumps(report, indent=1))
        print(f"render stage = {report['ratio']:.3f} x bare beauty render ({report['overhead_pct']:+.1f} %)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
