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


MIDDLE_GREY = 0.18  # --lighting natural/mixed: each view's log-average luminance is exposed to this
CLIP_QUANTILE = 0.995  # ... and the shoulder's white rises so that at most 0.5 % of pixels clip
KNEE = 1.0  # above it, a logarithmic shoulder up to the white point
# The 99.5th percentile lands on this code, not 254: JPEG's error near white pushes a channel to 255
# (natural views of real-sized rooms: 1.8 % of pixels clipped in the JPEG with 254, 0.5 % with 250)
WHITE_CODE = 250
KNEE_Y = float(tonemap(np.array(KNEE, np.float32)))  # where the shoulder starts: the two curves meet there


def highlight_curve(x: np.ndarray, white: float) -> np.ndarray:
    """The camera mode's curve up to KNEE, then logarithmic up to `white`: a sky 100x brighter than the
    room keeps its gradient instead of rounding to 255 (Reinhard's shoulder is within 1 % of white from
    white/4 on)."""
    base = tonemap(x)
    if white <= TONE_WHITE:
        return base
    shoulder = KNEE_Y + (1 - KNEE_Y) * np.log(np.maximum(x, KNEE) / KNEE) / np.float32(np.log(white / KNEE))
    return np.where(x <= KNEE, base, shoulder).astype(np.float32)


def _white_point(q: float) -> float:
    """The white of highlight_curve that maps `q` to code WHITE_CODE, so that only pixels above `q` come
    near 255."""
    if q <= TONE_WHITE:
        return TONE_WHITE
    t = ((WHITE_CODE / 255 + 0.055) / 1.055) ** 2.4  # linear value of that sRGB code
    return KNEE * float(np.exp((1 - KNEE_Y) * np.log(q / KNEE) / (t - KNEE_Y)))


def exposed_to_srgb(combined: np.ndarray) -> tuple[np.ndarray, dict]:
    """Linear radiance of any brightness -> 8-bit sRGB, exposed per view: daylight, lamps and a sunlit
    floor span a range no fixed exposure holds. Returns the image and the exposure it used."""
    x = np.maximum(np.asarray(combined[..., :3], dtype=np.float32), 0.0)
    lum = x @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    lit = lum > 1e-6
    key = float(np.exp(np.mean(np.log(lum[lit])))) if lit.any() else 1.0
    exposure = MIDDLE_GREY / key
    x *= np.float32(exposure)
    white = _white_point(float(np.quantile(x.max(axis=-1), CLIP_QUANTILE)))
    return linear_to_srgb(highlight_curve(x, white)), {"exposure": round(exposure, 6), "white": round(white, 4),
                                                       "middle_grey": MIDDLE_GREY}


def dataset_srgb(combined: np.ndarray, exposure: str) -> tuple[np.ndarray, dict | None]:
    """A beauty render's RGB as the dataset has it, and the exposure record when the view was exposed on
    its own (`exposure`: SceneLights.exposure, auto with the house's light and with `--exposure auto`)."""
    if exposure == "auto":
        return exposed_to_srgb(combined)
    return beauty_to_srgb(combined), None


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
