"""`front-render experiment OUT`: the seed's Table "Baseline model comparisons" on a built dataset (exported
for Mesh R-CNN first where it is not).

Two Mesh R-CNN models with one schedule and one seed, differing only in which things train which heads:
(1) the baseline, every head on the things usable for shape (the seed's "centred objects"), and (2) the
seed's partial loss, every visible thing in the box, class and mask heads and only the usable ones in
the z, voxel and mesh heads (`meshrcnn_adapter`). A Panoptic FPN (detectron2's, on the panoptic files)
stands for the seed's panoptic head and gives PQ / SQ / RQ. Each model ends its training with
detectron2's own evaluation (Mesh R-CNN's Pix3DEvaluator on one thing per image) and is then scored by
`front-render evaluate` on every test thing (AP@0.5 against the amodal truth, as the export trains).

Checkpoints, predictions and meshes go to the work folder; the table (ours beside the seed's, with N per
head, iterations, images, device and the time of each step) to `OUT/experiment/` (experiment.json and
index.html), a derived folder of the version it trained on.
"""

from __future__ import annotations

import html
import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

from ..core import derived
from ..core.atomic import write_bytes
from ..core.errors import InputError, UsageError
from ..core.jsonio import read_object
from ..core.lock import OutLock
from ..core.paths import Layout

log = logging.getLogger(__name__)

# The seed's reported numbers (%, its Table "Baseline model comparisons", full 3D-FRONT, pretrained R50).
SEED = {"baseline": {"box_ap50": 37.8, "mask_ap50": 34.2, "mesh_ap50": 5.9},
        "partial": {"box_ap50": 56.5, "mask_ap50": 52.6, "mesh_ap50": 8.9},
        "panoptic": {"pq": 46.9, "sq": 75.7, "rq": 54.4}}
MODELS = {"baseline": "(1) Mesh R-CNN, usable things in all heads",
          "partial": "(2) Mesh R-CNN, all things, partial loss on z / voxel / mesh",
          "panoptic": "Panoptic FPN (the panoptic head)"}


@dataclass(frozen=True)
class Schedule:
    iterations: int
    batch: int  # images per step
    lr: float
    depth: int  # ResNet depth
    device: str
    detections: int  # per test image (each gets a mesh refined and compared: the CPU's cost)


# cpu: minutes on 2 cores, a smoke test of the loop; cuda: Mesh R-CNN's Pix3D schedule (11k steps, 16 images,
# lr 0.02, 100 detections) with its R50, from scratch here (it starts from COCO weights).
SCHEDULES = {"cpu": Schedule(200, 2, 0.005, 18, "cpu", 10), "cuda": Schedule(11000, 16, 0.02, 50, "cuda", 100)}


@dataclass(frozen=True)
class HeadCounts:
    """What trains each head, as the seed's table counts it: instances (box, class, mask) and the things
    whose voxels and meshes are targets (z, voxel, mesh)."""

    images: int
    instances: int
    voxels: int
    meshes: int


def head_counts(ds: Layout) -> dict[str, HeadCounts]:
    """Per Mesh R-CNN model, from the export's train files (crowd slivers are left out, as the loader does)."""
    def things(kind: str) -> list[dict]:
        return [a for a in read_object(ds.meshrcnn("train", kind))["annotations"] if not a["iscrowd"]]

    images = len(read_object(ds.meshrcnn("train", "all"))["images"])
    usable, every = things("train"), things("all")
    n = sum(a["usable"] for a in every)
    return {"baseline": HeadCounts(images, len(usable), len(usable), len(usable)),
            "partial": HeadCounts(images, len(every), n, n)}


def run(out: Path, work: Path, schedule: Schedule, seed: int = 1, mesh_score: float | None = None) -> dict:
    """Train and score the three models; the table (also in OUT/experiment/)."""
    from . import meshrcnn_adapter

    if reason := meshrcnn_adapter.available():
        raise UsageError(f"front-render experiment needs the Mesh R-CNN stack: {reason}")
    if not Layout.pinned(out).meshrcnn("train", "all").is_file():
        from argparse import Namespace

        from ..export.exporters import export

        log.info("%s: exporting for Mesh R-CNN first (front-render export --format meshrcnn)", out)
        export("meshrcnn", out, Namespace(future=None, masks="amodal"))
    ds = Layout.pinned(out)
    work.mkdir(parents=True, exist_ok=True)
    from . import experiment_train as train

    score = {} if mesh_score is None else {"mesh_score": mesh_score}
    key = {"version": ds.published_version(), "schedule": asdict(schedule), "seed": seed, **score}
    steps = {"baseline": lambda d: train.meshrcnn(ds, "train", d, schedule, seed, **score),
             "partial": lambda d: train.meshrcnn(ds, "all", d, schedule, seed, **score),
             "panoptic": lambda d: train.panoptic(ds, d, schedule, seed)}
    models = {name: _model(work / name, key, step) for name, step in steps.items()}
    table = {"version": ds.published_version(), "schedule": asdict(schedule), "seed": seed,
             "test_images": len(ds.load("amodal", "test")["images"]),
             "counts": {k: asdict(v) for k, v in head_counts(ds).items()}, "models": models, "seed_reported": SEED}
    write(out, table, ds)
    return table


def _model(folder: Path, key: dict, train) -> dict:
    """One model's scores: those a finished earlier run left in `folder` for the same version, schedule and
    seed (a killed experiment resumes with the next model), else trained now and kept there."""
    done = folder / "result.json"
    try:
        kept = read_object(done)
    except InputError:
        kept = {}
    if kept.get("key") == key:
        log.info("%s: trained before with these settings (%s)", folder.name, done)
        return kept["result"]
    result = train(folder)
    write_bytes(done, json.dumps({"key": key, "result": result}, indent=1).encode())
    return result


def write(out: Path, table: dict, trained_on: Layout | None = None) -> Path:
    """experiment.json and index.html under OUT's lock, in the derived folder recording the version trained on
    (`trained_on`, still pinned: a version published meanwhile does not take its name)."""
    with OutLock(out, export=True):
        ds = trained_on or Layout.pinned(out)
        folder = ds.experiment_root
        with derived.writing(ds, folder):
            write_bytes(folder / "experiment.json", json.dumps(table, indent=1).encode())
            write_bytes(folder / "index.html", page(table).encode())
    log.info("the table: %s", folder / "index.html")
    return folder / "index.html"


def rows(table: dict) -> list[list[str]]:
    """The table as the seed prints it: model, N per head, AP box / mask / mesh @0.5, PQ / SQ / RQ (%),
    ours then the seed's; the training beside."""
    def pct(d: dict, k: str) -> str:
        return f"{100 * d[k]:.1f}" if isinstance(d.get(k), (int, float)) else "-"

    out = []
    for name, label in MODELS.items():
        m, seed = table["models"][name], SEED[name]
        c = table["counts"].get(name)
        n = f"{c['instances']} / {c['voxels']} / {c['meshes']}" if c else "-"
        ev = m.get("evaluate", {})
        ours = [pct(ev, k) for k in METRICS]
        theirs = [f"{seed[k]:.1f}" if k in seed else "-" for k in METRICS]
        trained = f"{m['iterations']} it. × {m['batch']} img, {m['train_seconds'] / 60:.1f} min"
        out.append([label, n, *(f"{a} ({b})" if b != "-" else a for a, b in zip(ours, theirs, strict=True)), trained])
    return out


METRICS = ("box_ap50", "mask_ap50", "mesh_ap50", "pq", "sq", "rq")
HEADER = ["model", "N inst / vox / mesh", "AP box", "AP mask", "AP mesh", "PQ", "SQ", "RQ", "trained"]


def markdown(table: dict) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows(table)])


def page(table: dict) -> str:
    s = table["schedule"]
    head = "".join(f"<th>{html.escape(h)}</th>" for h in HEADER)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows(table))
    pix3d = "".join(f"<li>{html.escape(MODELS[k])}: " + html.escape(json.dumps(m.get("pix3d_evaluator", {})))
                    + "</li>" for k, m in table["models"].items() if k != "panoptic")
    return ("<!doctype html><html lang='en'><meta charset='utf-8'><title>front-render: the seed's table</title>"
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
            "td,th{padding:2px 8px;text-align:right}td:first-child{text-align:left}</style>"
            "<h1>Baseline model comparisons</h1>"
            f"<p>Annotation set {html.escape(str(table['version']))}; {table['counts']['partial']['images']} train "
            f"images, {table['test_images']} test images; {s['iterations']} iterations of {s['batch']} images, "
            f"lr {s['lr']}, ResNet-{s['depth']}-FPN from scratch, {html.escape(s['device'])}, seed {table['seed']}. "
            "Ours first, the seed's reported number (full 3D-FRONT, pretrained) in brackets; AP at IoU 0.5 by "
            "<code>front-render evaluate</code> on every test thing (amodal), in %.</p>"
            f"<table><tr>{head}</tr>{body}</table>"
            "<h2>detectron2's end-of-training evaluation (Pix3DEvaluator, one thing per image)</h2>"
            f"<ul>{pix3d}</ul></html>")
