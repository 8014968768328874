"""What the one immutable version costs: the share of post's and validate's time spent on the manifest (per-view
file digests, the version's checks, the sweep of replaced files), on comparing annotations with their shards,
and the bounded JSON stream beside ijson's own, on the full-size simulation of bench/scale.py (synthetic houses
at 3D-FRONT's counts, 320x240) and on the sample houses built by tests/fake_worker.py.

    python bench/version_cost.py --houses 100        # writes bench/results/version_cost.json

Shares come from one profiled run (cProfile's cumulative time of the new functions over the command's), so
a busy machine slows both alike; the seconds themselves are upper bounds.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

import scale  # noqa: E402

from front_render.core.atomic import write_json  # noqa: E402

# file_record is counted only where the version calls it (the digests of what convert writes and of the set;
# the raw renders' checksums in DONE predate it)
POST_PARTS = ("raw_contract.py:file_record<convert.py,publish.py",  # convert.py: _shard_ok and process_house "paths.py:sweep_view_files", "publish.py:_damage",
              "publish.py:_retire", "versions.py:manifest_bytes", "versions.py:check_set")
VALIDATE_PARTS = ("version_check.py:manifest_files", "version_check.py:compare", "version_check.py:view",
                  "version_check.py:older_views", "versions.py:check_set", "coco_stream.py:_scan")


def _profiled(fn) -> tuple[float, pstats.Stats]:
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.runcall(fn)
    return time.perf_counter() - t, pstats.Stats(prof)


def _cumulative(stats: pstats.Stats, parts: tuple[str, ...]) -> dict[str, float]:
    out = dict.fromkeys(parts, 0.0)
    for part in parts:
        key, _, callers = part.partition("<")
        for (file, _, name), (_, _, _, ct, by) in stats.stats.items():  # type: ignore[attr-defined]
            if f"{Path(file).name}:{name}" != key:
                continue
            if not callers:
                out[part] += ct
            else:
                out[part] += sum(c[3] for (f, _, _), c in by.items() if Path(f).name in callers.split(","))
    return out


def _row(what: str, total: float, parts: dict[str, float]) -> dict:
    spent = sum(parts.values())
    return {"step": what, "s": round(total, 3), "new_checks_s": round(spent, 3),
            "share": round(spent / total, 4) if total else 0.0, "parts": {k: round(v, 3) for k, v in parts.items()}}


def full_size(work: Path, houses: int) -> list[dict]:
    from front_render.consume.validate import validate

    out = work / f"h{houses}"
    shutil.rmtree(out, ignore_errors=True)
    scale.make(out, houses)
    t, st = _profiled(lambda: scale.post(out))
    rows = [_row(f"post (merge), {houses} houses", t, _cumulative(st, POST_PARTS))]
    t, st = _profiled(lambda: validate(out))
    rows.append(_row(f"validate, {houses} houses", t, _cumulative(st, VALIDATE_PARTS)))
    rows.append(_stream(out / "annotations" / "instances_train.json"))
    shutil.rmtree(out)
    return rows


def _stream(path: Path) -> dict:
    """The bounded stream (nesting and string lengths checked) against ijson alone, on one annotation file."""
    import ijson

    from front_render.consume import coco_stream

    t = time.perf_counter()
    with open(path, "rb") as f:
        n = sum(1 for _ in ijson.items(f, "annotations.item", use_float=True))
    plain = time.perf_counter() - t
    t = time.perf_counter()
    m = sum(1 for _ in coco_stream.items(path, "annotations"))
    bounded = time.perf_counter() - t
    assert n == m
    return {"step": f"stream {path.name} ({path.stat().st_size / 1e6:.0f} MB, {n} records)", "ijson_s": round(plain, 3),
            "bounded_s": round(bounded, 3), "ratio": round(bounded / plain, 2)}


def sample(work: Path) -> list[dict]:
    """Post from the raw renders (every house converted) and validate, on the fake worker's sample build."""
    from front_render.cli import main
    from front_render.consume.validate import validate
    from front_render.render import workers
    from front_render.sample.sample_houses import generate

    sys.path.insert(0, str(REPO / "tests"))
    root = work / "sample"
    shutil.rmtree(root, ignore_errors=True)
    generate(root / "in", n_houses=3, seed=0)
    workers.WORKER = REPO / "tests" / "fake_worker.py"
    s, out = root / "in", root / "ds"
    assert main(["build", "--front", str(s / "3D-FRONT"), "--future", str(s / "3D-FUTURE-model"), "--cameras",
                 str(s / "camera_data.json"), "--out", str(out), "--resolution", "320x240", "--samples", "1",
                 "--views-per-house", "6", "--post-workers", "1"]) == 0
    shutil.rmtree(out / "shards")
    t, st = _profiled(lambda: main(["post", str(out), "--post-workers", "1"]))
    rows = [_row("post from raw, 3 sample houses x 6 views at 320x240", t, _cumulative(st, POST_PARTS))]
    t, st = _profiled(lambda: main(["post", str(out), "--post-workers", "1"]))  # every shard reused: each file
    rows.append(_row("post again (shards reused: every per-view file hashed)", t, _cumulative(st, POST_PARTS)))
    t, st = _profiled(lambda: validate(out))
    rows.append(_row("validate, the same", t, _cumulative(st, VALIDATE_PARTS)))
    shutil.rmtree(root)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--houses", type=int, default=100)
    ap.add_argument("--work", type=Path, default=Path("/tmp/front-render-version-cost"))
    a = ap.parse_args()
    rows = sample(a.work) + full_size(a.work, a.houses)
    for r in rows:
        print(json.dumps(r))
    write_json(REPO / "bench" / "results" / "version_cost.json",
               {"command": f"python bench/version_cost.py --houses {a.houses}", "rows": rows}, indent=1)


if __name__ == "__main__":
    main()
