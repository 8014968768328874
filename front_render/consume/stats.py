"""`front-render stats OUT`: the dataset table of the seed paper, for this dataset."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from ..core import categories, records
from ..core.paths import SPLITS, Layout
from . import coco_stream

OCCLUSION_BINS = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]


def compute(out: Path) -> dict:
    """Streamed (coco_stream.py): a split of any size in the memory of its counters."""
    ds = Layout.pinned(out)
    res = {}
    for split in SPLITS:
        def stream(kind: str, key: str, split=split):
            cls = records.ImageEntry if key == "images" else records.ANNOTATION_RECORDS[kind]
            return coco_stream.checked(ds.annotations(kind, split), key, cls)

        houses, images, in_3d = set(), 0, {}
        for im in stream("instances", "images"):
            houses.add(im["house_uid"])
            images += 1
            if isinstance(im.get("volume"), dict):
                in_3d[im["id"]] = len(im["volume"]["things"])
        per_cat: Counter[str] = Counter()
        in_2d: Counter[int] = Counter()
        models, things, usable, boundary = set(), 0, 0, 0
        for a in stream("instances", "annotations"):
            in_2d[a["image_id"]] += 1
            per_cat[categories.BY_ID[a["category_id"]].name] += 1
            models.add(a["jid"])
            things, usable, boundary = things + 1, usable + records.usable_for_shape(a), boundary + bool(a["boundary"])
        hist, _ = np.histogram([a["occlude_rate"] for a in stream("amodal", "annotations")], bins=OCCLUSION_BINS)
        res[split] = {
            "houses": len(houses),
            "images": images,
            "panoptic_segments": sum(len(a["segments_info"]) for a in stream("panoptic", "annotations")),
            "thing_instances": things,
            "usable_for_shape": usable,
            "unique_models": len(models),
            "thing_categories_present": len(per_cat),
            "per_category": dict(sorted(per_cat.items(), key=lambda kv: -kv[1])),
            "boundary_fraction": round(boundary / things, 4) if things else 0.0,
            "occlusion_histogram": {"bins": OCCLUSION_BINS, "counts": hist.tolist()},
        }
        if in_3d:  # PAN3D's loader drops a frame whose 2D and 3D instance counts differ (their README)
            res[split]["pan3d_frames_dropped"] = sum(n != in_2d[i] for i, n in in_3d.items())
    return res


def format_table(s: dict) -> str:
    splits = list(s)
    rows = ["images", "houses", "panoptic_segments", "thing_instances", "usable_for_shape", "unique_models",
            "thing_categories_present", "boundary_fraction"]
    rows += [r for r in ("pan3d_frames_dropped",) if all(r in s[sp] for sp in splits)]
    lines = [f"{'':<26}" + "".join(f"{sp:>12}" for sp in splits)]
    lines += [f"{r:<26}" + "".join(f"{s[sp][r]:>12}" for sp in splits) for r in rows]
    lines.append("per category (instances):")
    names = sorted({n for sp in splits for n in s[sp]["per_category"]})
    lines += [f"  {n[:40]:<40}" + "".join(f"{s[sp]['per_category'].get(n, 0):>8}" for sp in splits) for n in names]
    lines.append("occlusion rate histogram (0-1, 10 bins):")
    lines += [f"  {sp:<6} " + " ".join(f"{c:>4}" for c in s[sp]["occlusion_histogram"]["counts"]) for sp in splits]
    return "\n".join(lines)
