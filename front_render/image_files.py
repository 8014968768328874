"""Per-view image files: sRGB JPEG, depth EXR + mm PNG, panoptic id PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from .atomic import atomic_path
from .exrio import write_depth

TONE_WHITE = 4.0  # linear radiance that maps to white; see tonemap()


def tonemap(rgb: np.ndarray, white: float = TONE_WHITE) -> np.ndarray:
    """Extended Reinhard per channel: a soft shoulder, so surfaces close to the camera-mounted light roll
    off instead of clipping while the far end of a room keeps its brightness."""
    x = np.maximum(np.asarray(rgb, dtype=np.float32), 0.0)
    return x * (1.0 + x / np.float32(white * white)) / (1.0 + x)


def linear_to_srgb(rgb: np.ndarray) -> np.ndarray:
    """Clip to [0, 1], then the sRGB OETF (Blender's 'Standard' view transform)."""
    c = np.clip(np.asarray(rgb, dtype=np.float32), 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, np.float32(1 / 2.4)) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def beauty_to_srgb(combined: np.ndarray) -> np.ndarray:
    """Cycles' linear RGB(A) radiance -> the dataset's 8-bit sRGB: tone curve, then the sRGB OETF."""
    return linear_to_srgb(tonemap(combined[..., :3]))


def save_pil(img: Image.Image, path: Path, **kw) -> None:
    fmt = {".jpg": "JPEG", ".png": "PNG"}[Path(path).suffix]
    with atomic_path(path) as tmp:
        img.save(tmp, format=fmt, **kw)


def save_png_rgb(rgb_u8: np.ndarray, path: Path) -> None:
    save_pil(Image.fromarray(rgb_u8), path)


def save_jpeg(rgb_u8: np.ndarray, path: Path) -> None:
    save_pil(Image.fromarray(rgb_u8), path, quality=95)


def save_depth(depth: np.ndarray, exr: Path, png_mm: Path | None = None) -> None:
    write_depth(exr, depth)
    if png_mm is not None:
        mm = np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16)
        save_pil(Image.fromarray(mm), png_mm)


def id_to_rgb(ids: np.ndarray) -> np.ndarray:
    ids = ids.astype(np.uint32)
    return np.stack([ids % 256, ids // 256 % 256, ids // 65536 % 256], axis=-1).astype(np.uint8)


def rgb_to_id(rgb: np.ndarray) -> np.ndarray:
    rgb = rgb.astype(np.uint32)
    return rgb[..., 0] + 256 * rgb[..., 1] + 65536 * rgb[..., 2]


def save_panoptic(ids: np.ndarray, path: Path) -> None:
    save_pil(Image.fromarray(id_to_rgb(ids)), path)


def save_gray(u8: np.ndarray, path: Path) -> None:
    save_pil(Image.fromarray(u8.astype(np.uint8)), path)
