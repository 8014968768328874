"""Executors: who runs a render run's houses. Locally, N Blender processes each serving house after
house (workers.Server); on a Ray cluster, one task per house in a fresh process. Either way a crash, a
hang or a dead process costs the house in flight at most, and the run goes on."""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any, Protocol

from ..core.config import RenderConfig
from ..core.lock import ensure_held
from ..core.paths import Layout
from .workers import SERVE_HOUSES, HouseResult, NotStarted, OneHouse, ServedHouse, Server, ServerGone


class Run(Protocol):
    """What an executor uses of a render run (render.Run): the houses to do, where and how, and the hooks
    it calls as houses are prepared and finish."""

    ds: Layout
    cfg: RenderConfig
    queue: list[str]
    threads: int
    bar: Any  # a tqdm bar: .update(views)

    @property
    def inputs(self) -> str: ...

    def next_job(self) -> tuple[str, Path] | None: ...

    def finished(self, res: HouseResult) -> None: ...

log = logging.getLogger(__name__)


def run_local(run: Run, workers: int) -> None:
    """N Blender processes at a time on this machine, each serving house after house, polled for
    progress, timeouts and exits. The next house's job is prepared while the workers render, so a
    finished house is followed at once."""
    servers: list[Server | None] = [None] * workers
    running: dict[int, OneHouse | ServedHouse | NotStarted] = {}
    ahead = None  # (house, job) prepared for the next free slot
    restarts: dict[str, int] = {}  # houses handed again after their process died before beginning them
    try:
        while run.queue or running or ahead:
            for slot in range(workers):
                if slot not in running and (nxt := ahead or run.next_job()):
                    ahead = None
                    running[slot] = _start(run, servers, slot, *nxt)
            if ahead is None and run.queue:
                ahead = run.next_job()
            time.sleep(0.05)  # a finished house is seen within 50 ms
            ensure_held(run.ds.root)  # a lost lock stops the run at once (the finally kills the workers)
            for slot, h in list(running.items()):
                if n := h.new_views():
                    run.bar.update(n)
                res = h.poll()
                if res is None:
                    continue
                del running[slot]
                if (res.status == "failed" and isinstance(h, ServedHouse) and h.never_started()
                        and restarts.setdefault(h.house, 0) < 2):
                    restarts[h.house] += 1
                    log.warning("house %s: its Blender process died before it began the house (%s); giving it "
                                "to a fresh one", h.house, res.reason)
                    run.ds.reset_raw(h.house, keep=("job.json", run.inputs))
                    running[slot] = _start(run, servers, slot, h.house, h.job, fresh_only=True)
                else:
                    run.finished(res)
    finally:
        for h in running.values():  # interrupted: leave no orphan Blender behind
            h.kill()
        for s in servers:
            if s is not None and s.alive:
                s.close()


def _start(run: Run, servers: list, slot: int, house: str, job: Path,
           fresh_only: bool = False) -> OneHouse | ServedHouse | NotStarted:
    """The house on the slot's server: a new one when there is none, it died, or it served its share.
    A server found dead (between houses, or at its start-up) costs no house: the next one gets it; a
    house that two fresh processes in a row could not take fails alone."""
    ds = run.ds
    if not Server.can_serve(job, ds.raw(house).log):  # a tab or newline in OUT's path: its own process
        return OneHouse(house, job, ds, run.threads, run.cfg.timeout_s)
    why = ""
    for _ in range(3):  # the slot's process, then up to two fresh ones
        s = servers[slot]
        if s is not None and (fresh_only or not s.running() or s.served >= SERVE_HOUSES):
            if s.running():
                s.close()
            else:
                s.kill()
            s = None
        if s is None:
            s = servers[slot] = Server(run.threads)
        try:
            return ServedHouse(house, job, ds, s, run.cfg.timeout_s)
        except ServerGone as e:
            why = str(e)
            log.warning("a Blender worker process had died (%s) before house %s; starting a fresh one", why, house)
            servers[slot] = None
    return NotStarted(house, f"no Blender process could take the house ({why})")


def ray_render_house(house: str, job: str, root: str, threads: int, timeout: float, inputs: str) -> dict:
    """One Ray task: one house in a fresh Blender process on whichever node runs the task. A retried task
    (after the loss of its node) starts the house from scratch."""
    ds = Layout(Path(root))
    ds.reset_raw(house, keep=("job.json", inputs))
    return dataclasses.asdict(OneHouse(house, Path(job), ds, threads, timeout).wait())


def run_ray(run: Run, address: str | None) -> None:
    """One Ray task per house (num_cpus = threads, num_gpus = 1 with --device gpu), retried on worker loss.
    OUT must be on a filesystem every node sees; this driver holds OUT's lock."""
    import ray

    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    task = ray.remote(ray_render_house).options(num_cpus=run.threads, num_gpus=1 if run.cfg.device == "gpu" else 0,
                                                max_retries=2, name="front-render-house")
    futures = {}
    while nxt := run.next_job():
        h, job = nxt
        futures[task.remote(h, str(job), str(run.ds.root), run.threads, run.cfg.timeout_s, run.inputs)] = h
    while futures:
        done, _ = ray.wait(list(futures), num_returns=1, timeout=1.0)
        ensure_held(run.ds.root)
        for f in done:
            h = futures.pop(f)
            try:
                res = HouseResult(**ray.get(f))
            except ray.exceptions.RayError as e:
                res = HouseResult(h, "failed", reason=f"Ray task failed: {type(e).__name__}: {str(e)[:500]}")
            run.bar.update(res.views)
            run.finished(res)
