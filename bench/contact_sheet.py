"""A contact sheet of a whole dataset for a person to look at: every image's RGB beside its panoptic
labels (class colours), in a grid, one PNG.

    .venv/bin/python bench/contact_sheet.py OUT SHEET.png [--columns 4] [--width 240]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from front_render import categories
from front_render.image_files import rgb_to_id
from front_render.jsonio import read_json
from front_render.paths import SPLITS, Layout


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("sheet", type=Path)
    ap.add_argument("--columns", type=int, default=3)
    ap.add_argument("--width", type=int, default=240)
    a = ap.parse_args()
    ts = tiles(Layout(a.out), a.width)
    if not ts:
        raise SystemExit(f"{a.out}: no images")
    tw, th = ts[0][1].size
    rows = -(-len(ts) // a.columns)
    sheet = Image.new("RGB", (a.columns * tw + (a.columns - 1) * 4, rows * th + (rows - 1) * 4), (40, 40, 40))
    for k, (_, t) in enumerate(ts):
        sheet.paste(t, ((k % a.columns) * (tw + 4), (k // a.columns) * (th + 4)))
    a.sheet.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(a.sheet)
    print(f"{a.sheet}: {len(ts)} images")


if __name__ == "__main__":
    main()
