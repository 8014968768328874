"""COCO RLE helpers around pycocotools (Fortran-ordered uint8 in, str counts out)."""

from __future__ import annotations

import numpy as np
from pycocotools import mask as mask_utils


def encode(mask: np.ndarray) -> dict:
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    rle["counts"] = rle["counts"].decode("ascii")
    return rle


def decode(rle: dict) -> np.ndarray:
    return mask_utils.decode(rle).astype(bool)


def bbox(mask: np.ndarray) -> list[float]:
    """xywh in pixels (COCO), [0,0,0,0] for an empty mask."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))  # no per-pixel indices
    if len(cols) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    return [float(cols[0]), float(rows[0]), float(cols[-1] - cols[0] + 1), float(rows[-1] - rows[0] + 1)]


def rle_problem(counts: str, height: int, width: int) -> str | None:
    """Why a compressed RLE string is not a mask of this size, or None. pycocotools trusts it: a string
    that ends inside a number reads past its end (a hang or a crash), and counts that sum past H×W write
    past the mask. Checked in linear time, in numpy."""
    b = np.frombuffer(counts.encode("latin-1", "replace"), np.uint8).astype(np.int64) - 48
    if len(b) == 0:
        return "empty counts" if height * width else None
    if b.min() < 0 or b.max() > 63:
        return "counts hold characters outside COCO's RLE alphabet ('0'..'o')"
    more = (b & 0x20) != 0
    if more[-1]:
        return "counts end in the middle of a number"
    ends = np.flatnonzero(~more)
    starts = np.r_[0, ends[:-1] + 1]
    digits = ends - starts + 1
    if digits.max() > 13:
        return "a count has more digits than any mask needs"
    x = np.zeros(len(ends), np.int64)
    for j in range(int(digits.max())):  # the j-th 5-bit digit of every number that has one
        has = digits > j
        x[has] += (b[starts[has] + j] & 0x1F) << (5 * j)
    sign = (b[ends] & 0x10) != 0
    x[sign] -= np.int64(1) << (5 * digits[sign])  # the last digit's 0x10 bit: a negative number
    cnts = x.copy()
    cnts[3::2] = np.cumsum(x[1::2])[1:]  # counts after the second are deltas to the one two places back
    cnts[2::2] = np.cumsum(x[2::2])
    if (cnts < 0).any():
        return "a negative run length"
    if int(cnts.sum()) != height * width:
        return f"run lengths sum to {int(cnts.sum())}, not {height}×{width} = {height * width}"
    return None
