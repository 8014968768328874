"""Just enough OBJ reading for pure-Python stages: the vertex positions of raw_model.obj."""

from __future__ import annotations

import re
import warnings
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


MAX_COORD = 1000.0  # metres: |x|, |y| or |z| beyond it refuses the model
_V_LINE = re.compile(rb"^v[ \t]+([^\n]*)", re.M)
_F_LINE = re.compile(rb"^f[ \t]+([^\n]*)", re.M)
_INDEX = re.compile(rb"(-?\d+)(?:/[^ \t\r]*)?")
_SLASHED = re.compile(rb"/[^ \t\r\n]*")


def _numbers(text: bytes, dtype, expect: int) -> np.ndarray | None:
    """Whitespace-separated numbers parsed in C, or None when there are not exactly `expect` of them
    (a malformed or unusual file: the careful path then says what is wrong)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpy warns when it stops early; the count check decides
        a = np.fromstring(text, sep=" ", dtype=dtype)
    return a if len(a) == expect else None


def _version(path: Path) -> tuple[Path, int, int]:
    """The cache key of a file's content: a model edited in place (another size or mtime) is read again,
    even by a long-lived process (a notebook, a test session)."""
    st = Path(path).stat()
    return Path(path), st.st_size, st.st_mtime_ns


def read_vertices(path: Path) -> np.ndarray:
    """(N, 3) float64 of the `v` lines; raises ValueError naming the file (and line) when they are bad."""
    return _read_vertices(*_version(path))


@lru_cache(maxsize=512)
def _read_vertices(path: Path, size: int, mtime_ns: int) -> np.ndarray:
    rows = _V_LINE.findall(Path(path).read_bytes())
    v = _numbers(b" ".join(rows), np.float64, 3 * len(rows))  # x y z on every line: the common case
    if v is None:  # some lines carry more (w, or vertex colours), or a line is malformed
        try:
            v = np.array([r.split(None, 3)[:3] for r in rows], dtype=np.float64)
            if v.ndim != 2 or v.shape[1] != 3:
                raise ValueError(f"{path}: a vertex with fewer than 3 coordinates")
        except ValueError:
            _bad_vertex_line(path)
            raise
    v = v.reshape(-1, 3)
    if len(v) == 0:
        raise ValueError(f"{path}: no vertices")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{path}: non-finite vertex")
    if (far := np.abs(v).max()) > MAX_COORD:  # a furniture model is metres across: this is damage
        raise ValueError(f"{path}: a vertex at {far:.3g} m from the model origin (more than {MAX_COORD:g} m)")
    return v


def _bad_vertex_line(path: Path) -> None:
    """Raise the ValueError that names the first malformed `v` line."""
    for n, line in enumerate(Path(path).read_bytes().split(b"\n"), 1):
        if line.startswith((b"v ", b"v\t")):
            parts = line.split()
            try:
                [float(x) for x in parts[1:4]]
                ok = len(parts) >= 4
            except ValueError:
                ok = False
            if not ok:
                raise ValueError(f"{path}: line {n}: malformed vertex {line.strip()[:60].decode(errors='replace')!r}")


def bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    v = read_vertices(Path(path))
    return v.min(0), v.max(0)


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles (fan-triangulated, 0-based) of an OBJ. Triangle-only files (what 3D-FUTURE
    ships) parse in one regular-expression pass; polygons go line by line."""
    return _read_mesh(*_version(path))


@lru_cache(maxsize=512)
def _read_mesh(path: Path, size: int, mtime_ns: int) -> tuple[np.ndarray, np.ndarray]:
    verts = read_vertices(path)
    lines = _F_LINE.findall(Path(path).read_bytes())
    sizes = [len(line.split()) for line in lines]
    if any(n < 3 for n in sizes):
        raise ValueError(f"{path}: a face with fewer than 3 vertices")
    t = _numbers(_SLASHED.sub(b"", b" ".join(lines)), np.int64, 3 * len(lines)) if all(n == 3 for n in sizes) else None
    if t is not None:
        t = t.reshape(-1, 3)
    else:
        idx = [[int(i) for i in _INDEX.findall(line)] for line in lines]
        t = np.array([(f[0], f[k], f[k + 1]) for f in idx for k in range(1, len(f) - 1)], dtype=np.int64).reshape(-1, 3)
    t = np.where(t > 0, t - 1, len(verts) + t)
    if len(t) == 0 or t.min() < 0 or t.max() >= len(verts):
        raise ValueError(f"{path}: no faces, or a face index outside 1..{len(verts)}")
    return verts, t
