"""Just enough OBJ reading for pure-Python stages: the vertex positions of raw_model.obj."""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

import numpy as np

_MTLLIB = re.compile(rb"^[ \t]*mtllib\b[^\n]*", re.M)
_FACE = re.compile(rb"^[ \t]*f[ \t]", re.M)


def count_faces(data: bytes) -> int:
    return len(_FACE.findall(data))


def without_mtllib(data: bytes) -> bytes | None:
    """The OBJ with its `mtllib` lines commented out, or None when it has none. Materials come from
    texture.png alone, so an importer must never follow an mtllib (it may point anywhere)."""
    out, n = _MTLLIB.subn(b"# mtllib ignored by front-render", data)
    return out if n else None


@lru_cache(maxsize=512)
def read_vertices(path: Path) -> np.ndarray:
    """(N, 3) float64 of the `v` lines; raises ValueError naming the file when there are none."""
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            if line.startswith("v ") or line.startswith("v\t"):
                try:
                    parts = line.split()
                    rows.append((float(parts[1]), float(parts[2]), float(parts[3])))
                except (ValueError, IndexError):
                    raise ValueError(f"{path}: line {n}: malformed vertex {line.strip()[:60]!r}") from None
    if not rows:
        raise ValueError(f"{path}: no vertices")
    v = np.array(rows)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{path}: non-finite vertex")
    return v


def bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    v = read_vertices(Path(path))
    return v.min(0), v.max(0)


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


@lru_cache(maxsize=512)
def read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles (fan-triangulated, 0-based) of an OBJ."""
    verts = read_vertices(path)
    tris = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            if line.startswith("f "):
                try:
                    idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                except ValueError:
                    raise ValueError(f"{path}: line {n}: malformed face {line.strip()[:60]!r}") from None
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                tris += [(idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1)]
    t = np.array(tris, dtype=np.int64).reshape(-1, 3)
    if len(t) == 0 or t.min() < 0 or t.max() >= len(verts):
        raise ValueError(f"{path}: no faces, or a face index outside 1..{len(verts)}")
    return verts, t
