"""EXR reading and writing (OpenEXR >= 3.3 API). Blender writes one part per render pass."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from .atomic import atomic_path


def read_passes(path: Path) -> dict[str, np.ndarray]:
    """Blender multilayer EXR -> {"Combined": HxWx4, "Depth": HxW, "IndexOB": HxW int32, ...}."""
    out: dict[str, dict[str, np.ndarray]] = {}
    with OpenEXR.File(str(path), separate_channels=True) as f:
        for part in f.parts:
            for name, ch in part.channels.items():
                layer_pass, _, chan = name.rpartition(".")
                pass_name = layer_pass.split(".", 1)[-1]
                out.setdefault(pass_name, {})[chan] = ch.pixels
    res = {}
    for pass_name, chans in out.items():
        if pass_name == "Object Index":
            res["IndexOB"] = np.rint(chans["X"]).astype(np.int32)
        elif pass_name == "Depth":
            res["Depth"] = chans["Z"].astype(np.float32)
        elif set(chans) >= {"R", "G", "B"}:
            res[pass_name] = np.stack([chans[c] for c in "RGBA" if c in chans], axis=-1)
        elif set(chans) >= {"X", "Y", "Z"}:  # vectors: Normal
            res[pass_name] = np.stack([chans[c] for c in "XYZ"], axis=-1).astype(np.float32)
    return res


def write_depth(path: Path, depth: np.ndarray) -> None:
    """Single-channel float32 EXR, channel Z."""
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(hdr, {"Z": np.ascontiguousarray(depth, dtype=np.float32)}) as f:
            f.write(str(tmp))


def write_vectors(path: Path, v: np.ndarray) -> None:
    """(H, W, 3) float32 EXR, channels X, Y, Z."""
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    chans = {c: np.ascontiguousarray(v[..., i], dtype=np.float32) for i, c in enumerate("XYZ")}
    with atomic_path(path) as tmp:
        with OpenEXR.File(hdr, chans) as f:
            f.write(str(tmp))


def read_vectors(path: Path) -> np.ndarray:
    with OpenEXR.File(str(path)) as f:
        ch = f.channels()
        if "XYZ" in ch:  # the OpenEXR module groups X, Y, Z into one RGB-like channel
            return np.asarray(ch["XYZ"].pixels, dtype=np.float32)
        return np.stack([np.asarray(ch[c].pixels, dtype=np.float32) for c in "XYZ"], axis=-1)


def read_depth(path: Path) -> np.ndarray:
    with OpenEXR.File(str(path)) as f:
        return np.asarray(f.channels()["Z"].pixels, dtype=np.float32)
