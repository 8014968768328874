"""`front-render`: sample | inspect | render | post | build (+ validate, preview, stats)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from .config import RenderConfig, parse_resolution
from .errors import InputError
from .render import default_workers
from .sampler import SamplerConfig

log = logging.getLogger("front_render")


def _render_args(p: argparse.ArgumentParser) -> None:
    d = RenderConfig()
    p.add_argument("--front", type=Path, required=True, help="folder of 3D-FRONT house JSONs")
    p.add_argument("--future", type=Path, required=True, help="3D-FUTURE-model root (with model_info.json)")
    p.add_argument("--cameras", type=Path, help="official camera file (camera_data.json)")
    p.add_argument("--houses", help="comma-separated house uids (default: every house in --front)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--resolution", default=f"{d.width}x{d.height}", help="WxH (default %(default)s)")
    p.add_argument("--samples", type=int, default=d.samples, help="beauty samples per pixel (default %(default)s)")
    p.add_argument("--adaptive-threshold", type=float, default=d.adaptive_threshold,
                   help="Cycles adaptive-sampling noise threshold, 0 = off (default %(default)s)")
    p.add_argument("--no-denoise", action="store_true", help="disable the OIDN denoiser")
    p.add_argument("--max-bounces", type=int, default=d.max_bounces, help="(default %(default)s)")
    p.add_argument("--filter-width", type=float, default=d.filter_width,
                   help="pixel filter width in px; 0.01 = GT exactly at pixel centres (default %(default)s)")
    p.add_argument("--views-per-house", type=int, help="render only the first N views of each house")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--device", choices=("cpu", "gpu"), default=d.device)
    p.add_argument("--workers", type=int, default=default_workers(),
                   help="parallel Blender processes (default: cores / 4, here %(default)s)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local process pool, or one Ray task per house (OUT on a shared filesystem)")
    p.add_argument("--ray-address", help="Ray cluster address (default: start a local one)")
    p.add_argument("--threads", type=int, default=0, help="threads per worker (default: cores / workers)")
    p.add_argument("--light-energy", type=float, default=d.light_energy, help="camera point light, W")
    p.add_argument("--ambient", type=float, default=d.ambient, help="world ambient strength")
    p.add_argument("--emissive-lamps", action="store_true", help="pendant and ceiling lamps emit light")
    p.add_argument("--timeout", type=float, default=d.timeout_s, help="seconds per house")
    p.add_argument("--retry-failed", action="store_true", help="retry houses listed in failures.jsonl")
    p.add_argument("--textures", type=Path, help="stuff texture library DIR/{wall,floor,ceiling}/*.png|jpg "
                   "(default: the bundled one)")
    p.add_argument("--no-textures", action="store_true", help="plain per-class colours for stuff")
    p.add_argument("--views-per-room", type=int, help="sample N cameras per room (default without --cameras: "
                   f"{SamplerConfig.views_per_room}); the chosen views go to OUT/camera_data.json")
    p.add_argument("--camera-height", default="1.1,1.6", help="sampler height range in m (default %(default)s)")


def _post_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--train-houses", type=int, help="the first N houses (uid order) are train")
    p.add_argument("--test-houses", type=int, help="the last M houses are test")
    p.add_argument("--splits", type=Path, help="JSON {train: [uids], test: [uids]}")
    p.add_argument("--keep-empty", action="store_true", help="keep images without a usable thing")


def _config(a) -> RenderConfig:
    w, h = parse_resolution(a.resolution)
    return RenderConfig(width=w, height=h, samples=a.samples, adaptive_threshold=a.adaptive_threshold,
                        denoise=not a.no_denoise, max_bounces=a.max_bounces, filter_width=a.filter_width,
                        views_per_house=a.views_per_house, seed=a.seed, device=a.device, threads=a.threads,
                        light_energy=a.light_energy, ambient=a.ambient, emissive_lamps=a.emissive_lamps,
                        timeout_s=a.timeout)


def cmd_sample(a) -> int:
    from .samplegen import generate

    uids = generate(a.out, a.houses, a.seed)
    log.info("wrote %d sample houses to %s: %s", len(uids), a.out, ", ".join(uids))
    return 0


def cmd_inspect(a) -> int:
    from . import categories
    from .front3d import load_house, load_model_info, summary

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
    from .render import Sampling, render_houses
    from .textures import BUNDLED, TextureLibrary

    houses = a.houses.split(",") if a.houses else None
    lib = None if a.no_textures else TextureLibrary(a.textures or BUNDLED)
    lo, hi = (float(v) for v in a.camera_height.split(","))
    sc = SamplerConfig(views_per_room=a.views_per_room or SamplerConfig.views_per_room, height=(lo, hi), seed=a.seed)
    # without --cameras every house is sampled; with it, only when --views-per-room asks for it
    sampling = Sampling(sc, force=True) if a.cameras is None or a.views_per_room is not None else None
    t = time.monotonic()
    results = render_houses(a.front, a.future, a.out, _config(a), houses=houses, cameras=a.cameras,
                            workers=a.workers, retry_failed=a.retry_failed, texture_lib=lib, sampler=sampling,
                            executor=a.executor, ray_address=a.ray_address)
    return results, time.monotonic() - t


def _print_render_summary(results, seconds) -> None:
    ok = [r for r in results if r.status == "ok"]
    failed = [r for r in results if r.status == "failed"]
    skipped = [r for r in results if r.status == "skipped"]
    views = sum(r.views for r in ok)
    rate = f", {views / seconds * 60:.1f} views/min" if seconds > 0 and views else ""
    print(f"render: {len(ok)} houses ok, {len(failed)} failed, {len(skipped)} skipped; {views} views in "
          f"{seconds:.1f}s{rate}")
    for r in failed:
        print(f"  FAILED {r.house}: {r.reason}")


def _post_options(a):
    from .post import SplitOptions

    return SplitOptions(a.train_houses, a.test_houses, a.splits, a.keep_empty)


def _print_post_summary(s) -> None:
    c = s["counts"]
    for sp, n in c.items():
        print(f"post {sp:<5}: {len(s['houses'][sp])} houses, {n['images']} images kept, {n['dropped']} dropped, "
              f"{n['instances']} instances (modal+amodal), {n['usable_for_shape']} usable for shape")
    print(f"post: {len(s['shared_models'])} models shared between train and test (invalid on train)")
    for h in s["failed"]:
        print(f"  FAILED post {h}")


def cmd_render(a) -> int:
    from .report import write_run_report

    results, secs = _render(a)
    write_run_report(a.out, results, secs)
    _print_render_summary(results, secs)
    return 1 if any(r.status == "failed" for r in results) else 0


def cmd_post(a) -> int:
    from .post import run_post

    s = run_post(a.out, _post_options(a))
    _print_post_summary(s)
    return 1 if s["failed"] else 0


def cmd_build(a) -> int:
    from .post import run_post
    from .report import write_run_report

    results, secs = _render(a)
    t = time.monotonic()
    s = run_post(a.out, _post_options(a))
    write_run_report(a.out, results, secs, s, time.monotonic() - t)
    _print_render_summary(results, secs)
    _print_post_summary(s)
    return 1 if s["failed"] or any(r.status == "failed" for r in results) else 0


def cmd_preview(a) -> int:
    from .preview import write_preview

    index = write_preview(a.out, a.max)
    print(f"preview: {index}")
    return 0


def cmd_validate(a) -> int:
    from .validate import validate

    rep = validate(a.out, a.future, a.iou)
    for name, r in rep.as_dict().items():
        status = "ok  " if not r["failed"] else "FAIL"
        print(f"{status} {name:<18} {r['checked']:>7} checked, {r['failed']} failed")
        for ex in r["examples"]:
            print(f"       {ex}")
    print("validate: " + ("dataset is valid" if rep.ok else "dataset is INVALID"))
    return 0 if rep.ok else 1


def cmd_stats(a) -> int:
    from .stats import compute, format_table

    s = compute(a.out)
    print(json.dumps(s, indent=1) if a.json else format_table(s))
    return 0


def cmd_export_3d(a) -> int:
    from .export3d import export_3d

    if not a.all and a.image_id is None:
        raise ValueError("give an IMAGE_ID or --all")
    paths = export_3d(a.out, None if a.all else {a.image_id}, a.future)
    if not paths:
        raise ValueError(f"no image with id {a.image_id} in {a.out}")
    print(f"export-3d: wrote {len(paths)} GLB files under {a.out / 'export3d'}")
    return 0


def cmd_export(a) -> int:
    from .exports import export_cocoa, export_meshrcnn

    if a.format == "meshrcnn":
        future = a.future or Path(json.loads((a.out / "dataset_info.json").read_text())["config"]["future_root"])
        paths = export_meshrcnn(a.out, future)
    else:
        paths = export_cocoa(a.out)
    for p in paths:
        print(f"export {a.format}: {p}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="front-render", description=__doc__)
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("sample", help="write small sample houses in the real 3D-FRONT layout")
    p.add_argument("out", type=Path)
    p.add_argument("--houses", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(fn=cmd_sample)
    p = sub.add_parser("inspect", help="print what the loader made of a house")
    p.add_argument("--front", type=Path, required=True)
    p.add_argument("--future", type=Path, required=True)
    p.add_argument("house")
    p.add_argument("--json", action="store_true")
    p.set_defaults(fn=cmd_inspect)
    p = sub.add_parser("render", help="render houses into OUT/raw")
    _render_args(p)
    p.set_defaults(fn=cmd_render)
    p = sub.add_parser("post", help="turn OUT/raw into the dataset")
    p.add_argument("out", type=Path)
    _post_args(p)
    p.set_defaults(fn=cmd_post)
    p = sub.add_parser("build", help="render + post (what `make render` runs)")
    _render_args(p)
    _post_args(p)
    p.set_defaults(fn=cmd_build)
    p = sub.add_parser("preview", help="contact sheets + index.html under OUT/preview")
    p.add_argument("out", type=Path)
    p.add_argument("--max", type=int, help="at most N images per split")
    p.set_defaults(fn=cmd_preview)
    p = sub.add_parser("validate", help="check every file of a dataset against the contract")
    p.add_argument("out", type=Path)
    p.add_argument("--future", type=Path, help="3D-FUTURE root for the pose check (default: from dataset_info)")
    p.add_argument("--iou", type=float, default=0.8, help="minimum pose re-projection IoU (default %(default)s)")
    p.set_defaults(fn=cmd_validate)
    p = sub.add_parser("stats", help="dataset statistics per split")
    p.add_argument("out", type=Path)
    p.add_argument("--json", action="store_true")
    p.set_defaults(fn=cmd_stats)
    p = sub.add_parser("export-3d", help="GLB per image: stuff points + placed models, camera frame")
    p.add_argument("out", type=Path)
    p.add_argument("image_id", type=int, nargs="?")
    p.add_argument("--all", action="store_true")
    p.add_argument("--future", type=Path)
    p.set_defaults(fn=cmd_export_3d)
    p = sub.add_parser("export", help="consumer formats: meshrcnn (Pix3D-style) or cocoa (de-occlusion)")
    p.add_argument("--format", choices=("meshrcnn", "cocoa"), required=True)
    p.add_argument("out", type=Path)
    p.add_argument("--future", type=Path)
    p.set_defaults(fn=cmd_export)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if a.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        return a.fn(a)
    except InputError as e:
        log.error("%s", e)
        return 2
    except ValueError as e:
        log.error("%s", e)
        return 2
    except OSError as e:
        log.error("%s: %s", type(e).__name__, e)
        return 3
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
