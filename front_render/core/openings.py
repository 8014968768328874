"""Doors and windows as a person sees them, from the pieces 3D-FRONT stores (docs/openings.md).

No field links an opening's meshes: its `Door`/`Window`/`BayWindow` frame parts, the `Pocket`
reveals lining it and the `Hole` that is the opening itself share a place in the wall. So the pieces
are grouped by overlapping boxes, each group becomes one opening with an oriented box (along the wall,
up, through the wall), and the opening is a door or a window by its parts, else by its sill height.
`Hole` meshes are never rendered: in real houses some are boxes that would close the opening. When an
opening has no `Pocket`, the box's sides are rendered in its place, so the wall is never seen as a crack.
"""

from __future__ import annotations

import numpy as np

from .categories import DOOR, VOID, WINDOW
from .raw_contract import OpeningSpec
from .scene import StuffMesh

PARTS = ("Door", "Window", "BayWindow", "Pocket", "Hole")
GROUP_GAP_M = 0.10  # pieces of one opening lie within this of each other (Pockets grow it by 3-6 cm)
WINDOW_SILL_M = 0.30  # an opening without Door or Window parts whose bottom is higher than this is a window
FLAT_M = 0.01  # a Hole thinner than this is the floor patch of a doorway: kept, like a threshold
THROUGH_EPS_M = 1e-3  # a surface this far behind the opening's room-side face is seen through it


def entry(op: OpeningSpec, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Ray parameter where each ray (world) enters the opening's box; inf where it misses it or starts
    inside it (a camera standing in a bay)."""
    A, o = np.array(op.axes), np.array(op.origin)
    p, d = (origins - o) @ A.T, dirs @ A.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (np.array(op.lo) - p) / d, (np.array(op.hi) - p) / d
    t1 = np.where(np.isnan(t1), -np.inf, t1)
    t2 = np.where(np.isnan(t2), np.inf, t2)
    t_in = np.minimum(t1, t2).max(axis=-1)
    t_out = np.maximum(t1, t2).min(axis=-1)
    return np.where((t_out >= t_in) & (t_in > 0), t_in, np.inf)


def _groups(parts: list[StuffMesh]) -> list[list[StuffMesh]]:
    """Union of pieces whose boxes, grown by GROUP_GAP_M / 2, overlap."""
    lo = np.array([m.vertices.min(0) for m in parts]) - GROUP_GAP_M / 2
    hi = np.array([m.vertices.max(0) for m in parts]) + GROUP_GAP_M / 2
    parent = list(range(len(parts)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(parts)):
        overlap = np.all((lo[i] <= hi[i + 1:]) & (lo[i + 1:] <= hi[i]), axis=1)
        for j in np.nonzero(overlap)[0] + i + 1:
            parent[root(int(j))] = root(i)
    out: dict[int, list[StuffMesh]] = {}
    for i, m in enumerate(parts):
        out.setdefault(root(i), []).append(m)
    return list(out.values())


def _box(meshes: list[StuffMesh], floor_y: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(origin, axes, lo, hi): the wall's direction is the long axis of the pieces' footprint."""
    v = np.concatenate([m.vertices for m in meshes])
    xz = v[:, [0, 2]] - v[:, [0, 2]].mean(0)
    _, _, vt = np.linalg.svd(xz, full_matrices=False)
    along = np.array([vt[0, 0], 0.0, vt[0, 1]])
    if abs(along[0]) < abs(along[2]):  # a stable sign: along points to +x, or to +z on x-constant walls
        along *= np.sign(along[2]) or 1.0
    else:
        along *= np.sign(along[0]) or 1.0
    up = np.array([0.0, 1.0, 0.0])
    through = np.cross(along, up)
    axes = np.stack([along, up, through])
    origin = np.array([0.0, floor_y, 0.0])
    local = (v - origin) @ axes.T
    return origin, axes, local.min(0), local.max(0)


def find(stuff: list[StuffMesh]) -> list[OpeningSpec]:
    """Every opening of a house, in a stable order (by its first piece in the JSON)."""
    parts = [m for m in stuff if m.mesh_type in PARTS and len(m.faces)]
    if not parts:
        return []
    floors = [m.vertices[:, 1].min() for m in stuff if m.mesh_type == "Floor"]
    floor_y = float(np.median(floors)) if floors else 0.0
    out = []
    for group in _groups(parts):
        types = {m.mesh_type for m in group}
        origin, axes, lo, hi = _box(group, floor_y)
        if types & {"Window", "BayWindow"}:
            cid = WINDOW
        elif "Door" in types:
            cid = DOOR
        else:
            cid = WINDOW if lo[1] > WINDOW_SILL_M else DOOR
        out.append(OpeningSpec(cid, [m.uid for m in group], origin.tolist(), axes.round(9).tolist(),
                               lo.round(6).tolist(), hi.round(6).tolist()))
    return out


def is_hidden(m: StuffMesh) -> bool:
    """A Hole with height: the opening's volume, not a surface anybody sees."""
    return m.mesh_type == "Hole" and float(np.ptp(m.vertices[:, 1])) >= FLAT_M


def lining(op: OpeningSpec, stuff_types: dict[str, str]) -> np.ndarray | None:
    """(T, 3, 3) world triangles of the reveal of an opening that has no Pocket: its two sides, its head
    and, above the floor, its sill; None when a Pocket lines it already."""
    if any(stuff_types.get(u) == "Pocket" for u in op.uids):
        return None
    (a0, y0, t0), (a1, y1, t1) = op.lo, op.hi
    quads = [[(a0, y0, t0), (a0, y1, t0), (a0, y1, t1), (a0, y0, t1)],  # sides, facing into the opening
             [(a1, y0, t0), (a1, y0, t1), (a1, y1, t1), (a1, y1, t0)],
             [(a0, y1, t0), (a1, y1, t0), (a1, y1, t1), (a0, y1, t1)]]  # head, facing down
    if y0 > FLAT_M:
        quads.append([(a0, y0, t0), (a0, y0, t1), (a1, y0, t1), (a1, y0, t0)])  # sill, facing up
    q = np.array(quads, dtype=np.float64) @ np.array(op.axes) + np.array(op.origin)
    return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def room_side(op: OpeningSpec, floors: list[np.ndarray], step: float = 0.3) -> int:
    """+1 when the room lies on the +through side of the opening, -1 on the other, 0 when both or
    neither are over a floor (an inner window, a window over a terrace): `floors` are (T, 3, 3) world
    triangles."""
    A, o = np.array(op.axes), np.array(op.origin)
    mid = np.array([(a + b) / 2 for a, b in zip(op.lo, op.hi, strict=True)])
    sides = []
    for sign, t in ((1, op.hi[2] + step), (-1, op.lo[2] - step)):
        p = o + np.array([mid[0], mid[1], t]) @ A
        sides.append(sign if any(over_floor(p, f) for f in floors) else 0)
    return sides[0] + sides[1] if 0 in sides else 0


def over_floor(p: np.ndarray, tris: np.ndarray) -> bool:
    """Whether world point `p` lies over (or under) any of the (T, 3, 3) triangles, seen from above."""
    a, b, c = tris[:, 0][:, [0, 2]], tris[:, 1][:, [0, 2]], tris[:, 2][:, [0, 2]]
    d = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        w1 = ((p[0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (p[2] - a[:, 1])) / d
        w2 = ((b[:, 0] - a[:, 0]) * (p[2] - a[:, 1]) - (p[0] - a[:, 0]) * (b[:, 1] - a[:, 1])) / d
    return bool(np.any((w1 >= 0) & (w2 >= 0) & (w1 + w2 <= 1)))


def portal(op: OpeningSpec, side: int) -> tuple[np.ndarray, list[float]]:
    """(light-to-world matrix in the 3D-FRONT frame, size) of an area light on the window's outer face,
    its -Z pointing into the room (`side`, from room_side), right-handed."""
    A, o = np.array(op.axes), np.array(op.origin)
    along, up, through = A
    x, z = (-along, -through) if side > 0 else (along, through)  # z points out: the light shines along -z
    face = op.lo[2] if side > 0 else op.hi[2]
    centre = o + np.array([(op.lo[0] + op.hi[0]) / 2, (op.lo[1] + op.hi[1]) / 2, face]) @ A
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, up, z, centre
    return m, [op.hi[0] - op.lo[0], op.hi[1] - op.lo[1]]


def resolve(stuff: list[StuffMesh]) -> tuple[list[StuffMesh], list[OpeningSpec]]:
    """(the layout meshes to render, the openings): Holes with height out, a lining in for each opening
    without a Pocket (a Pocket itself, of the opening's first piece's room and colour)."""
    found = find(stuff)
    types = {m.uid: m.mesh_type for m in stuff}
    first = {m.uid: m for m in stuff}
    kept = [m for m in stuff if not is_hidden(m)]
    for op in found:
        tri = lining(op, types)
        if tri is None:
            continue
        src, uid = first[op.uids[0]], f"{op.uids[0]}#lining"
        kept.append(StuffMesh(uid, "Pocket", VOID, src.room, tri.reshape(-1, 3),
                              np.arange(3 * len(tri)).reshape(-1, 3), None, src.color))
        op.uids.append(uid)
    return kept, found


def label(m: StuffMesh, openings: list[OpeningSpec], classes: str, plain: int) -> int:
    """The category of an opening's piece: its opening's (`extended`), else `plain` (the mesh type's)."""
    if classes == "extended":
        for op in openings:
            if m.uid in op.uids:
                return op.category_id
    return plain


def seen_through_windows(openings: list[OpeningSpec], origins: np.ndarray, dirs: np.ndarray,
                         t_hit: np.ndarray) -> np.ndarray:
    """Rays whose first surface (`t_hit`, inf = none) lies behind a window's room-side face, i.e. whose
    view passes through the window: the outdoors, the reveal, the far side. Bool per ray."""
    out = np.zeros(len(dirs), bool)
    for op in openings:
        if op.category_id == WINDOW:
            t_in = entry(op, origins, dirs)
            out |= np.isfinite(t_in) & (t_hit > t_in + THROUGH_EPS_M)
    return out
