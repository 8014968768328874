"""What content fingerprints and DONE checksums cost per house, against that house's render time.

Run after a render of real-sized houses (`make bench` builds them; any OUT works):
    python bench/integrity_cost.py --data data/bench --out OUT
Per house: hashing its inputs with a cold and a warm digest cache (the planning step), the worker's
checksums of its raw files, and a resume's / post's verification of them, each as a fraction of the
house's render seconds (run_report.json). Writes bench/results/integrity_cost.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from front_render.core.paths import Layout  # noqa: E402
from front_render.core.raw_contract import file_record  # noqa: E402
from front_render.load.front3d import load_model_info  # noqa: E402
from front_render.load.house_inputs import InputDigests  # noqa: E402


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def house_costs(data: Path, ds: Layout, house: str, render_s: float, model_info: dict) -> dict:
    front, future = data / "3D-FRONT", data / "3D-FUTURE-model"
    warm = InputDigests()

    def hash_inputs(d: InputDigests) -> None:
        hf = d.house(front / f"{house}.json")
        d.models(future, hf.jids, model_info)

    cold_s = _timed(lambda: hash_inputs(warm))
    hashed_mb = warm.hashed_bytes / 1e6
    warm_s = _timed(lambda: hash_inputs(warm))
    raw = ds.raw(house)
    names = list(raw.read_done()["files"])
    checksum_s = _timed(lambda: [file_record(raw.root / n) for n in names])
    verify_s = _timed(lambda: raw.verify())
    raw_mb = sum((raw.root / n).stat().st_size for n in names) / 1e6
    total = cold_s + checksum_s + 2 * verify_s  # a first run: plan, worker, post (resume adds one verify)
    return {"house": house, "render_s": round(render_s, 2), "inputs_mb": round(hashed_mb, 1),
            "raw_mb": round(raw_mb, 1), "digest_cold_s": round(cold_s, 4), "digest_warm_s": round(warm_s, 4),
            "checksum_s": round(checksum_s, 4), "verify_s": round(verify_s, 4),
            "first_run_fraction": round(total / render_s, 5)}


def run() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    ds = Layout(a.out)
    report = json.loads(ds.run_report.read_text())
    model_info = load_model_info(a.data / "3D-FUTURE-model" / "model_info.json")
    rows = [house_costs(a.data, ds, r["house"], r["seconds"], model_info) for r in report["per_house"]
            if r["status"] == "ok"]
    for r in rows:
        print(json.dumps(r))
    out = {"command": "python " + " ".join(sys.argv), "rows": rows,
           "max_first_run_fraction": max(r["first_run_fraction"] for r in rows)}
    (REPO / "bench" / "results" / "integrity_cost.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"worst house: {out['max_first_run_fraction']:.3%} of its render time")


if __name__ == "__main__":
    run()
