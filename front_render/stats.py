"""`front-render stats OUT`: the dataset table of the seed paper, for this dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import categories, records
from .jsonio import read_json
from .paths import SPLITS, Layout

OCCLUSION_BINS = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]


def compute(out: Path) -> dict:
    ds = Layout(Path(out))
    res = {}
    for split in SPLITS:
        p = ds.annotations("instances", split)
        if not p.exists():
            continue
        inst = read_json(p)
        amod = ds.load("amodal", split)
        pan = ds.load("panoptic", split)
        anns = inst["annotations"]
        per_cat: dict[str, int] = {}
        for a in anns:
            name = categories.BY_ID[a["category_id"]].name
            per_cat[name] = per_cat.get(name, 0) + 1
        occl = [a["occlude_rate"] for a in amod["annotations"]]
        hist, _ = np.histogram(occl, bins=OCCLUSION_BINS)
        res[split] = {
            "houses": len({im["house_uid"] for im in inst["images"]}),
            "images": len(inst["images"]),
            "panoptic_segments": sum(len(a["segments_info"]) for a in pan["annotations"]),
            "thing_instances": len(anns),
            "usable_for_shape": sum(1 for a in anns if records.usable_for_shape(a)),
            "unique_models": len({a["jid"] for a in anns}),
            "thing_categories_present": len(per_cat),
            "per_category": dict(sorted(per_cat.items(), key=lambda kv: -kv[1])),
            "boundary_fraction": round(float(np.mean([a["boundary"] for a in anns])) if anns else 0.0, 4),
            "occlusion_histogram": {"bins": OCCLUSION_BINS, "counts": hist.tolist()},
        }
    return res


def format_table(s: dict) -> str:
    rows = ["images", "houses", "panoptic_segments", "thing_instances", "usable_for_shape", "unique_models",
            "thing_categories_present", "boundary_fraction"]
    splits = list(s)
    lines = [f"{'':<26}" + "".join(f"{sp:>12}" for sp in splits)]
    lines += [f"{r:<26}" + "".join(f"{s[sp][r]:>12}" for sp in splits) for r in rows]
    lines.append("per category (instances):")
    names = sorted({n for sp in splits for n in s[sp]["per_category"]})
    lines += [f"  {n[:40]:<40}" + "".join(f"{s[sp]['per_category'].get(n, 0):>8}" for sp in splits) for n in names]
    lines.append("occlusion rate histogram (0-1, 10 bins):")
    lines += [f"  {sp:<6} " + " ".join(f"{c:>4}" for c in s[sp]["occlusion_histogram"]["counts"]) for sp in splits]
    return "\n".join(lines)
