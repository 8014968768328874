"""The benchmark's baseline, run by Blender's Python: the beauty renders of one job alone, no pass, no
file written, with the worker's own scene set-up. Prints {"beauty": seconds, "views": n} as its last line.

    python bench/bare_beauty.py JOB.json
"""

import importlib.util
import json
import sys
import time
from pathlib import Path

import bpy

from front_render.raw_contract import Job
from front_render.workers import WORKER

_spec = importlib.util.spec_from_file_location("render_house", WORKER)
worker = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(worker)


def main(job_path: str) -> None:
    job = Job.load(Path(job_path))
    sc, cam, passes, _, _ = worker.build_scene(job, [])
    passes.beauty()
    seconds = 0.0
    for v in job.views:
        worker.set_view(sc, cam, v, passes.daylight)
        t = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        seconds += time.perf_counter() - t
    print(json.dumps({"beauty": seconds, "views": len(job.views)}))


if __name__ == "__main__":
    main(sys.argv[-1])
