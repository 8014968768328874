"""The post-processor (pure Python): raw renders -> the dataset of docs/output_contract.md.

Two phases so it scales and stays idempotent: each house becomes a shard (convert.py: its per-view
files plus a JSON of its annotations with local ids) as soon as it is processed, houses in parallel;
one merge at the end (merge.py) decides what only the whole dataset can and writes the annotation
files once. Splits come from splits.py.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from tqdm import tqdm

from ..core import failures
from ..core.config import output_settings
from ..core.errors import FrontRenderError, InputError, SettingsChangedError
from ..core.jsonio import read_json
from ..core.lock import OutLock, ensure_held
from ..core.paths import Layout, NotADatasetError
from ..core.pools import spawn_pool
from ..core.raw_contract import RenderedHouse
from .convert import process_house
from .merge import ShardSummary, merge
from .splits import SplitOptions, assign_splits

log = logging.getLogger(__name__)


def _resolved_config(metas: dict[str, RenderedHouse], future_root: str | None) -> dict:
    """The one render config of every house, plus the absolute 3D-FUTURE root the `model` paths are
    relative to: the last render's (settings.json), since house fingerprints cover the models' bytes and a
    moved root holds the same models; else the one the houses recorded. Houses that differ in anything
    their output depends on are an error."""
    configs: dict[str, list[str]] = {}
    for h, m in metas.items():
        key = [output_settings(m.config.as_dict()), future_root or m.future_root]
        configs.setdefault(json.dumps(key, sort_keys=True), []).append(h)
    if len(configs) > 1:
        a, b = (hs[0] for hs in list(configs.values())[:2])
        raise SettingsChangedError(f"raw/{a}/meta.json", "config", f"differs from raw/{b}/meta.json (other settings "
                                   "or 3D-FUTURE root); render them again with the same settings")
    first = next(iter(metas.values()), None)
    return dict(first.config.as_dict(), future_root=future_root or first.future_root) if first else {}


def _universe(ds: Layout) -> tuple[list[str], str | None, str | None]:
    """Every house OUT was asked to hold (recorded by the render stage), the settings fingerprint and
    the 3D-FUTURE root of the last render."""
    if ds.settings.exists():
        s = read_json(ds.settings)
        if isinstance(s, dict) and isinstance(s.get("houses"), list):
            return sorted(s["houses"]), s.get("fingerprint"), s.get("future_root")
        raise InputError(ds.settings, "$.houses", "expected a list of house uids")
    return sorted(p.name for p in ds.raw_root.iterdir() if p.is_dir()), None, None


def run_post(out: Path, opt: SplitOptions, progress: bool = True) -> dict:
    ds = Layout(Path(out))
    if not ds.raw_root.is_dir():
        raise NotADatasetError(f"{ds.root}: no render output here (no raw/ folder); check the path, or render "
                               "first with `front-render render` / `build`")
    with OutLock(ds.root):
        return _post_locked(ds, opt, progress)


class HousePostError(FrontRenderError):
    """One house could not be turned into dataset files; the others go on."""


def _shard_job(job: tuple) -> tuple[str, ShardSummary | HousePostError]:
    """One house in a post worker: its shard's summary (the shard stays on disk: merge reads it again), or
    the error (an unforeseen one included) as a value, since it crosses the process boundary and must not
    stop the pool's other houses."""
    root, house, split, future_root, post_outputs = job
    try:
        return house, ShardSummary.of(process_house(Layout(Path(root)), house, split, future_root, post_outputs))
    except Exception as e:
        return house, HousePostError(f"{type(e).__name__}: {e}")


def _shards(jobs: list, workers: int):
    """Houses are independent: with several, post spreads them over processes (spawned, so no
    inherited threads or locks)."""
    if workers <= 1 or len(jobs) <= 1:
        yield from map(_shard_job, jobs)
        return
    with spawn_pool(min(workers, len(jobs))) as pool:
        yield from pool.imap_unordered(_shard_job, jobs)


def _post_locked(ds: Layout, opt: SplitOptions, progress: bool) -> dict:
    houses, settings_fp, future_root = _universe(ds)
    splits = assign_splits(houses, opt)
    sharded = {p.stem for p in ds.shards_root.glob("*.json")} if ds.shards_root.is_dir() else set()
    for h in sorted((set(houses) | sharded) - set(splits)):  # left out (--splits-subset) or forgotten: their
        ds.shard(h).unlink(missing_ok=True)  # per-view files go once a set without them is published
    earlier = {f["house"]: f for f in failures.read(ds.failures)}
    missing, ready = [], []
    for h in sorted(splits):
        why = ds.raw(h).verify()
        if why is None:
            ready.append(h)
        else:
            if h in earlier:
                why = f"{earlier[h].get('stage')} failed: {earlier[h].get('reason', '')[:200]}"
            missing.append({"house": h, "reason": f"no complete render ({why})"})
    mixed = [h for h in ready if settings_fp and (ds.raw(h).read_done() or {}).get("settings_fingerprint") != settings_fp]
    if mixed:
        raise SettingsChangedError(ds.root, "raw/", f"{len(mixed)} houses (e.g. {mixed[0]}) were rendered with "
                                   "other settings than the rest; render them again with --rerender-changed, or "
                                   "leave them out with --splits")
    config = _resolved_config({h: RenderedHouse.load(ds.raw(h).meta) for h in ready}, future_root)
    shards, failed = [], list(missing)
    jobs = [(str(ds.root), h, splits[h], config["future_root"], opt.post_outputs()) for h in ready]
    for house, shard in tqdm(_shards(jobs, opt.workers), total=len(jobs), desc="post", unit="house",
                             disable=not progress):
        ensure_held(ds.root)
        if isinstance(shard, HousePostError):  # one bad house never stops the dataset
            log.error("post %s: %s", house, shard)
            failures.record(ds.failures, house, "post", str(shard))
            failed.append({"house": house, "reason": f"post failed: {shard}; `render --retry-failed` (or build) "
                           "renders it again"})
        else:
            shards.append(shard)
    if done_post := {s.house for s in shards if earlier.get(s.house, {}).get("stage") == "post"}:
        failures.forget(ds.failures, done_post)  # post reads them now: no longer failures
    ensure_held(ds.root)
    summary = merge(ds, shards, opt, config, settings_fp)
    summary["failed"] = failed
    summary["errors"] = _empty_splits(summary, splits, failed, opt)
    return summary


def _empty_splits(summary: dict, splits: dict[str, str], failed: list[dict], opt: SplitOptions) -> list[str]:
    """A split that was given houses and holds no image is a failure (it hides lost renders), unless
    --allow-empty-split; a dataset without any image always is."""
    counts = summary["counts"]
    if not any(c["images"] for c in counts.values()):
        return ["the dataset has no image: no view shows a centred thing with a valid model (are the 3D-FUTURE "
                "models there? --keep-empty keeps such views)"]
    out = []
    for sp, c in counts.items():
        houses = sorted(h for h, s in splits.items() if s == sp)
        if c["images"] or not houses or opt.allow_empty_split:
            continue
        lost = [f["house"] for f in failed if splits.get(f["house"]) == sp]
        out.append(f"split {sp} has no image: its {len(houses)} houses ({', '.join(houses[:3])}) gave {c['dropped']} "
                   f"views without a usable thing and {len(lost)} failed houses; --allow-empty-split publishes it "
                   "anyway")
    return out
