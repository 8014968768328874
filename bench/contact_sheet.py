"""A contact sheet of a whole dataset for a person to look at: every image's RGB beside its panoptic
labels (class colours) and its mean brightness, in a grid, one PNG.

    .venv/bin/python bench/contact_sheet.py SHEET.png --dataset OUT
    .venv/bin/python bench/contact_sheet.py SHEET.png --data data/bench --lighting natural   # builds first
    make sheets        # bench/results/sheet_{camera,natural,mixed}.png of the benchmark houses
"""

from __future__ import annotations

import argparse
import logging
import shutil
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from front_render.cli import main as front_render
from front_render.core import categories
from front_render.core.image_files import rgb_to_id
from front_render.core.jsonio import read_json
from front_render.core.paths import SPLITS, Layout


def tiles(ds: Layout, width: int) -> list[tuple[str, Image.Image]]:
    out = []
    for split in SPLITS:
        p = ds.annotations("panoptic", split)
        if not p.exists():
            continue
        pan = read_json(p)
        segs = {a["image_id"]: a["segments_info"] for a in pan["annotations"]}
        for im in pan["images"]:
            stem = Path(im["file_name"]).stem
            rgb = Image.open(ds.path("images", split, stem)).convert("RGB")
            ids = rgb_to_id(np.array(Image.open(ds.path("panoptic", split, stem)).convert("RGB")))
            lab = np.zeros((*ids.shape, 3), np.uint8)
            for s in segs[im["id"]]:
                lab[ids == s["id"]] = categories.BY_ID[s["category_id"]].color
            h = round(width * rgb.height / rgb.width)
            pair = Image.new("RGB", (2 * width, h + 12), "black")
            pair.paste(rgb.resize((width, h)), (0, 12))
            pair.paste(Image.fromarray(lab).resize((width, h), Image.NEAREST), (width, 12))
            mean = float(np.asarray(rgb.convert("L")).mean())
            ImageDraw.Draw(pair).text((2, 0), f"{stem[:8]}_{im['view_index']}  mean {mean:.0f}", fill="white")
            out.append((stem, pair))
    return out


def sheet(ds: Layout, columns: int, width: int) -> Image.Image:
    ts = tiles(ds, width)
    if not ts:
        raise SystemExit(f"{ds.root}: no images")
    tw, th = ts[0][1].size
    rows = -(-len(ts) // columns)
    out = Image.new("RGB", (columns * tw + (columns - 1) * 4, rows * th + (rows - 1) * 4), (40, 40, 40))
    for k, (_, t) in enumerate(ts):
        out.paste(t, ((k % columns) * (tw + 4), (k // columns) * (th + 4)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sheet", type=Path)
    ap.add_argument("--dataset", type=Path, help="an existing OUT")
    ap.add_argument("--data", type=Path, help="build these houses (3D-FRONT, 3D-FUTURE-model, camera_data.json)")
    ap.add_argument("--lighting", default="camera")
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--columns", type=int, default=3)
    ap.add_argument("--width", type=int, default=240)
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    tmp = None
    if a.dataset is None:
        if a.data is None:
            raise SystemExit("give --dataset OUT or --data DIR")
        tmp = Path(tempfile.mkdtemp(prefix="fr-sheet-"))
        a.dataset = tmp / "out"
        rc = front_render(["build", "--front", str(a.data / "3D-FRONT"), "--future", str(a.data / "3D-FUTURE-model"),
                           "--cameras", str(a.data / "camera_data.json"), "--out", str(a.dataset), "--resolution",
                           a.resolution, "--lighting", a.lighting, "--classes", "extended", "--keep-empty"])
        if rc:
            raise SystemExit(f"build failed ({rc})")
    try:
        img = sheet(Layout(a.dataset), a.columns, a.width)
        a.sheet.parent.mkdir(parents=True, exist_ok=True)
        img.save(a.sheet)
        print(f"{a.sheet}: {img.size[0]}x{img.size[1]}")
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
