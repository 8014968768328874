"""Deterministic generator of the bundled stuff textures (CC0, made here): run it to rebuild
textures/{wall,floor,ceiling}/*.png and textures/manifest.json. Every texture tiles seamlessly:
all noise is periodic (FFT-filtered) and all patterns have integer periods over the tile.

    .venv/bin/python textures/generate.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

N = 256
ROOT = Path(__file__).resolve().parent


def noise(rng, scale: float, n: int = N) -> np.ndarray:
    """Periodic smooth noise in [0, 1]: white noise low-pass filtered in Fourier space."""
    f = np.fft.fftfreq(n)
    fx, fy = np.meshgrid(f, f)
    spec = np.fft.fft2(rng.standard_normal((n, n))) * np.exp(-(fx ** 2 + fy ** 2) * (scale ** 2) * 40)
    a = np.real(np.fft.ifft2(spec))
    return (a - a.min()) / (a.max() - a.min() + 1e-12)


def tint(gray: np.ndarray, color) -> np.ndarray:
    return np.clip(gray[..., None] * np.array(color)[None, None, :], 0, 1)


def grain(rng, base, var=0.08, scale=8.0):
    return base * (1 - var / 2 + var * noise(rng, scale))


def planks(rng, color, n_planks=4, n_seg=2):
    yy, xx = np.mgrid[0:N, 0:N] / N
    row = np.floor(yy * n_planks)
    offs = (row * 0.37) % 1.0
    seg = np.floor((xx + offs) * n_seg)
    shade = 0.85 + 0.15 * ((np.sin(row * 12.9898 + seg * 78.233) * 43758.5453) % 1.0)
    streak = 0.9 + 0.1 * np.sin(2 * np.pi * (yy * n_planks * 6 + 0.3 * noise(rng, 4)))
    gap = ((yy * n_planks) % 1.0 < 0.03) | (((xx + offs) * n_seg) % 1.0 < 0.01)
    g = shade * streak * np.where(gap, 0.55, 1.0)
    return tint(g, color)


def tiles(rng, color, n=4, grout=0.03, grout_color=0.75):
    yy, xx = np.mgrid[0:N, 0:N] / N
    gx, gy = (xx * n) % 1.0, (yy * n) % 1.0
    line = (gx < grout) | (gy < grout)
    cell = np.floor(xx * n) * 7 + np.floor(yy * n) * 13
    shade = 0.93 + 0.07 * ((np.sin(cell * 12.9898) * 43758.5453) % 1.0)
    g = np.where(line, grout_color, shade * grain(rng, 1.0, 0.05, 3))
    return tint(g, color)


def herringbone(rng, color, n=4):
    yy, xx = np.mgrid[0:N, 0:N] / N
    u, v = (xx + yy) * n, (xx - yy) * n
    a = np.floor(u) + np.floor(v)
    g = np.where(a % 2 == 0, 0.8 + 0.2 * (v % 1.0 > 0.5), 0.75 + 0.2 * (u % 1.0 > 0.5))
    g = g * (0.9 + 0.1 * noise(rng, 6))
    edge = ((u % 1.0) < 0.02) | ((v % 1.0) < 0.02)
    return tint(np.where(edge, 0.5, g), color)


def speckle(rng, color, var=0.25, scale=1.5, fine=0.1):
    g = 1 - var / 2 + var * noise(rng, scale) + fine * (rng.random((N, N)) - 0.5)
    return tint(g, color)


def stripes(rng, color, color2, n=8, width=0.5):
    xx = np.mgrid[0:N, 0:N][1] / N
    s = ((xx * n) % 1.0) < width
    img = np.where(s[..., None], np.array(color), np.array(color2))
    return img * (0.96 + 0.04 * noise(rng, 3))[..., None]


def dots(rng, color, color2, n=8, r=0.18):
    yy, xx = np.mgrid[0:N, 0:N] / N
    gx, gy = (xx * n) % 1.0 - 0.5, (yy * n) % 1.0 - 0.5
    d = np.sqrt(gx ** 2 + gy ** 2) < r
    return np.where(d[..., None], np.array(color2), np.array(color)) * (0.97 + 0.03 * noise(rng, 3))[..., None]


def bricks(rng, color, rows=8, cols=4):
    yy, xx = np.mgrid[0:N, 0:N] / N
    row = np.floor(yy * rows)
    offs = (row % 2) * 0.5 / cols
    cell = np.floor((xx + offs) * cols) * 31 + row * 17
    shade = 0.8 + 0.2 * ((np.sin(cell * 12.9898) * 43758.5453) % 1.0)
    mortar = ((yy * rows) % 1.0 < 0.08) | (((xx + offs) * cols) % 1.0 < 0.04)
    g = np.where(mortar, 1.0, shade * (0.9 + 0.1 * noise(rng, 5)))
    img = tint(g, color)
    img[mortar] = [0.78, 0.76, 0.72]
    return img


def panels(rng, color, n=2, frame=0.04):
    yy, xx = np.mgrid[0:N, 0:N] / N
    gx, gy = (xx * n) % 1.0, (yy * n) % 1.0
    edge = (gx < frame) | (gy < frame)
    bevel = (gx < frame * 1.6) | (gy < frame * 1.6)
    g = np.where(edge, 0.72, np.where(bevel, 0.9, 1.0)) * (0.97 + 0.03 * noise(rng, 4))
    return tint(g, color)


def slats(rng, color, n=16):
    yy, xx = np.mgrid[0:N, 0:N] / N
    s = (xx * n) % 1.0
    g = np.where(s < 0.12, 0.45, 0.85 + 0.15 * noise(rng, 6)) * (0.95 + 0.05 * np.sin(2 * np.pi * yy * 3))
    return tint(g, color)


# (class, name, tile size in metres, builder)
LIBRARY = [
    ("floor", "oak_planks", 1.2, lambda r: planks(r, (0.62, 0.45, 0.3))),
    ("floor", "walnut_planks", 1.2, lambda r: planks(r, (0.4, 0.27, 0.18), 5)),
    ("floor", "herringbone_parquet", 0.8, lambda r: herringbone(r, (0.66, 0.5, 0.33))),
    ("floor", "white_ceramic_tiles", 1.2, lambda r: tiles(r, (0.9, 0.9, 0.88), 2)),
    ("floor", "grey_stone_tiles", 1.6, lambda r: tiles(r, (0.55, 0.55, 0.56), 2, 0.015, 0.4)),
    ("floor", "beige_carpet", 0.5, lambda r: speckle(r, (0.72, 0.66, 0.56), 0.1, 0.4, 0.25)),
    ("floor", "polished_concrete", 2.0, lambda r: speckle(r, (0.6, 0.6, 0.58), 0.3, 3)),
    ("floor", "terracotta_tiles", 0.9, lambda r: tiles(r, (0.7, 0.38, 0.25), 3, 0.04, 0.6)),
    ("floor", "marble", 1.5, lambda r: speckle(r, (0.88, 0.87, 0.85), 0.35, 1.0, 0.02)),
    ("wall", "white_plaster", 1.0, lambda r: speckle(r, (0.9, 0.89, 0.86), 0.08, 1.5, 0.05)),
    ("wall", "warm_beige_paint", 1.0, lambda r: speckle(r, (0.86, 0.78, 0.65), 0.05, 2, 0.03)),
    ("wall", "sage_paint", 1.0, lambda r: speckle(r, (0.64, 0.72, 0.62), 0.05, 2, 0.03)),
    ("wall", "blue_grey_paint", 1.0, lambda r: speckle(r, (0.62, 0.68, 0.75), 0.05, 2, 0.03)),
    ("wall", "striped_wallpaper", 0.6, lambda r: stripes(r, (0.85, 0.82, 0.74), (0.78, 0.72, 0.62))),
    ("wall", "dotted_wallpaper", 0.5, lambda r: dots(r, (0.83, 0.85, 0.82), (0.6, 0.66, 0.62))),
    ("wall", "red_brick", 1.0, lambda r: bricks(r, (0.62, 0.3, 0.22))),
    ("wall", "white_brick", 1.0, lambda r: bricks(r, (0.9, 0.88, 0.84))),
    ("wall", "oak_wall_panels", 1.2, lambda r: slats(r, (0.66, 0.5, 0.35), 8)),
    ("ceiling", "white_paint", 1.0, lambda r: speckle(r, (0.93, 0.93, 0.92), 0.04, 2, 0.02)),
    ("ceiling", "warm_white_paint", 1.0, lambda r: speckle(r, (0.94, 0.91, 0.85), 0.04, 2, 0.02)),
    ("ceiling", "stucco", 0.6, lambda r: speckle(r, (0.9, 0.89, 0.87), 0.15, 0.3, 0.15)),
    ("ceiling", "acoustic_tiles", 1.2, lambda r: tiles(r, (0.9, 0.9, 0.9), 2, 0.02, 0.6)),
    ("ceiling", "square_panels", 1.2, lambda r: panels(r, (0.92, 0.92, 0.9))),
    ("ceiling", "wood_slats", 1.0, lambda r: slats(r, (0.7, 0.55, 0.38))),
    ("ceiling", "grey_paint", 1.0, lambda r: speckle(r, (0.78, 0.78, 0.78), 0.04, 2, 0.02)),
    ("ceiling", "plaster_coffers", 1.5, lambda r: panels(r, (0.9, 0.88, 0.84), 3, 0.06)),
    ("wall", "white_wall_tiles", 0.6, lambda r: tiles(r, (0.92, 0.93, 0.92), 3, 0.02, 0.7)),
]
# Where each texture suits (front_render.textures.ROOM_GROUPS; "any": every room; none: feature walls
# only), how often it is drawn there, and whether it may be a feature wall.
SUITS: dict[str, tuple[list[str], float, bool]] = {
    "oak_planks": (["bedroom", "living", "hall", "other"], 3, False),
    "walnut_planks": (["bedroom", "living"], 2, False),
    "herringbone_parquet": (["bedroom", "living", "hall"], 2, False),
    "white_ceramic_tiles": (["kitchen", "bathroom"], 3, False),
    "grey_stone_tiles": (["kitchen", "bathroom", "hall", "other"], 2, False),
    "beige_carpet": (["bedroom"], 2, False),
    "polished_concrete": (["living", "kitchen", "hall", "other"], 1, False),
    "terracotta_tiles": (["kitchen", "other"], 1, False),
    "marble": (["living", "hall", "bathroom"], 1, False),
    "white_plaster": (["any"], 4, False),
    "warm_beige_paint": (["any"], 3, False),
    "sage_paint": (["bedroom", "living", "hall"], 1, False),
    "blue_grey_paint": (["bedroom", "living", "bathroom"], 1, False),
    "striped_wallpaper": (["bedroom", "living"], 1, True),
    "dotted_wallpaper": (["bedroom"], 1, False),
    "red_brick": ([], 1, True),
    "white_brick": (["kitchen"], 1, True),
    "oak_wall_panels": ([], 1, True),
    "white_wall_tiles": (["kitchen", "bathroom"], 3, False),
    "white_paint": (["any"], 4, False),
    "warm_white_paint": (["any"], 2, False),
    "grey_paint": (["kitchen", "bathroom", "hall", "other"], 1, False),
    "stucco": (["bedroom", "living"], 1, False),
    "plaster_coffers": (["living"], 1, False),
    "square_panels": (["kitchen", "bathroom", "hall", "other"], 1, False),
    "acoustic_tiles": (["hall", "other"], 1, False),
    "wood_slats": (["living"], 1, False),
}


def main() -> None:
    manifest = []
    for i, (cls, name, tile, build) in enumerate(LIBRARY):
        rng = np.random.default_rng(1000 + i)
        img = np.clip(build(rng), 0, 1)
        (ROOT / cls).mkdir(exist_ok=True)
        Image.fromarray((img * 255).round().astype(np.uint8)).save(ROOT / cls / f"{name}.png", optimize=True)
        rooms, weight, feature = SUITS[name]
        manifest.append({"name": name, "class": cls, "file": f"{cls}/{name}.png", "tile_m": tile, "rooms": rooms,
                         "weight": weight, "feature": feature, "licence": "CC0-1.0",
                         "source": "textures/generate.py (front-render)"})
    (ROOT / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")


if __name__ == "__main__":
    main()
