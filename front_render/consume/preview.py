"""`front-render preview OUT`: a contact sheet per image and an index.html, to judge a dataset by eye.

Sheet: RGB | depth | layout depth | panoptic colours with class names | amodal outlines | a tile per
optional output the build wrote (outputs.py's `tile`).
"""

from __future__ import annotations

import html
import itertools
import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ..core import categories, masks, outputs, records
from ..core.atomic import write_bytes
from ..core.image_files import save_pil
from ..core.jsonio import read_json
from ..core.paths import SPLITS, Layout
from ..core.volume_grid import SparseVolume, first_surface, settings_of
from . import coco_stream
from .dataset_report import ensure_report
from .image_context import ImageContext
from .plugins import Tile

# A perceptually ordered ramp (dark blue -> teal -> yellow), sampled at 6 stops.
_RAMP = np.array([[0.05, 0.03, 0.25], [0.15, 0.25, 0.55], [0.1, 0.5, 0.6], [0.3, 0.7, 0.45], [0.75, 0.85, 0.25],
                  [0.99, 0.95, 0.6]])


def colorize_depth(d: np.ndarray, dmax: float) -> np.ndarray:
    t = np.clip(d / max(dmax, 1e-6), 0, 1) * (len(_RAMP) - 1)
    i = np.minimum(t.astype(int), len(_RAMP) - 2)
    f = (t - i)[..., None]
    rgb = _RAMP[i] * (1 - f) + _RAMP[i + 1] * f
    rgb[d <= 0] = 0
    return (rgb * 255).astype(np.uint8)


def _outline(m: np.ndarray) -> np.ndarray:
    inner = m.copy()
    inner[1:] &= m[:-1]
    inner[:-1] &= m[1:]
    inner[:, 1:] &= m[:, :-1]
    inner[:, :-1] &= m[:, 1:]
    return m & ~inner


def contact_sheet(ds: Layout, split: str, image: records.ImageEntry, pan_ann: records.PanopticEntry,
                  amodal_anns: list[records.AmodalAnnotation], settings: dict | None = None) -> Image.Image:
    """`settings`: the build's per-output settings (outputs.recorded_settings)."""
    ctx = ImageContext(ds, split, image, {"amodal": amodal_anns, "panoptic": [pan_ann]}, settings=settings or {})
    rgb, depth, layout, ids = (ctx.read(kind) for kind in ("images", "depth", "layout_depth", "panoptic"))
    dmax = float(max(depth.max(), layout.max()))
    pan = np.zeros_like(rgb)
    labels = []
    for seg in pan_ann.segments_info:
        m = ids == seg.id
        cat = categories.BY_ID[seg.category_id]
        pan[m] = cat.color
        ys, xs = np.nonzero(m)
        if len(xs) > 30:
            labels.append((int(np.median(xs)), int(np.median(ys)), cat.name.split(" /")[0]))
    outl = (rgb * 0.6).astype(np.uint8)
    for a in amodal_anns:
        full = masks.decode(a.segmentation)
        c = categories.BY_ID[a.category_id].color
        outl[_outline(full)] = c
        outl[_outline(masks.decode(a.visible_mask))] = 255
    h, w = rgb.shape[:2]
    tiles = [rgb, colorize_depth(depth, dmax), colorize_depth(layout, dmax), pan, outl]
    titles = ["RGB", f"depth 0-{dmax:.1f} m", "layout depth", "panoptic", "amodal (colour) / visible (white)"]
    for o in outputs.VIEW_OUTPUTS:
        if o.option and (o.kind in TILES or o.decoder) and image.written(o.kind):
            title, tile = TILES[o.kind](ctx, dmax) if o.kind in TILES else _decoded_tile(ctx, o.kind, dmax)
            tiles.append(tile)
            titles.append(title)
    sheet = Image.new("RGB", (w * len(tiles), h + 16), "black")
    draw = ImageDraw.Draw(sheet)
    for k, (t, title) in enumerate(zip(tiles, titles, strict=True)):
        sheet.paste(Image.fromarray(t), (k * w, 16))
        draw.text((k * w + 3, 2), title, fill="white")
    for x, y, name in labels:
        draw.text((3 * w + x - 3 * len(name), 16 + y - 5), name, fill="black")
        draw.text((3 * w + x - 3 * len(name) - 1, 16 + y - 6), name, fill="white")
    return sheet


def _decoded_tile(ctx: ImageContext, kind: str, dmax: float) -> tuple[str, np.ndarray]:
    """A colour image as it is; metres in depth colours (per thing: the nearest)."""
    arr = np.asarray(ctx.read(kind))
    if arr.dtype != np.uint8:
        arr = arr.astype(np.float64)
        near = np.where(arr > 0, arr, np.inf).min(axis=0) if arr.ndim == 3 else arr
        arr = colorize_depth(np.where(np.isfinite(near), near, 0), dmax)
    return kind.replace("_", " "), arr


def normals_tile(ctx: ImageContext, dmax: float) -> tuple[str, np.ndarray]:
    """x right -> red, y down -> green, towards the camera -> blue."""
    n = ctx.read("normals")
    tile = np.where(np.abs(n).sum(-1, keepdims=True) > 0, (n * [0.5, 0.5, -0.5] + 0.5) * 255, 0)
    return "normals (camera frame)", tile.astype(np.uint8)


def volume_tile(ctx: ImageContext, dmax: float) -> tuple[str, np.ndarray]:
    """The frustum grid's first surface along every pixel's ray, in class colours: it lines up with the
    panoptic tile where the grid is right."""
    image = ctx.image
    rec = image.volume
    assert rec is not None  # the tile of a written volume
    s = settings_of(rec)
    grids = SparseVolume.load(ctx.ds.root / rec["file"], s.size).dense(s.size, s.truncation)
    cls, _ = first_surface(grids["distance"], grids["semantic"], np.asarray(rec["grid_to_camera"]), image.K,
                           image.width, image.height, s)
    out = np.zeros(cls.shape + (3,), np.uint8)
    for c in np.unique(cls):
        if c:
            out[cls == c] = categories.BY_ID[int(c)].color
    return "volume seen from the camera", out


def _light_caption(image: records.ImageEntry) -> str:
    """The sun, the sky (natural, mixed) and the exposure of this view, so odd ones stand out."""
    light = image.lighting
    if not light:
        return ""
    sun = (f", sun {light['sun_elevation_deg']:.0f}° up, {light['sun_azimuth_deg']:.0f}° azimuth, turbidity "
           f"{light['turbidity']:.1f}" if "sun_elevation_deg" in light else "")
    return html.escape(f" · {light['mode']} light{sun}, exposure x{light['exposure']:.3g}")


def write_preview(out: Path, max_images: int | None = None) -> Path:
    ds = Layout.pinned(out)
    folder = ds.root / "preview"
    rows, settings = [], outputs.recorded_settings(read_json(ds.dataset_info).get("post") or {})
    for split in SPLITS:
        for raw, got in itertools.islice(coco_stream.split_groups(ds, split), max_images):  # streamed
            image = records.from_json(records.ImageEntry, raw)
            amodal = [records.from_json(records.AmodalAnnotation, a) for a in got["amodal"]]
            pan = records.from_json(records.PanopticEntry, got["panoptic"][0])
            sheet = contact_sheet(ds, split, image, pan, amodal, settings)
            rel = f"{split}/{Path(image.file_name).stem}.png"
            save_pil(sheet, folder / rel)
            n = len(amodal)
            rows.append(f"<h3>{html.escape(split)} · image {image.id} · {html.escape(image.file_name)} · "
                        f"{n} things{_light_caption(image)}</h3><img src='{html.escape(rel)}' style='max-width:100%'>")
    report = ensure_report(ds.root)  # the plots of the whole dataset, made again if the dataset changed
    page = ("<!doctype html><meta charset='utf-8'><title>front-render preview</title><body style='background:#222;"
            "color:#eee;font-family:sans-serif'><h1>front-render preview</h1><p><a style='color:#9cf' href="
            f"'{html.escape(os.path.relpath(report, folder))}'>dataset report: plots per split</a></p>"
            + "\n".join(rows) + "</body>")
    write_bytes(folder / "index.html", page.encode())
    return folder / "index.html"


# An optional output's own tile; without one, its decoded image as it is (uint8) or in depth colours
TILES: dict[str, Tile] = {"normals": normals_tile, "volume": volume_tile,
                          **{p.output.kind: p.tile for p in outputs.discovered() if p.tile}}
