"""What `--volume` costs: seconds per view of PAN3D's frustum grid against the beauty render of the same
views in the same run, its file size per view, and the memory it takes.

    .venv/bin/python bench/volume_cost.py --data data/bench [--resolution 320x240]

Renders every benchmark house (camera light, defaults), then computes each view's grid as post does
(volume.view_volume on the house's labelled surfaces, built once per house) and writes it as post does.
Peak memory is NumPy's and SciPy's allocations while one view is computed (tracemalloc).
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
import time
import tracemalloc
from pathlib import Path

import bench_data

from front_render.core.config import RenderConfig, parse_resolution
from front_render.core.paths import Layout
from front_render.core.raw_contract import Job
from front_render.core.volume_grid import VolumeSettings
from front_render.post.volume import LabelledSurfaces, view_volume


def per_house(data: Path, out: Path, cfg: RenderConfig, s: VolumeSettings) -> list[dict]:
    rows = []
    for r in bench_data.render(data, out, cfg):
        ds = Layout(out)
        meta = json.loads(ds.raw(r.house).meta.read_text())
        job = Job.load(ds.raw(r.house).job)
        t = time.perf_counter()
        surfaces = LabelledSurfaces.of_house(job, data / "3D-FUTURE-model")
        surf_s = time.perf_counter() - t
        secs, sizes, peaks, voxels = [], [], [], []
        for v in job.views:
            tracemalloc.start()
            t = time.perf_counter()
            vol, _ = view_volume(surfaces, v, cfg.width, cfg.height, s)
            path = out / "volume" / f"{r.house}_{v.index}.npz"
            vol.save(path, s.size, s.truncation)
            secs.append(time.perf_counter() - t)
            peaks.append(tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
            sizes.append(path.stat().st_size)
            voxels.append(len(vol.distance))
        n = len(job.views)
        beauty = meta["timing_s"]["beauty"] / n
        rows.append({"house": r.house, "views": n, "triangles": len(surfaces.tris),
                     "surfaces_s": round(surf_s, 3), "volume_s_per_view": round(sum(secs) / n, 3),
                     "beauty_s_per_view": round(beauty, 3), "ratio_to_beauty": round(sum(secs) / n / beauty, 3),
                     "mb_per_view": round(sum(sizes) / n / 1e6, 3), "voxels_per_view": int(sum(voxels) / n),
                     "peak_mb": round(max(peaks) / 1e6, 1)})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/bench"))
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--out", type=Path, default=Path("bench/results/volume_cost.json"))
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    w, h = parse_resolution(a.resolution)
    tmp = Path(tempfile.mkdtemp(prefix="fr-volume-cost-"))
    try:
        s = VolumeSettings()
        rows = per_house(a.data, tmp, RenderConfig(width=w, height=h), s)
        views = sum(r["views"] for r in rows)
        result = {"command": f"python bench/volume_cost.py --data {a.data} --resolution {a.resolution}",
                  "grid": s.as_dict(), "views": views,
                  "volume_s_per_view": round(sum(r["volume_s_per_view"] * r["views"] for r in rows) / views, 3),
                  "beauty_s_per_view": round(sum(r["beauty_s_per_view"] * r["views"] for r in rows) / views, 3),
                  "mb_per_view": round(sum(r["mb_per_view"] * r["views"] for r in rows) / views, 3),
                  "peak_mb": max(r["peak_mb"] for r in rows), "houses": rows}
        result["ratio_to_beauty"] = round(result["volume_s_per_view"] / result["beauty_s_per_view"], 3)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1))
        print(f"volume {result['volume_s_per_view']} s/view = {result['ratio_to_beauty']}x the beauty render, "
              f"{result['mb_per_view']} MB/view, peak {result['peak_mb']} MB")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
