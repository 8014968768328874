"""`front-render`: sample | inspect | render | post | build | validate | evaluate | stats | report | preview | export |
export-3d | experiment."""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import logging
import os
import sys
import time
from pathlib import Path

from .core import outputs
from .core.config import (
    IOU_MIN,
    MAX_SIDE,
    SAMPLES_PER_SHARD,
    RenderConfig,
    SamplerConfig,
    default_workers,
    parse_resolution,
)
from .core.errors import FrontRenderError, InputError, UsageError
from .core.paths import Layout
from .core.presets import PRESETS
from .core.setting_options import add_options, given, int_at_least, number, options_of
from .export.exporters import EXPORTERS

log = logging.getLogger("front_render")


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = parse_resolution(text)
        RenderConfig(width=w, height=h)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("--resolution: ")) from None
    return w, h


def _render_args(p: argparse.ArgumentParser) -> None:
    d = RenderConfig()
    p.add_argument("--front", type=Path, required=True, help="folder of 3D-FRONT house JSONs")
    p.add_argument("--future", type=Path, required=True, help="3D-FUTURE-model root (with model_info.json)")
    p.add_argument("--cameras", type=Path, help="official camera file (camera_data.json)")
    p.add_argument("--houses", help="comma-separated house uids (default: every house in --front)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--resolution", type=_resolution, metavar="WxH",
                   help=f"WxH, at most {MAX_SIDE} a side (default {d.width}x{d.height})")
    _config_args(p)
    p.add_argument("--workers", type=int_at_least(1), default=default_workers(),
                   help="parallel Blender processes (default: cores / 4, here %(default)s)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local process pool, or one Ray task per house (OUT on a shared filesystem)")
    p.add_argument("--ray-address", help="Ray cluster address (default: start a local one)")
    p.add_argument("--retry-failed", action="store_true", help="retry houses listed in failures.jsonl")
    p.add_argument("--rerender-changed", action="store_true",
                   help="re-render houses of OUT that were made with other settings or inputs (default: refuse)")
    p.add_argument("--forget-missing", action="store_true",
                   help="houses OUT holds whose files are no longer houses of --front are removed from OUT "
                   "(default: refuse)")
    p.add_argument("--textures", type=Path, help="stuff texture library DIR/{wall,floor,ceiling}/*.png|jpg "
                   "(default: the bundled one)")
    p.add_argument("--no-textures", action="store_true", help="plain per-class colours for stuff")
    add_options(p, SamplerConfig, given_only=True)


def _post_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--train-houses", type=int_at_least(0), help="the first N houses (uid order) are train")
    p.add_argument("--test-houses", type=int_at_least(0), help="the last M houses are test")
    p.add_argument("--splits", type=Path, help="JSON {train: [uids], test: [uids]}; every house of OUT must be "
                   "listed, and only those")
    p.add_argument("--splits-subset", action="store_true",
                   help="with --splits: houses of OUT that are not listed are left out (their files removed)")
    p.add_argument("--keep-empty", action="store_true", help="keep images without a usable thing")
    p.add_argument("--allow-empty-split", action="store_true",
                   help="a split whose houses give no image is published without an error (default: exit 1)")
    p.add_argument("--min-visible-px", type=int_at_least(0), default=0, metavar="N",
                   help="things with fewer visible pixels are marked iscrowd 1 (ignored) and not usable for shape "
                   "(default 0: none)")
    p.add_argument("--min-visible-fraction", type=number(0), default=0.0, metavar="F",
                   help="the same for things with less than F of their amodal mask visible (default 0)")
    for o in outputs.POST:
        if o.settings:
            _output_flag(p, o)
            add_options(p, o.settings, given_only=True)


def _output_flag(p: argparse.ArgumentParser, o: outputs.ViewOutput) -> None:
    """The on/off option of a post output (the registry's `option`)."""
    p.add_argument(o.option or f"--{o.kind}", action="store_true", help=f"per view, {o.holds} "
                   f"({o.kind}/<split>/<stem>.{o.ext})")


def _preset_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=sorted(PRESETS), help="the settings of a published dataset in one option: "
                   "pan3d, PAN3D's (320x240 at their one intrinsic, cameras at 0.75 m looking forward, their "
                   "frustum grid, 3D instances only for things some pixel shows); options it sets may be "
                   "given only with its values")
    for o in outputs.FLAGS:
        _output_flag(p, o)
    p.add_argument("--post-workers", type=int_at_least(1), default=os.cpu_count() or 1,
                   help="post processes, one house each (default: the cores, here %(default)s)")


def _config_args(p: argparse.ArgumentParser) -> None:
    add_options(p, RenderConfig, by_hand=frozenset({"resolution"}))


def _config(a) -> RenderConfig:
    w, h = a.resolution or (RenderConfig.width, RenderConfig.height)
    return RenderConfig(width=w, height=h, **{f.name: getattr(a, f.name) for f in dataclasses.fields(RenderConfig)
                                              if f.name not in ("width", "height")})


def cmd_sample(a) -> int:
    from .sample.sample_houses import generate

    uids = generate(a.out, a.houses, a.seed, a.model_faces)
    log.info("wrote %d sample houses to %s: %s", len(uids), a.out, ", ".join(uids))
    return 0


def cmd_inspect(a) -> int:
    from .core import categories
    from .load.front3d import load_house, load_model_info, summary

    mi = Path(a.future) / "model_info.json"
    scene = load_house(Path(a.front) / f"{a.house}.json", a.future, load_model_info(mi if mi.exists() else None))
    s = summary(scene)
    if a.json:
        print(json.dumps(s, indent=1, ensure_ascii=False))
        return 0
    print(f"house {s['uid']}: {len(s['rooms'])} rooms, {len(s['things'])} things, {len(s['void'])} void objects")
    for r in s["rooms"]:
        print(f"  room {r['instanceid']:<28} {r['type']:<18} {r['children']} children")
    per_cat: dict[int, int] = {}
    for t in s["things"]:
        per_cat[t["category_id"]] = per_cat.get(t["category_id"], 0) + 1
    print("things per category:")
    for cid, n in sorted(per_cat.items()):
        print(f"  {cid:>2} {categories.BY_ID[cid].name:<48} {n}")
    print("stuff meshes per class: " + ", ".join(f"{k} {v}" for k, v in sorted(s["stuff"].items())))
    print("warnings:" if s["warnings"] else "warnings: none")
    for code, w in s["warnings"].items():
        print(f"  {code:<26} {w['count']:>4}   e.g. {w['examples'][0]}")
    return 0


def _render(a):
    from .load.textures import BUNDLED, TextureLibrary
    from .render.render import CameraSampling, Execution, Resume, render_houses

    if importlib.util.find_spec("bpy") is None:
        where = "" if sys.version_info[:2] == (3, 11) else (
            f" in a Python 3.11 environment (bpy 5.0.1 exists for 3.11 only; this is {sys.version.split()[0]})")
        raise UsageError(f'rendering needs Blender\'s Python module: pip install "front-render[render]"{where} '
                         "(reading, validating, evaluating and exporting a dataset work without it, on 3.11-3.13)")
    houses = [h for h in a.houses.split(",") if h] if a.houses else None
    if a.houses is not None and not houses:
        raise UsageError("--houses: no house uid given")
    if a.textures is not None and not a.textures.is_dir():
        raise InputError(a.textures, "--textures", "not a directory")
    cfg = _config(a)
    lib = None if a.no_textures else TextureLibrary(a.textures or BUNDLED, cfg.max_texture_pixels)
    # without --cameras every house is sampled; with it, only when --views-per-room asks for it
    sampling = CameraSampling(_sampler(a, cfg), force=True) if a.cameras is None or a.views_per_room is not None \
        else None
    t = time.monotonic()
    results = render_houses(a.front, a.future, a.out, cfg, houses=houses, cameras=a.cameras, texture_lib=lib,
                            sampling=sampling, resume=Resume(a.retry_failed, a.rerender_changed, a.forget_missing),
                            execution=Execution(a.workers, a.executor, a.ray_address))
    return results, time.monotonic() - t, (lib.warnings if lib else [])


def _sampler(a, cfg: RenderConfig) -> SamplerConfig:
    """The sampler's settings: its own options, and the render settings' --seed and --fov."""
    fov = {"fov_y": cfg.fov} if cfg.fov is not None else {}
    return SamplerConfig(seed=cfg.seed, **fov | given(a, SamplerConfig))


def _print_render_summary(results, seconds, run_warnings=()) -> None:
    ok = [r for r in results if r.status == "ok"]
    failed = [r for r in results if r.status == "failed"]
    earlier = [r for r in failed if r.stage == "earlier"]
    skipped = [r for r in results if r.status == "skipped"]
    views = sum(r.views for r in ok)
    rate = f", {views / seconds * 60:.1f} views/min" if seconds > 0 and views else ""
    print(f"render: {len(ok)} houses ok, {len(failed)} failed" + (f" ({len(earlier)} in an earlier run)" if earlier
          else "") + f", {len(skipped)} already done; {views} views in {seconds:.1f}s{rate}")
    for r in failed:
        print(f"  FAILED {r.house}: {r.reason}")
    if ignored := [r for r in results if r.status == "not_a_house"]:
        print(f"render: {len(ignored)} JSON files of --front are no house and were skipped, e.g. {ignored[0].reason}")
    warned = [r for r in ok if r.warnings]
    if warned or run_warnings:
        print(f"render warnings: {len(warned)} houses, e.g. " + "; ".join(
            [f"{r.house}: {r.warnings[0]}" for r in warned[:3]] + list(run_warnings)[:3]))


def _post_options(a):
    from .post.splits import SplitOptions

    if a.splits_subset and not a.splits:
        raise UsageError("--splits-subset: only with --splits")
    if a.min_visible_fraction > 1:
        raise UsageError(f"--min-visible-fraction: must be in [0, 1], got {a.min_visible_fraction}")
    settings = {}
    for o in outputs.POST:
        if (cls := o.settings) is None:
            continue
        values, asked = given(a, cls), getattr(a, o.dest)
        if values and not asked:
            raise UsageError(f"{' / '.join(options_of(cls))}: only with {o.option}")
        if asked:
            settings[o.kind] = cls(**values)
    return SplitOptions(a.train_houses, a.test_houses, a.splits, a.keep_empty, a.splits_subset, a.post_workers,
                        a.min_visible_px, a.min_visible_fraction, a.allow_empty_split, settings,
                        frozenset(o.kind for o in outputs.FLAGS if getattr(a, o.dest)))


def _post_failed(s) -> bool:
    return bool(s["failed"] or s["errors"])


def _print_post_summary(s) -> None:
    c = s["counts"]
    for sp, n in c.items():
        print(f"post {sp:<5}: {len(s['houses'][sp])} houses, {n['images']} images kept, {n['dropped']} dropped, "
              f"{n['instances']} instances (modal+amodal), {n['usable_for_shape']} usable for shape")
    print(f"post: {len(s['shared_models'])} models shared between train and test (invalid on train)")
    for f in s["failed"]:
        print(f"  MISSING {f['house']}: {f['reason']}")
    for e in s["errors"]:
        print(f"  ERROR {e}")


def cmd_render(a) -> int:
    from .core.lock import OutLock
    from .render.report import write_run_report

    with OutLock(a.out):
        results, secs, warns = _render(a)
        write_run_report(a.out, results, secs, run_warnings=warns)
    _print_render_summary(results, secs, warns)
    return 1 if any(r.status == "failed" for r in results) else 0


def cmd_post(a) -> int:
    from .post.post import run_post

    s = run_post(a.out, _post_options(a))
    _print_post_summary(s)
    return 1 if _post_failed(s) else 0


def cmd_build(a) -> int:
    from .core.lock import OutLock
    from .post.post import run_post
    from .render.report import write_run_report

    opt = _post_options(a)
    with OutLock(a.out):  # one writer from the first render to the last annotation file
        results, secs, warns = _render(a)
        t = time.monotonic()
        s = run_post(a.out, opt)
        write_run_report(a.out, results, secs, s, time.monotonic() - t, run_warnings=warns)
    _print_render_summary(results, secs, warns)
    _print_post_summary(s)
    return 1 if _post_failed(s) or any(r.status == "failed" for r in results) else 0


def cmd_preview(a) -> int:
    from .consume.preview import write_preview

    Layout(a.out).require()
    _warn_if_being_written(a.out)
    index = write_preview(a.out, a.max)
    print(f"preview: {index}")
    return 0


def cmd_report(a) -> int:
    from .consume.dataset_report import write_report

    Layout(a.out).require()
    _warn_if_being_written(a.out)
    print(f"report: {write_report(a.out)}")
    return 0


def _warn_if_being_written(out: Path) -> None:
    """Readers are pinned to the version published when they start (versions.py); say that a writer is at
    work, since a newer version may appear while they read."""
    from .core.lock import active_writer

    if who := active_writer(out):
        log.warning("%s is being written right now (%s): this command reads the version published when it "
                    "started (a post may publish a newer one meanwhile; exports wait for it)", out, who)


def cmd_validate(a) -> int:
    from .consume.validate import validate

    _warn_if_being_written(a.out)
    rep = validate(a.out, a.future, a.iou, a.workers)
    for name, r in rep.as_dict().items():
        status = "ok  " if not r["failed"] else "FAIL"
        print(f"{status} {name:<18} {r['checked']:>7} checked, {r['failed']} failed")
        for ex in r["examples"]:
            print(f"       {ex}")
    if rep.notes:
        print(f"info: {len(rep.notes)} images have isolated seam pixels the rules allow, e.g. {rep.notes[0]}")
    print("validate: " + ("dataset is valid" if rep.ok else "dataset is INVALID"))
    return 0 if rep.ok else 1


def cmd_evaluate(a) -> int:
    from .evaluate.evaluate import evaluate, load_predictions

    Layout(a.out).require()
    _warn_if_being_written(a.out)
    if all(x is None for x in (a.predictions, a.panoptic, a.layout_depth, a.volumes, a.objects)):
        raise UsageError("give PREDICTIONS (detections), --panoptic, --layout-depth, --volumes or --objects")
    res = evaluate(a.out, None if a.predictions is None else load_predictions(a.predictions), a.split, a.future,
                   a.panoptic, a.layout_depth, a.against, a.mesh_z, source=a.predictions or "predictions",
                   models=a.models, volumes=a.volumes, objects=a.objects)
    print(json.dumps(res, indent=1))
    return 0


def cmd_stats(a) -> int:
    from .consume.stats import compute, format_table

    Layout(a.out).require()
    _warn_if_being_written(a.out)
    s = compute(a.out)
    print(json.dumps(s, indent=1) if a.json else format_table(s))
    return 0


def cmd_export_3d(a) -> int:
    from .export.glb_export import export_3d

    Layout(a.out).require()
    _warn_if_being_written(a.out)
    if not a.all and a.image_id is None:
        raise UsageError("give an IMAGE_ID or --all")
    paths = export_3d(a.out, None if a.all else {a.image_id}, a.future)
    if not paths:
        raise UsageError(f"no image with id {a.image_id} in {a.out}")
    print(f"export-3d: wrote {len(paths)} GLB files under {a.out / 'export3d'}")
    return 0


def cmd_export(a) -> int:
    from .export.exporters import export

    Layout(a.out).require()
    _warn_if_being_written(a.out)
    for p in export(a.format, a.out, a):
        print(f"export {a.format}: {p}")
    return 0


def cmd_experiment(a) -> int:
    from .train.experiment import SCHEDULES, markdown, run

    Layout(a.out).require()
    _warn_if_being_written(a.out)
    base = SCHEDULES[a.schedule]
    schedule = dataclasses.replace(base, **{k: v for k, v in (("iterations", a.iterations), ("batch", a.batch), ("lr", a.lr),
                                                   ("device", a.device)) if v is not None})
    table = run(a.out, a.work, schedule, a.seed, a.mesh_score)
    print(markdown(table))
    print(f"experiment: {Layout(a.out).experiment_root / 'index.html'} (checkpoints and predictions: {a.work})")
    return 0


def _experiment_command(sub) -> None:
    p = sub.add_parser("experiment", help="the seed's table: Mesh R-CNN (1) baseline vs (2) partial loss, and "
                       "Panoptic FPN for PQ, trained and scored on a built dataset (needs the Mesh R-CNN stack)")
    p.add_argument("out", type=Path)
    p.add_argument("--schedule", default="cpu", choices=("cpu", "cuda"),
                   help="cpu: 200 steps of 2 images, ResNet-18, minutes; cuda: Mesh R-CNN's Pix3D schedule "
                   "(11k steps of 16 images, ResNet-50) (default %(default)s)")
    p.add_argument("--iterations", type=int_at_least(1), help="steps (default: the schedule's)")
    p.add_argument("--batch", type=int_at_least(1), help="images per step (default: the schedule's)")
    p.add_argument("--lr", type=number(0), help="base learning rate (default: the schedule's)")
    p.add_argument("--device", help="torch device (default: the schedule's)")
    p.add_argument("--seed", type=int_at_least(0), default=1, help="one seed for every model (default 1)")
    p.add_argument("--mesh-score", type=number(0), help="write predicted meshes for detections scoring at least "
                   "this (default 0.3)")
    p.add_argument("--work", type=Path, default=Path("output/experiment"),
                   help="checkpoints, predictions and meshes (default %(default)s)")
    p.set_defaults(fn=cmd_experiment)


def _evaluate_command(sub) -> None:
    p = sub.add_parser("evaluate", help="the seed's metrics on a split: AP box/mask/mesh @0.5 (Mesh R-CNN's "
                       "protocol, every visible thing), COCO AP, PQ/SQ/RQ, layout depth errors; PRQ of volumes, "
                       "F-score and chamfer of object meshes")
    p.add_argument("out", type=Path)
    p.add_argument("predictions", type=Path, nargs="?", help="JSON list of detections (see front_render/evaluate/evaluate.py)")
    p.add_argument("--panoptic", type=Path, help="COCO panoptic results JSON; its PNGs in the folder of its name")
    p.add_argument("--layout-depth", type=Path, help="folder of predicted layout depth: <stem>.npy|.exr|.png (mm)")
    p.add_argument("--volumes", type=Path, help="folder of predicted volumes of a --volume build: <stem>.npz with "
                   "distance (voxels), instance and semantic (PAN3D's labels) over the image's grid: PRQ, RSQ, RRQ")
    p.add_argument("--objects", type=Path, help="folder of predicted object meshes of an instpifu export: "
                   "<task>_<obj>.ply|.obj in the box's canonical frame: InstPIFu's F-score and chamfer")
    p.add_argument("--against", default="instances", choices=("instances", "amodal"),
                   help="ground truth boxes and masks: modal (instances) or amodal (default %(default)s)")
    p.add_argument("--mesh-z", default="gt", choices=("gt", "predicted"),
                   help="AP^mesh depth: Mesh R-CNN's ground-truth z-centre (default) or the predicted one")
    p.add_argument("--split", default="test", choices=("train", "test"))
    p.add_argument("--future", type=Path, help="3D-FUTURE root (default: the one the build recorded)")
    p.add_argument("--models", type=Path, help="folder of the predicted meshes, when it is neither under the "
                   "3D-FUTURE root nor beside PREDICTIONS (no other path is read)")
    p.set_defaults(fn=cmd_evaluate)


def _reader_commands(sub) -> None:
    """The commands that read a built dataset."""
    p = sub.add_parser("preview", help="contact sheets + index.html under OUT/preview")
    p.add_argument("out", type=Path)
    p.add_argument("--max", type=int, help="at most N images per split")
    p.set_defaults(fn=cmd_preview)
    p = sub.add_parser("report", help="one HTML page of plots per split under OUT/report (preview links it)")
    p.add_argument("out", type=Path)
    p.set_defaults(fn=cmd_report)
    p = sub.add_parser("validate", help="check every file of a dataset against the contract")
    p.add_argument("out", type=Path)
    p.add_argument("--future", type=Path, help="3D-FUTURE root for the pose check (default: from dataset_info)")
    p.add_argument("--iou", type=number(0), default=IOU_MIN,
                   help="minimum pose re-projection IoU at the pixel centres (default %(default)s)")
    p.add_argument("--workers", type=int_at_least(1), default=1, help="processes for the pose check")
    p.set_defaults(fn=cmd_validate)
    _evaluate_command(sub)
    p = sub.add_parser("stats", help="dataset statistics per split")
    p.add_argument("out", type=Path)
    p.add_argument("--json", action="store_true")
    p.set_defaults(fn=cmd_stats)
    p = sub.add_parser("export-3d", help="GLB per image: stuff points + placed models, camera frame")
    p.add_argument("out", type=Path)
    p.add_argument("image_id", type=int, nargs="?")
    p.add_argument("--all", action="store_true")
    p.add_argument("--future", type=Path, help="3D-FUTURE root the models are read from (default: the one the build recorded in dataset_info.json)")
    p.set_defaults(fn=cmd_export_3d)
    p = sub.add_parser("export", help="consumer formats: " + ", ".join(f"{e.name} ({e.help}, under OUT/{e.writes})"
                                                                          for e in EXPORTERS))
    p.add_argument("--format", choices=[e.name for e in EXPORTERS], required=True)
    p.add_argument("--pan3d-classes", choices=("pan3d", "ours"), default="pan3d",
                   help="panoptic-reconstruction: PAN3D's 13 labels (default) or our class ids")
    p.add_argument("--pan3d-files", choices=("released", "first"), default="released",
                   help="panoptic-reconstruction: the npz files of their released data and current loader "
                   "(default), or the sparse binary files of their first loader")
    p.add_argument("--samples-per-shard", type=int_at_least(1), default=SAMPLES_PER_SHARD,
                   help="webdataset: images per tar shard (default %(default)s)")
    p.add_argument("--masks", choices=("amodal", "modal"), default="amodal",
                   help="meshrcnn: boxes and masks the heads train on (default %(default)s: shape targets "
                        "are not cut by occluders)")
    p.add_argument("out", type=Path)
    p.add_argument("--future", type=Path, help="3D-FUTURE root the models are read from (default: the one the build recorded in dataset_info.json)")
    p.set_defaults(fn=cmd_export)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="front-render", description=__doc__)
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("sample", help="write small sample houses in the real 3D-FRONT layout")
    p.add_argument("out", type=Path)
    p.add_argument("--houses", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--model-faces", type=int_at_least(12), help="dense models of about N triangles with 1024² "
                   "textures, for benchmarks that need real-sized houses (real 3D-FUTURE: 5k-100k)")
    p.set_defaults(fn=cmd_sample)
    p = sub.add_parser("inspect", help="print what the loader made of a house")
    p.add_argument("--front", type=Path, required=True)
    p.add_argument("--future", type=Path, required=True)
    p.add_argument("house")
    p.add_argument("--json", action="store_true")
    p.set_defaults(fn=cmd_inspect)
    p = sub.add_parser("render", help="render houses into OUT/raw")
    _render_args(p)
    _preset_arg(p)
    p.set_defaults(fn=cmd_render)
    p = sub.add_parser("post", help="turn OUT/raw into the dataset")
    p.add_argument("out", type=Path)
    _post_args(p)
    _preset_arg(p)
    p.set_defaults(fn=cmd_post)
    p = sub.add_parser("build", help="render + post (what `make render` runs)")
    _render_args(p)
    _post_args(p)
    _preset_arg(p)
    p.set_defaults(fn=cmd_build)
    _reader_commands(sub)
    _experiment_command(sub)
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if a.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        if getattr(a, "preset", None):
            PRESETS[a.preset].apply(a)
        return a.fn(a)
    except FrontRenderError as e:  # what a user can fix: one line naming it (anything else is a bug: traceback)
        log.error("%s", e)
        return 2
    except OSError as e:  # the machine's: disk full, permissions, a vanished mount
        log.error("%s: %s", type(e).__name__, e)
        return 3
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
