"""3D-FRONT's full scale, simulated: post's merge, validate, the reader and the WebDataset export on
synthetic houses at the real counts (6,813 houses, 20 views, 10-15 things per view, 320x240).

    python bench/scale.py [--houses 25,100,400,1600,6813] [--validate-max 6813] [--export-max 1600] [--work DIR]

Each synthetic house is a shard in the worker-to-post contract (convert.py's), built from 20 template
views drawn here in pure Python: things are boxes at depths in front of a wall and a floor, their modal
masks what a painter's algorithm leaves visible, their amodal masks the whole box; every per-view file
(JPEG, depth and layout depth EXRs, depth PNG, panoptic PNGs) is written once by the product's writers
and hard-linked into every house, so validate reads real files of the real size. Models are drawn from
a pool of 16,563 ids (3D-FUTURE's count), so train and test share models as the real split does.
What is measured, each in its own process (seconds, peak RSS):
- post: every house's shard read back (what post does for a rendered house whose shard is current) and
  the streamed merge that publishes the annotation set; rendering and per-house conversion are not
  included (per view, in bench/results/render.json; houses are independent there);
- validate (houses <= --validate-max; its pose check needs the models, which synthetic houses lack);
- the reader: FrontPanoptic3D(OUT, "train") index time (every record held, for random access) and
  iter_split(OUT, "train") (streamed, one image at a time);
- stats and report (streamed like validate);
- export --format webdataset (houses <= --export-max: its tar shards are real bytes, 0.68 MB per view);
- the annotation files' sizes.
Writes bench/results/scale.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from front_render.consume import coco_stream  # noqa: E402
from front_render.core import categories, masks  # noqa: E402
from front_render.core.atomic import write_json  # noqa: E402
from front_render.core.config import RenderConfig  # noqa: E402
from front_render.core.image_files import save_depth, save_gray, save_jpeg, save_panoptic  # noqa: E402
from front_render.core.paths import Layout, stem  # noqa: E402
from front_render.core.raw_contract import file_record  # noqa: E402
from front_render.core.shard import VERSION as SHARD_VERSION  # noqa: E402
from front_render.post.splits import SplitOptions, assign_splits  # noqa: E402

W, H, VIEWS, MODELS = 320, 240, 20, 16563
F = 277.13  # PAN3D's focal length at 320x240
THINGS = categories.THING_IDS


def _layout(rng) -> tuple[np.ndarray, np.ndarray]:
    """Wall above a horizon, floor below it coming closer towards the bottom: depth and class."""
    wall, horizon = rng.uniform(3.5, 6.5), int(H * rng.uniform(0.45, 0.65))
    v = np.arange(H, dtype=np.float32)[:, None]
    t = np.clip((v - horizon) / max(H - horizon, 1), 0, 1)
    depth = np.broadcast_to(wall * (1 - t) + 0.9 * t, (H, W)).astype(np.float32)
    cls = np.where(v < horizon, categories.WALL, categories.FLOOR) * np.ones((1, W), int)
    return depth.copy(), cls


def _things(rng, layout: np.ndarray):
    n = int(rng.integers(10, 16))
    boxes = []
    for _ in range(n):
        w, h = rng.integers(12, 120, 2)
        u0, v0 = int(rng.integers(-w // 3, W - 2 * w // 3)), int(rng.integers(-h // 3, H - 2 * h // 3))
        cut = (slice(max(v0, 0), min(v0 + h, H)), slice(max(u0, 0), min(u0 + w, W)))
        z = float(rng.uniform(0.8, max(0.85, 0.9 * float(layout[cut].min()))))
        boxes.append((z, u0, v0, int(w), int(h), cut))
    return sorted(boxes, key=lambda b: -b[0])  # far first: nearer ones paint over them


def _instance(k: int, box, modal: np.ndarray, full: np.ndarray, rng) -> dict:
    z, u0, v0, w, h, _ = box
    x, y = (u0 + w / 2 - (W - 1) / 2) * z / F, (v0 + h / 2 - (H - 1) / 2) * z / F
    sx, sy, sz = w * z / F, h * z / F, float(rng.uniform(0.3, 1.2))
    corners = [[x + a * sx / 2, y + b * sy / 2, z + c * sz / 2] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]
    occl = full & ~modal
    return {"pass_index": k, "instance_key": f"room/furniture/{k:03d}", "category_id": int(rng.choice(THINGS)),
            "jid": "", "model": "", "segmentation": masks.encode(modal), "area": int(modal.sum()),
            "bbox": masks.bbox(modal), "amodal_segmentation": masks.encode(full), "amodal_area": int(full.sum()),
            "amodal_bbox": masks.bbox(full), "invisible_mask": masks.encode(occl),
            "occlude_rate": round(int(occl.sum()) / max(int(full.sum()), 1), 6), "scale": [1.0, 1.0, 1.0],
            "object_to_camera": [[1.0, 0, 0, x], [0, 1.0, 0, y], [0, 0, 1.0, z], [0, 0, 0, 1.0]],
            "bbox3d": np.round(corners, 6).tolist(), "z_center": round(z, 6), "depth_extent": round(sz, 6),
            "boundary": bool(u0 < 0 or v0 < 0 or u0 + w > W or v0 + h > H)}


def template_view(ds: Layout, split: str, s: str, rng) -> dict:
    """One view's files under `ds` and its shard entry (without jids: each house draws its own)."""
    layout, cls = _layout(rng)
    depth, index = layout.copy(), np.zeros((H, W), np.uint32)
    boxes = _things(rng, layout)
    for k, (z, *_, cut) in enumerate(boxes, start=1):
        depth[cut], index[cut] = z, k
    rgb = np.zeros((H, W, 3), np.float32)
    for cid in (categories.WALL, categories.FLOOR):
        rgb[(cls == cid) & (index == 0)] = categories.BY_ID[cid].color
    instances = []
    for k, box in enumerate(boxes, start=1):
        modal = index == k
        rgb[modal] = rng.uniform(40, 230, 3)
        if modal.any():  # convert keeps visible things only
            full = np.zeros((H, W), bool)
            full[box[5]] = True
            instances.append(_instance(k, box, modal, full, rng))
    rgb = np.clip(rgb * (0.6 + 0.4 * (1 - depth / 7.0))[..., None] + rng.normal(0, 6, rgb.shape), 0, 255)
    pan = np.where(index > 0, index, categories.STUFF_PASS_BASE + cls).astype(np.uint32)
    sem = np.where(index > 0, 0, np.vectorize(categories.stuff_index)(cls)).astype(np.uint8)
    stuff = [{"id": categories.STUFF_PASS_BASE + c, "category_id": c, "area": int(m.sum()), "bbox": masks.bbox(m)}
             for c in (categories.WALL, categories.FLOOR) if (m := (pan == categories.STUFF_PASS_BASE + c)).any()]
    save_jpeg(rgb.astype(np.uint8), ds.path("images", split, s))
    save_depth(depth, ds.path("depth", split, s), ds.path("depth_mm", split, s))
    save_depth(layout, ds.path("layout_depth", split, s))
    save_panoptic(pan, ds.path("panoptic", split, s))
    save_gray(sem, ds.path("panoptic_stuff", split, s))
    K = [[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]]
    eye = np.eye(4).tolist()
    return {"stem": s, "house_uid": "", "view_index": 0, "width": W, "height": H, "K": K, "world_to_camera": eye,
            "camera_to_world": eye, "near": 0.1, "far": 100.0, "instances": instances, "stuff": stuff,
            "optional": [], "lighting": {"mode": "camera", "exposure": round(float(rng.uniform(0.5, 2)), 6),
                                         "white": 4.0, "middle_grey": 0.18}}


def make(out: Path, houses: int, seed: int = 0) -> None:
    """OUT with `houses` synthetic houses: shards, per-view files (hard links to the templates), settings."""
    ds, rng = Layout(out), np.random.default_rng(seed)
    uids = [f"{i:08x}-0000-4000-8000-{i:012x}" for i in range(houses)]
    splits = assign_splits(uids, SplitOptions())
    tpl = Layout(out / ".templates")
    views = [template_view(tpl, "t", f"view_{v}", rng) for v in range(VIEWS)]
    records = [{k: file_record(tpl.path(k, "t", view["stem"])) for k in ds.VIEW_KINDS} for view in views]
    for uid in uids:
        images = []
        for v, view in enumerate(views):
            s = stem(uid, v)
            for kind in ds.VIEW_KINDS:
                dst = ds.path(kind, splits[uid], s)
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.link(tpl.path(kind, "t", view["stem"]), dst)
            jids = [f"model-{int(j):05d}" for j in rng.integers(0, MODELS, len(view["instances"]))]
            images.append({**view, "stem": s, "house_uid": uid, "view_index": v,
                           "instances": [{**i, "jid": j, "model": f"{j}/raw_model.obj"}
                                         for i, j in zip(view["instances"], jids, strict=True)],
                           "files": records[v]})
        write_json(ds.shard(uid), {"version": SHARD_VERSION, "house": uid, "split": splits[uid], "fingerprint": None,
                                   "images": images})
    write_json(ds.settings, {"houses": uids, "fingerprint": None, "future_root": None})
    shutil.rmtree(out / ".templates")


def post(out: Path, keep_empty: int = 1) -> None:
    """What post does once every house is rendered and its shard current: read the shards, merge. Views
    are kept even without a usable thing (`keep_empty`): models drawn uniformly from 16,563 leave almost
    none valid on the train side at full size (the test houses show nearly every model), and the point
    here is the dataset's full size."""
    from front_render.core.lock import OutLock
    from front_render.core.shard import Shard
    from front_render.post.merge import ShardSummary, merge

    ds = Layout(out)
    houses = json.loads(ds.settings.read_text())["houses"]
    config = RenderConfig(width=W, height=H).as_dict() | {"future_root": None, "exposure": "auto"}
    with OutLock(out):
        summaries = [ShardSummary.of(Shard.read(ds.shard(h))) for h in houses]
        merge(ds, summaries, SplitOptions(keep_empty=bool(keep_empty)), config, None)


def validate(out: Path) -> None:
    from front_render.consume.validate import validate as run

    rep = run(out)
    assert rep.ok, {k: v for k, v in rep.as_dict().items() if v["failed"]}


def reader(out: Path) -> None:
    from front_render.consume.dataset import FrontPanoptic3D

    d = FrontPanoptic3D(out, "train")
    assert len(d) and d[len(d) - 1].instances


def reader_stream(out: Path) -> None:
    from front_render.consume.dataset import iter_split

    assert sum(len(r.instances) for r in iter_split(out, "train"))


def export(out: Path) -> None:
    from front_render.export.webdataset_export import export_webdataset

    export_webdataset(out, progress=False)


def report(out: Path) -> None:
    from front_render.consume.dataset_report import write_report
    from front_render.consume.stats import compute

    assert compute(out)["train"]["thing_instances"]
    write_report(out)


STEPS = {"make": make, "post": post, "validate": validate, "reader": reader, "reader_stream": reader_stream,
         "report": report, "export": export}


MEMORY_LIMIT_GB = 16  # each step's address space: past it, a step fails with MemoryError (recorded), never the machine


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_GB << 30, MEMORY_LIMIT_GB << 30))


def measure(step: str, out: Path, *args: str) -> dict:
    """One step in a fresh process: its wall seconds and peak resident memory."""
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--step", step, str(out), *args], capture_output=True, text=True,
                          preexec_fn=_limit)
    secs = time.perf_counter() - t
    if proc.returncode and "MemoryError" in proc.stderr:
        return {"s": round(secs, 2), "failed": f"MemoryError: over the {MEMORY_LIMIT_GB} GB limit"}
    if proc.returncode:
        raise SystemExit(f"{step} on {out}: {proc.stderr[-2000:]}")
    return {"s": round(secs, 2), "peak_rss_gb": round(json.loads(proc.stdout.splitlines()[-1])["rss_kb"] / 2**20, 3)}


def _sizes(out: Path) -> dict:
    ann = sorted((out / "annotations").glob("*.json"))
    return {"annotations_gb": round(sum(p.stat().st_size for p in ann) / 1e9, 3),
            "instances_train_gb": round((out / "annotations" / "instances_train.json").stat().st_size / 1e9, 3),
            "shards_gb": round(sum(p.stat().st_size for p in (out / "shards").glob("*.json")) / 1e9, 3)}


def run() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--houses", default="25,100,400,1600,6813")
    ap.add_argument("--validate-max", type=int, default=6813)
    ap.add_argument("--export-max", type=int, default=1600, help="the WebDataset export takes 0.68 MB per view")
    ap.add_argument("--work", type=Path, default=Path("/tmp/front-render-scale"))
    ap.add_argument("--step", choices=STEPS)
    ap.add_argument("args", nargs="*")
    a = ap.parse_args()
    if a.step:  # the child: one step, then its peak memory on the last line
        STEPS[a.step](Path(a.args[0]), *map(int, a.args[1:]))
        print(json.dumps({"rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
        return
    for n in map(int, a.houses.split(",")):
        out = a.work / f"h{n}"
        shutil.rmtree(out, ignore_errors=True)
        row = {"houses": n, "views": n * VIEWS, "keep_empty": True, "make": measure("make", out, str(n)),
               "post": measure("post", out)}
        test = out / "annotations" / "instances_test.json"
        images, things = (sum(1 for _ in coco_stream.items(test, key)) for key in ("images", "annotations"))
        row["things_per_view"] = round(things / max(images, 1), 2)
        row |= _sizes(out) | {"reader_train": measure("reader", out), "reader_stream_train": measure("reader_stream", out),
                              "stats_and_report": measure("report", out)}
        if n <= a.validate_max:
            row["validate"] = measure("validate", out)
        if n <= a.export_max:
            row["export_webdataset"] = measure("export", out)
            row["webdataset_gb"] = round(sum(p.stat().st_size for p in (out / "webdataset").glob("*.tar")) / 1e9, 3)
        print(json.dumps(row), flush=True)
        shutil.rmtree(out)
        _save(row)


def _save(row: dict) -> None:
    """Merged into bench/results/scale.json as soon as measured (rows of other sizes are kept)."""
    path = REPO / "bench" / "results" / "scale.json"
    old = json.loads(path.read_text())["rows"] if path.exists() else []
    rows = sorted([r for r in old if r["houses"] != row["houses"]] + [row], key=lambda r: r["houses"])
    res = {"command": "python bench/scale.py --houses ...", "resolution": [W, H], "views_per_house": VIEWS,
           "models": MODELS, "cpu": os.cpu_count(), "rows": rows}
    write_json(path, res, indent=1)


if __name__ == "__main__":
    run()
