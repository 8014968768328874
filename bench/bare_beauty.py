"""The benchmark's baseline, run by Blender's Python: the beauty renders of the jobs alone, no pass, no
file written, with the worker's own scene set-up, house after house in one process as a served worker
renders them (so Cycles' and the denoiser's start-up are paid once, as there).
Prints {"beauty": seconds, "views": n} as its last line.

    python bench/bare_beauty.py JOB.json [JOB.json ...]
"""

import importlib.util
import json
import sys
import time
from pathlib import Path

import bpy

from front_render.core.raw_contract import Job
from front_render.render.workers import WORKER

_spec = importlib.util.spec_from_file_location("render_house", WORKER)
worker = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(worker)


def main(job_paths: list[str]) -> None:
    seconds, views = 0.0, 0
    for path in job_paths:
        job = Job.load(Path(path))
        sc, cam, passes, _, _ = worker.build_scene(job, [])
        passes.beauty()
        for v in job.views:
            worker.set_view(sc, cam, v, passes.daylight)
            t = time.perf_counter()
            bpy.ops.render.render(write_still=False)
            seconds += time.perf_counter() - t
        views += len(job.views)
    print(json.dumps({"beauty": seconds, "views": views}))


if __name__ == "__main__":
    main(sys.argv[1:])
