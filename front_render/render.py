"""The render stage: one Blender worker process per house, in parallel, fault-isolated and resumable.

A house is done when raw/<house>/DONE exists (the worker writes it last). Anything else in a house
folder is a partial run and is redone from scratch. A crash, a timeout or bad input costs one house:
it goes to failures.jsonl and the others finish.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from . import failures
from .atomic import write_json
from .cameras import View, load_camera_file
from .config import RenderConfig
from .errors import InputError
from .front3d import load_house, load_model_info, safe_id
from .jobspec import build_job
from .layout import Dataset
from .sampler import SamplerConfig, sample_views

log = logging.getLogger(__name__)
WORKER = Path(__file__).resolve().parent.parent / "blender_scripts" / "render_house.py"


@dataclass
class Sampling:
    """Camera sampling: used for houses without camera-file views, or for all houses when `force`."""

    config: SamplerConfig
    force: bool = False


@dataclass
class HouseResult:
    house: str
    status: str  # ok | failed | skipped
    views: int = 0
    seconds: float = 0.0
    peak_rss_mb: float = 0.0
    reason: str = ""
    timing: dict = field(default_factory=dict)
    stage: str = "render"  # where a failure happened: load | render


def list_houses(front: Path, houses: list[str] | None) -> list[str]:
    if houses:
        return sorted(dict.fromkeys(safe_id(h, "--houses", "house uid") for h in houses))
    if not Path(front).is_dir():
        raise InputError(front, "--front", "not a directory")
    return sorted(p.stem for p in Path(front).glob("*.json"))


def prepare_job(house: str, front: Path, future: Path, model_info: dict, views: list[View] | None,
                cfg: RenderConfig, ds: Dataset, texture_lib=None, job_extra: dict | None = None,
                sampler: Sampling | None = None, sampled: dict | None = None) -> Path:
    """Load and validate the house, write raw/<house>/job.json. Raises InputError on bad input."""
    scene = load_house(Path(front) / f"{house}.json", future, model_info)
    if sampler is not None and (sampler.force or not views):
        views = sample_views(scene, sampler.config, cfg.width / cfg.height)
        sampled[house] = views
    if not views:
        why = "the camera sampler found no valid view" if sampler else "the camera file has no entry for it"
        raise InputError(Path(front) / f"{house}.json", "cameras", f"no camera views for this house: {why}")
    if cfg.views_per_house:
        views = views[: cfg.views_per_house]
    raw = ds.raw(house)
    if raw.root.exists():
        shutil.rmtree(raw.root)  # a partial run: start this house from scratch
    raw.root.mkdir(parents=True)
    materials = texture_lib.assign(scene, cfg.seed) if texture_lib is not None else None
    job = build_job(scene, views, cfg, raw.root, materials)
    job["loader_warnings"] = scene.warnings.as_dict()
    job.update(job_extra or {})
    write_json(raw.job, job)
    return raw.job


def tail(path: Path, n: int = 3000) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - n))
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""


def _die_with_parent() -> None:
    """Linux: the worker gets SIGKILL when its parent dies, so a killed run leaves no Blender behind."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class _Worker:
    """One Blender subprocess rendering one house."""

    def __init__(self, house: str, job: Path, ds: Dataset, threads: int, timeout: float):
        self.house, self.raw = house, ds.raw(house)
        self.timeout = timeout
        env = dict(os.environ, OMP_NUM_THREADS=str(threads))
        self.logf = open(self.raw.log, "wb")
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen([sys.executable, str(WORKER), str(job)], stdout=self.logf,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                     preexec_fn=_die_with_parent)
        self._log_pos = 0

    def new_views(self) -> int:
        """Views finished since the last call, read from where the previous call stopped in the log."""
        try:
            with open(self.raw.log, "rb") as f:
                f.seek(self._log_pos)
                chunk = f.read()
        except OSError:
            return 0
        end = chunk.rfind(b"\n") + 1  # whole lines only; a half-written marker is counted next time
        self._log_pos += end
        return chunk[:end].count(b"front-render: view done")

    def poll(self) -> HouseResult | None:
        pid, status, usage = os.wait4(self.proc.pid, os.WNOHANG)
        elapsed = time.monotonic() - self.t0
        if pid == 0:
            if elapsed > self.timeout:
                self.proc.kill()
                _, status, usage = os.wait4(self.proc.pid, 0)
                self.proc.returncode = -9
                return self._finish(f"timeout after {self.timeout:.0f}s", usage, elapsed)
            return None
        self.proc.returncode = os.waitstatus_to_exitcode(status)
        rc = self.proc.returncode
        if rc != 0:
            what = f"killed by signal {-rc}" if rc < 0 else f"exit code {rc}"
            return self._finish(f"Blender worker failed ({what})", usage, elapsed)
        if not self.raw.done.exists():
            return self._finish("Blender worker exited without writing DONE", usage, elapsed)
        return self._finish("", usage, elapsed)

    def wait(self, poll_s: float = 0.5) -> HouseResult:
        while (res := self.poll()) is None:
            time.sleep(poll_s)
        return res

    def _finish(self, reason: str, usage, elapsed: float) -> HouseResult:
        self.logf.close()
        rss = usage.ru_maxrss / 1024.0
        if reason:
            return HouseResult(self.house, "failed", seconds=elapsed, peak_rss_mb=rss, reason=reason)
        meta = json.loads(self.raw.meta.read_text())
        return HouseResult(self.house, "ok", views=len(meta["views"]), seconds=elapsed, peak_rss_mb=rss,
                           timing=meta.get("timing_s", {}))


def default_workers() -> int:
    """One Blender process per 4 cores: Cycles scales well to 4 threads, and more processes overlap the
    single-threaded parts (start-up, import, writing)."""
    return max(1, (os.cpu_count() or 1) // 4)


def render_houses(front: Path, future: Path, out: Path, cfg: RenderConfig, houses: list[str] | None = None,
                  cameras: Path | None = None, views: dict[str, list[View]] | None = None, workers: int = 1,
                  retry_failed: bool = False, texture_lib=None, progress: bool = True,
                  job_extra: dict | None = None, sampler: Sampling | None = None, executor: str = "local",
                  ray_address: str | None = None) -> list[HouseResult]:
    """Render every house that has no DONE yet. Returns one result per house."""
    ds = Dataset(Path(out))
    ds.root.mkdir(parents=True, exist_ok=True)
    uids = list_houses(front, houses)
    if views is None:
        views = load_camera_file(cameras) if cameras else {}
    mi_path = Path(future) / "model_info.json"
    model_info = load_model_info(mi_path if mi_path.exists() else None)
    failed_before = failures.failed_houses(ds.failures)
    if retry_failed:
        failures.forget(ds.failures, failed_before & set(uids))
        failed_before = set()
    results: list[HouseResult] = []
    todo = []
    for h in uids:
        if ds.raw(h).done.exists():
            results.append(HouseResult(h, "skipped", reason="already rendered (DONE)"))
        elif h in failed_before:
            results.append(HouseResult(h, "skipped", reason="failed before; use --retry-failed"))
        else:
            todo.append(h)
    threads = cfg.threads or max(1, (os.cpu_count() or 1) // max(1, workers))
    cfg_w = RenderConfig.from_dict(cfg.as_dict() | {"threads": threads})
    sampled: dict[str, list[View]] = {}
    per_house = cfg.views_per_house or None
    n_views = 0 if sampler and sampler.force else sum(len(views.get(h, [])[:per_house]) for h in todo)
    bar = tqdm(total=n_views, unit="view", desc="render", disable=not progress or not todo, mininterval=1.0)

    def prepare(h: str) -> Path | HouseResult:
        try:
            job = prepare_job(h, front, future, model_info, views.get(h), cfg_w, ds, texture_lib, job_extra,
                              sampler, sampled)
        except (InputError, ValueError, OSError) as e:
            return HouseResult(h, "failed", reason=str(e), stage="load")
        except Exception as e:  # a bug or an input we did not foresee must still cost one house only
            log.exception("house %s: unexpected error while loading", h)
            return HouseResult(h, "failed", reason=f"unexpected {type(e).__name__}: {e}", stage="load")
        if h in sampled:
            bar.total += len(sampled[h][:per_house])  # a sampled house had no views counted in the total
            bar.refresh()
        return job

    def finished(res: HouseResult) -> None:
        if res.status == "failed":
            log_tail = tail(ds.raw(res.house).log) if res.stage == "render" else ""
            log.error("house %s failed (%s): %s", res.house, res.stage, res.reason)
            failures.record(ds.failures, res.house, res.stage, res.reason, log_tail)
        results.append(res)

    try:
        if executor == "ray":
            _run_ray(todo, prepare, finished, ds, threads, cfg, bar, ray_address)
        else:
            _run_local(todo, prepare, finished, ds, threads, cfg, bar, workers)
    finally:
        bar.close()
        if sampled:
            write_sampled_cameras(ds, sampled, cfg)
    return sorted(results, key=lambda r: r.house)


def _run_local(todo, prepare, finished, ds, threads, cfg, bar, workers) -> None:
    """N Blender processes at a time on this machine, polled for progress, timeouts and exits."""
    running: list[_Worker] = []
    queue = list(todo)
    try:
        while queue or running:
            while queue and len(running) < workers:
                h = queue.pop(0)
                job = prepare(h)
                if isinstance(job, HouseResult):
                    finished(job)
                    continue
                running.append(_Worker(h, job, ds, threads, cfg.timeout_s))
            time.sleep(0.2)
            for w in list(running):
                if n := w.new_views():
                    bar.update(n)
                res = w.poll()
                if res is not None:
                    running.remove(w)
                    finished(res)
    finally:
        for w in running:  # interrupted: leave no orphan Blender behind
            w.proc.kill()
            w.proc.wait()


def ray_render_house(house: str, job: str, root: str, threads: int, timeout: float) -> dict:
    """One Ray task: one house in a fresh Blender process on whichever node runs the task. A retried task
    (after the loss of its node) starts the house from scratch."""
    ds = Dataset(Path(root))
    raw = ds.raw(house)
    for p in raw.root.iterdir():
        if p.name != raw.job.name:
            p.unlink()
    return dataclasses.asdict(_Worker(house, Path(job), ds, threads, timeout).wait())


def _run_ray(todo, prepare, finished, ds, threads, cfg, bar, address) -> None:
    """One Ray task per house (num_cpus = threads, num_gpus = 1 with --device gpu), retried on worker loss.
    OUT must be on a filesystem every node sees."""
    import ray

    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    task = ray.remote(ray_render_house).options(num_cpus=threads, num_gpus=1 if cfg.device == "gpu" else 0,
                                                max_retries=2, name="front-render-house")
    futures = {}
    for h in todo:
        job = prepare(h)
        if isinstance(job, HouseResult):
            finished(job)
            continue
        futures[task.remote(h, str(job), str(ds.root), threads, cfg.timeout_s)] = h
    while futures:
        done, _ = ray.wait(list(futures), num_returns=1)
        for f in done:
            h = futures.pop(f)
            try:
                res = HouseResult(**ray.get(f))
            except ray.exceptions.RayError as e:
                res = HouseResult(h, "failed", reason=f"Ray task failed: {type(e).__name__}: {str(e)[:500]}")
            bar.update(res.views)
            finished(res)


def write_sampled_cameras(ds: Dataset, sampled: dict[str, list[View]], cfg: RenderConfig) -> None:
    """OUT/camera_data.json in the official format, so the run can be repeated with --cameras."""
    data = json.loads(ds.cameras.read_text()) if ds.cameras.exists() else {}
    for house, vs in sampled.items():
        data = {k: v for k, v in data.items() if not k.startswith(f"{house}_")}
        for v in vs:
            data[f"{house}_{v.index}.jpg"] = {"scene_file": f"{house}.json",
                                              "camera": v.as_official(cfg.width / cfg.height)}
    write_json(ds.cameras, dict(sorted(data.items())), indent=1)
