"""The render stage: Blender workers (served house after house, see workers.py), in parallel, fault-isolated
and resumable.

A house is done when raw/<house>/DONE (written last by the worker) lists files that are all there,
with its sizes, and carries this run's fingerprint. Anything else in a house folder is a partial or
outdated run and is redone from scratch. A crash, a timeout or bad input costs one house:
it goes to failures.jsonl and the others finish.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from . import failures, fingerprint
from .atomic import write_json
from .camera_sampler import SamplerConfig, sample_views
from .cameras import CameraFile, View
from .config import RenderConfig
from .errors import InputError, SettingsChangedError
from .front3d import load_house, load_model_info, read_json, safe_id
from .house_inputs import InputDigests, NotAHouse, changed_inputs
from .jobspec import INPUTS, build_job
from .lock import OutLock
from .paths import Dataset
from .workers import SERVE_HOUSES, HouseResult, NotStarted, OneHouse, ServedHouse, Server, ServerGone

log = logging.getLogger(__name__)


@dataclass
class Sampling:
    """Camera sampling: used for houses without camera-file views, or for all houses when `force`."""

    config: SamplerConfig
    force: bool = False
    reports: dict[str, dict] = field(default_factory=dict)  # house -> seconds and per-room outcome


def list_houses(front: Path, houses: list[str] | None) -> tuple[list[str], dict[str, str]]:
    """(house ids to render, {bad file name: why}). A file's stem is its house id, so it gets the check
    a uid gets: a file named `..json` must never become the folder name `raw/..`."""
    if houses:
        return sorted(dict.fromkeys(safe_id(h, "--houses", "house uid") for h in houses)), {}
    if not Path(front).is_dir():
        raise InputError(front, "--front", "not a directory")
    good, bad = [], {}
    for p in sorted(Path(front).glob("*.json")):
        try:
            good.append(safe_id(p.stem, p, "file name"))
        except InputError as e:
            bad[p.name] = str(e)
    if not good and not bad:
        raise InputError(front, "--front", "no house files (*.json) in this folder")
    return good, bad


def missing_models_error(scene, future: Path) -> InputError | None:
    """More than half of a house's furniture models absent: almost always a wrong --future."""
    n, miss = scene.furniture_refs, scene.missing_models
    if n and miss * 2 > n:
        return InputError(future, "--future", f"{miss} of {n} furniture models of house {scene.uid} are not "
                          "under this 3D-FUTURE root; is the path right? (--allow-missing-models renders anyway)")
    return None


def prepare_job(house: str, front: Path, future: Path, model_info: dict, views: list[View] | None,
                cfg: RenderConfig, ds: Dataset, texture_lib=None,
                sampler: Sampling | None = None, sampled: dict | None = None,
                fingerprints: tuple[str, str] = ("", ""), inputs: dict | None = None) -> Path:
    """Load and validate the house, write raw/<house>/job.json. Raises InputError on bad input."""
    scene = load_house(Path(front) / f"{house}.json", future, model_info, expect_uid=house)
    if not cfg.allow_missing_models and (err := missing_models_error(scene, Path(future))):
        raise err
    if sampler is not None and (sampler.force or not views):
        t0, rooms = time.perf_counter(), []
        views = sample_views(scene, sampler.config, cfg.width / cfg.height, rooms)
        sampled[house] = views
        sampler.reports[house] = {"seconds": round(time.perf_counter() - t0, 3), "rooms": rooms}
    if not views:
        why = "the camera sampler found no valid view" if sampler else "the camera file has no entry for it"
        raise InputError(Path(front) / f"{house}.json", "cameras", f"no camera views for this house: {why}")
    if cfg.views_per_house:
        views = views[: cfg.views_per_house]
    raw = ds.reset_raw(house)  # a partial or outdated run: start this house from scratch
    materials = texture_lib.assign(scene, cfg.seed) if texture_lib is not None else None
    job = build_job(scene, views, cfg, raw.root, materials)
    job.settings_fingerprint, job.fingerprint = fingerprints
    job.inputs = inputs or {}
    job.future_root = str(Path(future).resolve())
    job.loader_warnings = scene.warnings.as_dict()
    write_json(raw.job, job.to_dict())
    return raw.job


def tail(path: Path, n: int = 3000) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - n))
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""


def default_workers() -> int:
    """One Blender process per 4 cores: Cycles scales well to 4 threads, and more processes overlap the
    single-threaded parts (start-up, import, writing)."""
    return max(1, (os.cpu_count() or 1) // 4)


@dataclass(frozen=True)
class Resume:
    """What a rerun may do to what OUT already holds (each off by default: refuse and say which option)."""

    retry_failed: bool = False  # render the houses failures.jsonl lists again
    rerender_changed: bool = False  # render again the houses made with other settings or inputs
    forget_missing: bool = False  # drop the houses whose files left --front


@dataclass
class Plan:
    """What a run will do with each selected house, decided before anything is touched."""

    todo: list[str] = field(default_factory=list)
    done: list[HouseResult] = field(default_factory=list)  # complete, same fingerprint: skipped
    failed: list[HouseResult] = field(default_factory=list)  # bad file names, failures not retried
    changed: list[str] = field(default_factory=list)  # complete but made with other settings or inputs
    not_houses: dict[str, str] = field(default_factory=dict)  # JSON files of --front that are no house: skipped


def _plan(ds: Dataset, uids: list[str], bad_names: dict[str, str], expected: dict[str, str | None],
          retry_failed: bool) -> Plan:
    plan = Plan(failed=[HouseResult(n, "failed", reason=r, stage="load") for n, r in bad_names.items()])
    failed_before = {f["house"]: f for f in failures.read(ds.failures)}
    if retry_failed:
        failures.forget(ds.failures, set(failed_before) & set(uids))
    for h in uids:
        raw = ds.raw(h)
        if raw.done.exists():
            why = raw.verify()
            same = why is None and expected[h] is not None and raw.read_done()["fingerprint"] == expected[h]
            if same:
                plan.done.append(HouseResult(h, "skipped", reason="already rendered with these settings"))
            elif why is None:
                plan.changed.append(h)
            else:
                log.warning("house %s: its raw output is not complete (%s); rendering it again", h, why)
                plan.todo.append(h)
        elif h in failed_before and not retry_failed:
            f = failed_before[h]
            plan.failed.append(HouseResult(h, "failed", stage="earlier", reason=f"failed in an earlier run "
                                           f"({f.get('stage')}: {f.get('reason', '')[:300]}); --retry-failed retries it"))
        else:
            plan.todo.append(h)
    return plan


def _stale_houses(ds: Dataset, settings_fp: str) -> list[str]:
    """Houses in OUT whose complete raw output was made with other settings."""
    if not ds.raw_root.is_dir():
        return []
    out = []
    for done in sorted(ds.raw_root.glob("*/DONE")):
        d = ds.raw(done.parent.name).read_done()
        if d is not None and d.get("settings_fingerprint") != settings_fp:
            out.append(done.parent.name)
    return out


def _settings_changed(ds: Dataset, settings: dict, houses: list[str], inputs: dict[str, dict]) -> SettingsChangedError:
    old = json.loads(ds.settings.read_text()).get("settings", {}) if ds.settings.exists() else {}
    diff = fingerprint.differences(old, settings) if old else []
    for h in houses if not diff else []:
        done = ds.raw(h).read_done() or {}
        diff += [f"house {h}: {x}" for x in changed_inputs(done.get("inputs") or {}, inputs.get(h, {}))]
    what = "; ".join(diff[:4]) if diff else "the house files, their models or their cameras changed"
    return SettingsChangedError(ds.root, "--out", f"{len(houses)} houses here (e.g. {houses[0]}) were rendered with "
                                f"other settings or inputs ({what}); --rerender-changed renders them again with the "
                                "new ones, or use another --out")


def render_houses(front: Path, future: Path, out: Path, cfg: RenderConfig, *, houses: list[str] | None = None,
                  cameras: Path | None = None, workers: int = 1, texture_lib=None,
                  progress: bool = True, sampler: Sampling | None = None,
                  executor: str = "local", ray_address: str | None = None,
                  resume: Resume | None = None) -> list[HouseResult]:
    """Render every selected house that is not complete with these settings. One result per house."""
    if workers < 1:
        raise ValueError(f"--workers: must be >= 1, got {workers}")
    if not Path(future).is_dir():
        raise InputError(future, "--future", "not a directory")
    ds = Dataset(Path(out))
    with OutLock(ds.root):
        run = _Run(ds, Path(front), Path(future), cfg, CameraFile(cameras) if cameras else None, texture_lib,
                   sampler)
        plan = run.plan(houses, resume or Resume())
        run.start(plan, workers, progress)
        try:
            if executor == "ray":
                _run_ray(run, ray_address)
            else:
                _run_local(run, workers)
        finally:
            run.bar.close()
            if run.sampled:
                write_sampled_cameras(ds, run.sampled, cfg)
        return sorted(run.results, key=lambda r: r.house)


@dataclass
class _Run:
    """One render run: what it was asked, its plan, and the hooks the executors call."""

    ds: Dataset
    front: Path
    future: Path
    cfg: RenderConfig
    cams: CameraFile | None
    texture_lib: object
    sampler: Sampling | None
    results: list[HouseResult] = field(default_factory=list)
    sampled: dict[str, list[View]] = field(default_factory=dict)
    queue: list[str] = field(default_factory=list)

    def __post_init__(self):
        settings = fingerprint.settings(self.cfg.output_settings(), self.texture_lib,
                                        self.sampler.config if self.sampler else None)
        self.settings = settings | {"sampler_force": self.sampled_always}
        self.settings_fp = fingerprint.digest(self.settings)
        self.expected: dict[str, str | None] = {}
        self.inputs: dict[str, dict] = {}  # house -> its inputs by content (recorded in its DONE)
        mi_path = self.future / "model_info.json"
        self.model_info = load_model_info(mi_path if mi_path.exists() else None)

    @property
    def sampled_always(self) -> bool:
        return bool(self.sampler and self.sampler.force)

    def views_of(self, h: str) -> list[View]:
        return self.cams.views(h) if self.cams is not None else []

    def _scan(self, uids: list[str], bad: dict[str, str], digests: InputDigests) -> tuple[list[str], dict[str, str]]:
        """(the houses, {file: why it is not a house}); unreadable files and wrong uids join `bad`."""
        good, not_houses = [], {}
        for h in uids:
            try:
                hf = digests.house(self.front / f"{h}.json")
            except NotAHouse as e:
                log.warning("%s", e)
                not_houses[f"{h}.json"] = str(e)
                continue
            except InputError as e:
                if e.field == "$.uid":  # a copy of another house, or a misnamed one: never a house of its own
                    bad[h] = str(e)
                else:  # unreadable: a damaged house, which fails when it is loaded and keeps its split slot
                    good.append(h)
                    self.expected[h] = None
                continue
            good.append(h)
            inputs = {"house": hf.digest, "models": digests.models(self.future, hf.jids, self.model_info)}
            try:
                inputs["views"] = "sampled" if self.sampled_always else fingerprint.views_digest(self.views_of(h))
                self.expected[h] = fingerprint.digest({"settings": self.settings_fp, **inputs})
            except InputError:
                self.expected[h] = None  # a bad camera entry: the house fails when it is loaded, with the reason
            self.inputs[h] = inputs
        return good, not_houses

    def _gone(self, uids: list[str], digests: InputDigests, forget_missing: bool) -> dict[str, str]:
        """{house OUT holds from an earlier run that is no longer a house of --front: why}."""
        known = read_json(self.ds.settings).get("houses", []) if self.ds.settings.exists() else []
        gone = {}
        for h in sorted(set(known) - set(uids)):
            path = self.front / f"{h}.json"
            try:
                digests.house(path)
            except NotAHouse as e:
                gone[h] = str(e)
            except InputError as e:
                if e.field == "$.uid" or not path.exists():
                    gone[h] = str(e)
        if gone and not forget_missing:
            h = next(iter(gone))
            raise InputError(self.front, "--front", f"{len(gone)} houses this OUT holds are no longer houses of "
                             f"this folder (e.g. {h}: {gone[h]}); restore them, or pass --forget-missing to remove "
                             "them from OUT")
        return gone

    def plan(self, houses, resume: Resume) -> Plan:
        """Decide every house before touching any; refuse a run that would mix settings in one OUT."""
        ds = self.ds
        digests = InputDigests(ds.input_digests)
        listed, bad_names = list_houses(self.front, houses)
        uids, not_houses = self._scan(listed, bad_names, digests)
        gone = self._gone(uids, digests, resume.forget_missing)
        plan = _plan(ds, uids, bad_names, self.expected, resume.retry_failed)
        plan.not_houses = not_houses
        stale = sorted(set(_stale_houses(ds, self.settings_fp)) | set(plan.changed))
        if stale and not resume.rerender_changed:
            raise _settings_changed(ds, self.settings, stale, self.inputs)
        for h in sorted(set(stale) - set(plan.changed)):
            log.warning("house %s keeps its older settings (it is not selected); post will refuse it until it is "
                        "rendered again", h)
        plan.todo = sorted(plan.todo + plan.changed)
        for h, why in gone.items():  # decided, nothing refused: now OUT may change
            log.warning("forgetting house %s (%s): its raw renders and dataset files are removed", h, why)
            ds.remove_house(h)
        failures.forget(ds.failures, set(gone))
        known = read_json(ds.settings).get("houses", []) if ds.settings.exists() else []
        ds.raw_root.mkdir(parents=True, exist_ok=True)
        write_json(ds.settings, {"fingerprint": self.settings_fp, "settings": self.settings,
                                 "houses": sorted((set(known) - set(gone)) | set(uids)),
                                 "future_root": str(self.future.resolve())}, indent=1)
        digests.save()
        for r in plan.failed:
            if r.stage == "load":  # bad file names: reported every run, recorded once
                failures.record_once(ds.failures, r.house, r.stage, r.reason)
        return plan

    def start(self, plan: Plan, workers: int, progress: bool) -> None:
        self.results = plan.done + plan.failed + [HouseResult(name, "not_a_house", reason=why, stage="load")
                                                  for name, why in plan.not_houses.items()]
        self.queue = list(plan.todo)
        self.threads = self.cfg.threads or max(1, (os.cpu_count() or 1) // workers)
        self.cfg_w = dataclasses.replace(self.cfg, threads=self.threads)
        total = 0 if self.sampled_always else sum(self._n_views(h) for h in plan.todo)
        self.bar = tqdm(total=total, unit="view", desc="render", disable=not progress or not plan.todo,
                        mininterval=1.0)

    def _n_views(self, h: str) -> int:
        try:
            return len(self.views_of(h)[: self.cfg.views_per_house or None])
        except InputError:
            return 0

    def next_job(self) -> tuple[str, Path] | None:
        """The next house whose job could be written; houses that fail to load are finished on the way."""
        while self.queue:
            h = self.queue.pop(0)
            job = self._prepare(h)
            if isinstance(job, HouseResult):
                self.finished(job)
            else:
                return h, job
        return None

    def _prepare(self, h: str) -> Path | HouseResult:
        try:
            views = self.views_of(h)
            job = prepare_job(h, self.front, self.future, self.model_info, views, self.cfg_w, self.ds,
                              self.texture_lib, self.sampler, self.sampled,
                              (self.settings_fp, self.expected.get(h) or ""), self.inputs.get(h))
        except (InputError, ValueError, OSError) as e:
            return HouseResult(h, "failed", reason=str(e), stage="load")
        except Exception as e:  # a bug or an input we did not foresee must still cost one house only
            log.exception("house %s: unexpected error while loading", h)
            return HouseResult(h, "failed", reason=f"unexpected {type(e).__name__}: {e}", stage="load")
        if h in self.sampled:  # a sampled house had no views counted in the total
            self.bar.total += len(self.sampled[h][: self.cfg.views_per_house or None])
            self.bar.refresh()
        return job

    def finished(self, res: HouseResult) -> None:
        if res.status == "failed":
            log_tail = tail(self.ds.raw(res.house).log) if res.stage == "render" else ""
            log.error("house %s failed (%s): %s", res.house, res.stage, res.reason)
            failures.record(self.ds.failures, res.house, res.stage, res.reason, log_tail)
        shutil.rmtree(self.ds.raw(res.house).root / INPUTS, ignore_errors=True)
        if self.sampler is not None and res.house in self.sampler.reports:
            res.sampler = self.sampler.reports[res.house]
        self.results.append(res)


def _run_local(run: _Run, workers: int) -> None:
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
                    run.ds.reset_raw(h.house, keep=("job.json", INPUTS))
                    running[slot] = _start(run, servers, slot, h.house, h.job, fresh_only=True)
                else:
                    run.finished(res)
    finally:
        for h in running.values():  # interrupted: leave no orphan Blender behind
            h.kill()
        for s in servers:
            if s is not None and s.alive:
                s.close()


def _start(run: _Run, servers: list, slot: int, house: str, job: Path,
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
            s.close() if s.running() else s.kill()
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


def ray_render_house(house: str, job: str, root: str, threads: int, timeout: float) -> dict:
    """One Ray task: one house in a fresh Blender process on whichever node runs the task. A retried task
    (after the loss of its node) starts the house from scratch."""
    ds = Dataset(Path(root))
    ds.reset_raw(house, keep=("job.json", INPUTS))
    return dataclasses.asdict(OneHouse(house, Path(job), ds, threads, timeout).wait())


def _run_ray(run: _Run, address: str | None) -> None:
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
        futures[task.remote(h, str(job), str(run.ds.root), run.threads, run.cfg.timeout_s)] = h
    while futures:
        done, _ = ray.wait(list(futures), num_returns=1)
        for f in done:
            h = futures.pop(f)
            try:
                res = HouseResult(**ray.get(f))
            except ray.exceptions.RayError as e:
                res = HouseResult(h, "failed", reason=f"Ray task failed: {type(e).__name__}: {str(e)[:500]}")
            run.bar.update(res.views)
            run.finished(res)


def write_sampled_cameras(ds: Dataset, sampled: dict[str, list[View]], cfg: RenderConfig) -> None:
    """OUT/camera_data.json in the official format, so the run can be repeated with --cameras."""
    data = json.loads(ds.cameras.read_text()) if ds.cameras.exists() else {}
    for house, vs in sampled.items():
        data = {k: v for k, v in data.items() if not re.fullmatch(rf"{re.escape(house)}_\d+\.jpg", k)}
        for v in vs:
            data[f"{house}_{v.index}.jpg"] = {"scene_file": f"{house}.json",
                                              "camera": v.as_official(cfg.width / cfg.height)}
    write_json(ds.cameras, dict(sorted(data.items())), indent=1)
