"""The render stage: plan (resume.py), write each house's job (jobs.py), run them (executors.py), record
what happened (failures.jsonl, one result per house). Parallel, fault-isolated and resumable: a crash, a
timeout or bad input costs one house and the others finish.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from ..core import failures, fingerprint
from ..core.config import RenderConfig
from ..core.errors import InputError, UsageError
from ..core.lock import OutLock, ensure_held
from ..core.paths import Layout
from ..load.cameras import CameraFile, write_official
from ..load.front3d import load_model_info
from ..load.textures import TextureLibrary
from .certify import certify
from .executors import run_local, run_ray
from .jobs import CameraSampling, JobWriter
from .resume import Plan, Planner, Resume
from .workers import HouseResult

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Execution:
    """How the houses are run (none of it changes a byte of the output)."""

    workers: int = 1  # local Blender processes
    executor: str = "local"  # local | ray
    ray_address: str | None = None  # Ray cluster (default: start a local one)
    progress: bool = True


def render_houses(front: Path, future: Path, out: Path, cfg: RenderConfig, *, houses: list[str] | None = None,
                  cameras: Path | None = None, texture_lib: TextureLibrary | None = None,
                  sampling: CameraSampling | None = None, resume: Resume | None = None,
                  execution: Execution | None = None) -> list[HouseResult]:
    """Render every selected house that is not complete with these settings. One result per house."""
    resume, execution = resume or Resume(), execution or Execution()
    if execution.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {execution.workers}")
    if not Path(future).is_dir():
        raise InputError(future, "--future", "not a directory")
    if Path(out).resolve() == Path(front).resolve():  # its own JSON files would become houses
        raise UsageError(f"--out {out}: is the --front folder; write the dataset to another folder (one inside "
                         "--front is fine)")
    ds = Layout(Path(out))
    with OutLock(ds.root):
        run = Run.prepare(ds, Path(front), Path(future), cfg, CameraFile(cameras) if cameras else None,
                          texture_lib, sampling)
        run.start(run.planner.plan(houses, resume), execution)
        try:
            (run_ray(run, execution.ray_address) if execution.executor == "ray"
             else run_local(run, execution.workers))
        finally:
            run.bar.close()
            for folder in ds.raw_root.glob(f"*/{run.inputs}"):  # a stopped run's model copies (its own only)
                shutil.rmtree(folder, ignore_errors=True)
            if sampling is not None and sampling.views:
                write_official(ds.cameras, sampling.views, cfg.width / cfg.height)
        return sorted(run.results, key=lambda r: r.house)


def log_tail(path: Path, n: int = 3000) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - n))
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""


@dataclass
class Run:
    """One render run: its planner, the job writer, the houses still to do, and the hooks the executors
    call (`next_job`, `finished`, `bar`)."""

    ds: Layout
    cfg: RenderConfig
    planner: Planner
    jobs: JobWriter
    results: list[HouseResult] = field(default_factory=list)
    queue: list[str] = field(default_factory=list)
    threads: int = 1

    @property
    def inputs(self) -> str:
        """raw/<house>/<this>/: the model copies this run's workers import (JobWriter.inputs)."""
        return self.jobs.inputs

    @classmethod
    def prepare(cls, ds: Layout, front: Path, future: Path, cfg: RenderConfig, cams: CameraFile | None,
                texture_lib: TextureLibrary | None, sampling: CameraSampling | None) -> Run:
        mi_path = future / "model_info.json"
        model_info = load_model_info(mi_path if mi_path.exists() else None)
        always = bool(sampling and sampling.force)
        settings = fingerprint.settings_record(cfg.output_settings(), texture_lib,
                                               sampling.config if sampling else None) | {"sampler_force": always}
        planner = Planner(ds, front, future, settings, model_info, cams, always)
        return cls(ds, cfg, planner, JobWriter(front, future, model_info, cfg, ds, texture_lib, sampling))

    def start(self, plan: Plan, execution: Execution) -> None:
        self.results = plan.done + plan.failed + [HouseResult(name, "not_a_house", reason=why, stage="load")
                                                  for name, why in plan.not_houses.items()]
        self.queue = list(plan.todo)
        self.threads = self.cfg.threads or max(1, (os.cpu_count() or 1) // execution.workers)
        self.jobs.cfg = dataclasses.replace(self.cfg, threads=self.threads)
        total = 0 if self.planner.sampled_always else sum(self._n_views(h) for h in plan.todo)
        self.bar = tqdm(total=total, unit="view", desc="render", disable=not execution.progress or not plan.todo,
                        mininterval=1.0)

    def _n_views(self, h: str) -> int:
        try:
            return len(self.planner.views_of(h)[: self.cfg.views_per_house or None])
        except InputError:
            return 0

    def next_job(self) -> tuple[str, Path] | None:
        """The next house whose job could be written; houses that fail to load are finished on the way."""
        while self.queue:
            ensure_held(self.ds.root)  # the next job empties a house folder: only while OUT is still ours
            h = self.queue.pop(0)
            job = self._write_job(h)
            if isinstance(job, HouseResult):
                self.finished(job)
            else:
                return h, job
        return None

    def _write_job(self, h: str) -> Path | HouseResult:
        try:
            job = self.jobs.write(h, self.planner.views_of(h), self.planner.identity(h))
        except (InputError, ValueError, OSError) as e:
            return HouseResult(h, "failed", reason=str(e), stage="load")
        except Exception as e:  # a bug or an input we did not foresee must still cost one house only
            log.exception("house %s: unexpected error while loading", h)
            return HouseResult(h, "failed", reason=f"unexpected {type(e).__name__}: {e}", stage="load")
        sampling = self.jobs.sampling
        if sampling is not None and h in sampling.views:  # a sampled house had no views counted in the total
            self.bar.total += len(sampling.views[h][: self.cfg.views_per_house or None])
            self.bar.refresh()
        return job

    def finished(self, res: HouseResult) -> None:
        if res.status == "ok" and (why := certify(self.ds.raw(res.house), self.ds.root)):
            res = dataclasses.replace(res, status="failed", stage="certify", reason=why)
        if res.status == "failed":
            tail = log_tail(self.ds.raw(res.house).log) if res.stage == "render" else ""
            log.error("house %s failed (%s): %s", res.house, res.stage, res.reason)
            failures.record(self.ds.failures, res.house, res.stage, res.reason, tail)
        shutil.rmtree(self.ds.raw(res.house).root / self.inputs, ignore_errors=True)
        sampling = self.jobs.sampling
        if sampling is not None and res.house in sampling.reports:
            res.sampler = sampling.reports[res.house]
        self.results.append(res)


