"""Procedural 3D-FUTURE-style furniture for the sample houses: boxes composed into recognisable pieces.

Model frame as in 3D-FUTURE: metres, +Y up, origin at the bottom centre, front towards +Z.
"""

from __future__ import annotations

from collections.abc import Callable

Box = tuple[float, float, float, float, float, float]  # centre x, y, z, size x, y, z


def _legs(w, d, h, t=0.05, inset=0.04) -> list[Box]:
    xs, zs = w / 2 - inset - t / 2, d / 2 - inset - t / 2
    return [(sx * xs, h / 2, sz * zs, t, h, t) for sx in (-1, 1) for sz in (-1, 1)]


def table(w, d, h, top=0.04) -> list[Box]:
    return [(0, h - top / 2, 0, w, top, d), *_legs(w, d, h - top)]


def cabinet(w, h, d) -> list[Box]:
    return [(0, 0.04, 0, w - 0.04, 0.08, d - 0.04), (0, 0.08 + (h - 0.08) / 2, 0, w, h - 0.08, d),
            (0, h * 0.55, d / 2 + 0.01, w * 0.06, 0.12, 0.02)]


def bed(w, d) -> list[Box]:
    return [(0, 0.2, 0.02, w, 0.4, d - 0.04), (0, 0.48, 0.05, w - 0.06, 0.16, d - 0.14),
            (0, 0.55, -d / 2 + 0.04, w + 0.04, 1.1, 0.08), (0, 0.6, -d / 2 + 0.35, w * 0.7, 0.12, 0.35)]


def chair(w=0.45, d=0.48, seat=0.45, back=0.9) -> list[Box]:
    return [(0, seat - 0.03, 0, w, 0.06, d), *_legs(w, d, seat - 0.06, t=0.04, inset=0.01),
            (0, (seat + back) / 2, -d / 2 + 0.02, w, back - seat, 0.04)]


def sofa(w, d=0.9, seat=0.42, arms=(True, True)) -> list[Box]:
    out: list[Box] = [(0, seat / 2, 0.05, w, seat, d - 0.1), (0, 0.42 + 0.2, -d / 2 + 0.1, w, 0.8, 0.2)]
    for side, on in zip((-1, 1), arms, strict=True):
        if on:
            out.append((side * (w / 2 - 0.1), 0.31, 0.05, 0.2, 0.62, d - 0.1))
    return out


def l_sofa(w=2.4, d=0.9, ext=1.6) -> list[Box]:
    """Asymmetric: the chaise extends forward on the +X (right when facing the sofa's front) side."""
    cw = 0.9
    return [*sofa(w, d, arms=(True, False)), (w / 2 - cw / 2, 0.21, d / 2 + (ext - d) / 2, cw, 0.42, ext - d),
            (w / 2 - 0.1, 0.31, d / 2 + (ext - d) / 2, 0.2, 0.62, ext - d)]


def pendant_lamp(drop=0.7) -> list[Box]:
    return [(0, 0.12, 0, 0.42, 0.24, 0.42), (0, 0.24 + drop / 2, 0, 0.02, drop, 0.02),
            (0, 0.24 + drop + 0.02, 0, 0.14, 0.04, 0.14)]


def ceiling_lamp() -> list[Box]:
    return [(0, 0.06, 0, 0.6, 0.1, 0.6), (0, 0.13, 0, 0.2, 0.04, 0.2)]


def floor_lamp() -> list[Box]:
    return [(0, 0.02, 0, 0.3, 0.04, 0.3), (0, 0.75, 0, 0.03, 1.4, 0.03), (0, 1.5, 0, 0.4, 0.3, 0.4)]


def shelf(w, h, d, n=4) -> list[Box]:
    t = 0.03
    out = [(-w / 2 + t / 2, h / 2, 0, t, h, d), (w / 2 - t / 2, h / 2, 0, t, h, d), (0, h / 2, -d / 2 + 0.01, w, h, 0.02)]
    out += [(0, t / 2 + i * (h - t) / (n - 1), 0, w, t, d) for i in range(n)]
    return out


def desk(w=1.2, d=0.6, h=0.75) -> list[Box]:
    return [(0, h - 0.02, 0, w, 0.04, d), (-w / 2 + 0.2, (h - 0.04) / 2, 0, 0.4, h - 0.04, d - 0.04),
            (w / 2 - 0.03, (h - 0.04) / 2, 0, 0.04, h - 0.04, d - 0.04)]


def stool(r=0.36, h=0.45) -> list[Box]:
    return [(0, h - 0.04, 0, r, 0.08, r), *_legs(r, r, h - 0.08, t=0.04, inset=0.02)]


# class name (official 34-list spelling) -> (model_info spelling, super-category, builder)
CATALOGUE: dict[str, tuple[str, str, Callable[[int], list[Box]]]] = {
    "Double Bed": ("King-size Bed", "Bed", lambda v: bed(1.6 + 0.2 * v, 2.05)),
    "Nightstand": ("Nightstand", "Cabinet/Shelf/Desk", lambda v: cabinet(0.45, 0.5 + 0.05 * v, 0.4)),
    "Wardrobe": ("Wardrobe", "Cabinet/Shelf/Desk", lambda v: cabinet(1.2 + 0.3 * v, 2.0, 0.6)),
    "Pendant Lamp": ("Pendant Lamp", "Lighting", lambda v: pendant_lamp(0.6 + 0.2 * v)),
    "Ceiling Lamp": ("Ceiling Lamp", "Lighting", lambda v: ceiling_lamp()),
    "L-shaped Sofa": ("L-shaped Sofa", "Sofa", lambda v: l_sofa(2.4 + 0.2 * v)),
    "Three-Seat / Multi-person sofa": ("Three-Seat / Multi-seat Sofa", "Sofa", lambda v: sofa(2.1 + 0.1 * v)),
    "armchair": ("armchair", "Sofa", lambda v: sofa(0.85, 0.85)),
    "Tea Table": ("Coffee Table", "Cabinet/Shelf/Desk", lambda v: table(1.1 + 0.1 * v, 0.6, 0.42)),
    "TV Stand": ("TV Stand", "Cabinet/Shelf/Desk", lambda v: cabinet(1.6 + 0.2 * v, 0.5, 0.42)),
    "Dining Table": ("Dining Table", "Table", lambda v: table(1.4 + 0.2 * v, 0.85, 0.75)),
    "Dining Chair": ("Dining Chair", "Chair", lambda v: chair(0.44 + 0.02 * v)),
    "Sideboard / Side Cabinet / Console": ("Sideboard / Side Cabinet / Console Table", "Cabinet/Shelf/Desk",
                                           lambda v: cabinet(1.5, 0.85, 0.45)),
    "Desk": ("Desk", "Table", lambda v: desk(1.2 + 0.2 * v)),
    "Lounge Chair / Book-chair / Computer Chair": ("Lounge Chair / Cafe Chair / Office Chair", "Chair",
                                                   lambda v: chair(0.55, 0.55, 0.48, 1.05)),
    "Bookcase / jewelry Armoire": ("Bookcase / jewelry Armoire", "Cabinet/Shelf/Desk",
                                   lambda v: shelf(0.9, 1.9, 0.35, 5)),
    "Shelf": ("Shelf", "Cabinet/Shelf/Desk", lambda v: shelf(0.8, 0.9, 0.3, 3)),
    "Corner/Side Table": ("Corner/Side Table", "Cabinet/Shelf/Desk", lambda v: table(0.5, 0.5, 0.55)),
    "Footstool / Sofastool / Bed End Stool / Stool": ("Footstool / Sofastool / Bed End Stool / Stool",
                                                      "Pier/Stool", lambda v: stool()),
    "Drawer Chest / Corner cabinet": ("Drawer Chest / Corner cabinet", "Cabinet/Shelf/Desk",
                                      lambda v: cabinet(0.9, 1.1, 0.5)),
    "Floor Lamp": ("Floor Lamp", "Lighting", lambda v: floor_lamp()),  # not one of the 34: void
}


def box_mesh(boxes: list[Box]):
    """Vertices, per-face-corner UVs and quads (0-based indices into both; the OBJ writer adds 1) of a
    union of boxes, recentred so the origin is the bottom centre of the bounding box."""
    verts: list[tuple[float, float, float]] = []
    uvs: list[tuple[float, float]] = []
    quads: list[tuple[int, ...]] = []
    normals: list[tuple[int, int, int]] = []
    faces = [((0, 1, 0), [(-1, 1, -1), (-1, 1, 1), (1, 1, 1), (1, 1, -1)]),
             ((0, -1, 0), [(-1, -1, -1), (1, -1, -1), (1, -1, 1), (-1, -1, 1)]),
             ((1, 0, 0), [(1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1)]),
             ((-1, 0, 0), [(-1, -1, -1), (-1, -1, 1), (-1, 1, 1), (-1, 1, -1)]),
             ((0, 0, 1), [(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)]),
             ((0, 0, -1), [(-1, -1, -1), (-1, 1, -1), (1, 1, -1), (1, -1, -1)])]
    for cx, cy, cz, sx, sy, sz in boxes:
        for n, corners in faces:
            base = len(verts)
            for c in corners:
                verts.append((cx + c[0] * sx / 2, cy + c[1] * sy / 2, cz + c[2] * sz / 2))
            uvs += [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
            normals.append(n)
            quads.append(tuple(base + k for k in range(4)))
    xs, ys, zs = zip(*verts, strict=True)
    ox, oz, oy = (min(xs) + max(xs)) / 2, (min(zs) + max(zs)) / 2, min(ys)
    verts = [(x - ox, y - oy, z - oz) for x, y, z in verts]
    return verts, uvs, normals, quads


def subdivide(verts, uvs, quads, n: int):
    """Each quad into n x n quads, as 2 n² triangles (0-based indices shared by v and vt): dense models
    with the same shape, for benchmarks that need real-sized meshes."""
    import numpy as np

    V: list[tuple] = []
    T: list[tuple] = []
    tris: list[tuple[int, int, int]] = []
    g = np.linspace(0.0, 1.0, n + 1)
    for q in quads:
        c = np.array([verts[i] for i in q])
        t = np.array([uvs[i] for i in q])
        base = len(V)
        for b in g:  # bilinear grid over the quad, row by row
            for a in g:
                w = np.array([(1 - a) * (1 - b), a * (1 - b), a * b, (1 - a) * b])
                V.append(tuple(w @ c))
                T.append(tuple(w @ t))
        for j in range(n):
            for i in range(n):
                k = base + j * (n + 1) + i
                tris += [(k, k + 1, k + n + 2), (k, k + n + 2, k + n + 1)]
    return V, T, tris
