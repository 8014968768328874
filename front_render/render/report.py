"""OUT/run_report.json: what a run did, machine-readable (houses, views, instances, time, memory)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from ..core.atomic import write_json
from ..core.paths import Layout
from .workers import STATUSES

STAGES = ("build", "beauty", "id_pass")  # the worker's timing_s keys (raw_contract.Timing)


def stage_seconds(results) -> dict[str, float]:
    """Worker seconds per stage, summed over houses."""
    return {k: sum(r.timing.get(k, 0.0) for r in results) for k in STAGES}


def write_run_report(out: Path, results, render_s: float, post_summary: dict | None = None,
                     post_s: float = 0.0, run_warnings=()) -> dict:
    ok = [r for r in results if r.status == "ok"]
    views = sum(r.views for r in ok)
    stages = stage_seconds(ok) | {"post": post_s}
    report = {
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "houses": {s: sum(r.status == s for r in results) for s in STATUSES},
        "views_rendered": views,
        "wall_s": round(render_s + post_s, 3),
        "render_wall_s": round(render_s, 3),
        "views_per_minute": round(views / render_s * 60, 3) if render_s > 0 and views else 0.0,
        "stage_s": {k: round(v, 3) for k, v in stages.items()},
        "failed": [{"house": r.house, "stage": r.stage, "reason": r.reason} for r in results if r.status == "failed"],
        "warnings": list(run_warnings) + [f"{r.house}: {w}" for r in results for w in r.warnings],
        "per_house": [dataclasses.asdict(r) for r in results],
    }
    if post_summary:
        report["dataset"] = post_summary["counts"]
        report["instances"] = sum(c["instances"] for c in post_summary["counts"].values())
        report["post_failed"] = post_summary["failed"]
        report["post_errors"] = post_summary["errors"]
    write_json(Layout(Path(out)).run_report, report, indent=1)
    return report
