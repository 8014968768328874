"""The GPU path: where a CUDA/OptiX device exists, the same job renders on it with the same ids and depth.
Skipped on machines without one (detected by asking Cycles itself)."""

import subprocess
import sys

import numpy as np
import pytest

from front_render.core.config import RenderConfig
from front_render.core.exrio import read_passes
from front_render.core.paths import Layout
from front_render.render.render import Execution, render_houses
from front_render.render.workers import WORKER

from . import scenes


def _gpus() -> list[str]:
    """Asked of the worker itself (the same device search a --device gpu render does)."""
    r = subprocess.run([sys.executable, str(WORKER), "--list-gpus"], capture_output=True, text=True, timeout=120)
    line = next((x for x in r.stdout.splitlines() if x.startswith("GPUS:")), "GPUS:")
    return [g for g in line[5:].split(",") if g]


@pytest.mark.render
def test_gpu_renders_the_same_ids_and_depth_as_the_cpu(tmp_path):
    if not _gpus():
        pytest.skip("no CUDA/OptiX/HIP device on this machine")
    front, future, cams = scenes.box_house(tmp_path / "in")
    passes = {}
    for device in ("cpu", "gpu"):
        out = tmp_path / device
        (r,) = render_houses(front, future, out, RenderConfig(width=128, height=96, samples=4, device=device),
                             cameras=cams, execution=Execution(progress=False))
        assert r.status == "ok", r
        assert not any("rendering on the CPU" in w for w in r.warnings) or device == "cpu"
        passes[device] = read_passes(Layout(out).raw("box-house").id_pass(0))
    cpu, gpu = passes["cpu"], passes["gpu"]
    assert np.mean(cpu["IndexOB"] == gpu["IndexOB"]) > 0.999  # the same rays; only float ties at edges may differ
    both = (cpu["Depth"] < 1e6) & (gpu["Depth"] < 1e6)
    np.testing.assert_allclose(gpu["Depth"][both], cpu["Depth"][both], rtol=1e-4)
