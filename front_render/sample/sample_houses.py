"""`front-render sample`: small houses in exactly the 3D-FRONT / 3D-FUTURE layout, so everything runs
out of the box. Deterministic for a seed. Includes the real data's quirks on purpose (see
docs/front3d_format.md, the sample generator): a valid=false item, a door furniture without `valid`, a dangling ref, a
Cabinet mesh with string numbers and null uvs, duplicate furniture entries, junk floor normals.
"""

from __future__ import annotations

import math
import random
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from ..core.atomic import write_json
from . import shapes

ROOM_PLANS = {
    "MasterBedroom": [("Double Bed", "back"), ("Nightstand", "back-left"), ("Nightstand", "back-right"),
                      ("Wardrobe", "left"), ("Pendant Lamp", "ceiling"), ("Footstool / Sofastool / Bed End Stool / Stool", "front")],
    "LivingRoom": [("L-shaped Sofa", "back"), ("Tea Table", "centre"), ("TV Stand", "front"), ("armchair", "right"),
                   ("Ceiling Lamp", "ceiling"), ("Floor Lamp", "back-left"), ("Corner/Side Table", "back-right")],
    "DiningRoom": [("Dining Table", "centre"), ("Dining Chair", "chairs"), ("Sideboard / Side Cabinet / Console", "back"),
                   ("Pendant Lamp", "ceiling"), ("Drawer Chest / Corner cabinet", "right")],
    "Library": [("Desk", "back"), ("Lounge Chair / Book-chair / Computer Chair", "desk-chair"),
                ("Bookcase / jewelry Armoire", "left"), ("Shelf", "right"), ("Three-Seat / Multi-person sofa", "front"),
                ("Ceiling Lamp", "ceiling")],
}
WALL_T = 0.12
DOOR_TOP = 2.05


def _uuid(rng: random.Random) -> str:
    return str(uuid.UUID(int=rng.getrandbits(128), version=4))


def write_model(folder: Path, boxes, color, rng: random.Random, faces: int | None = None) -> list[float]:
    """raw_model.obj, normalized_model.obj, model.mtl, texture.png, image.jpg; returns the bbox extents.
    `faces`: a dense model of about that many triangles with a 1024² texture, like real 3D-FUTURE ones."""
    folder.mkdir(parents=True, exist_ok=True)
    verts, uvs, normals, quads = shapes.box_mesh(boxes)
    if faces:
        n = max(1, math.ceil(math.sqrt(faces / (2 * len(quads)))))
        verts, uvs, quads = shapes.subdivide(verts, uvs, quads, n)
        normals = [(0, 1, 0)]  # real OBJs' normals are not read by anyone here
    v = np.array(verts)
    lo, hi = v.min(0), v.max(0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2

    def obj(vs) -> str:
        lines = ["# OBJ Exporter v1.2 by T3D(fixed 2019-08-19)", "mtllib model.mtl", "usemtl material_0"]
        lines += [f"v  {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vs]
        lines += [f"vt  {a:.4f} {b:.4f}" for a, b in uvs]
        lines += [f"vn  {a} {b} {c}" for a, b, c in normals]
        lines.append("g solid_001")
        lines += ["f  " + " ".join(f"{i + 1}/{i + 1}/{min(k, len(normals) - 1) + 1}" for i in q)
                  for k, q in enumerate(quads)]
        return "\n".join(lines) + "\n"

    (folder / "raw_model.obj").write_text(obj(verts))
    (folder / "normalized_model.obj").write_text(obj(((v - centre) / half).tolist()))
    (folder / "model.mtl").write_text("newmtl material_0\nKd 0.8 0.8 0.8\nmap_Kd texture.png\n")
    # A woven texture with a darker border, so UV mapping and orientation are visible in renders.
    n = 1024 if faces else 64
    yy, xx = np.mgrid[0:n, 0:n]
    weave = 0.85 + 0.15 * ((xx // (n // 8) + yy // (n // 8)) % 2)
    edge = 3 * n // 64
    border = np.where((xx < edge) | (yy < edge) | (xx > n - 1 - edge) | (yy > n - 1 - edge), 0.6, 1.0)
    if faces:
        noise = np.random.default_rng(rng.getrandbits(32)).random((n, n)) * 0.08
    else:
        noise = np.array([[rng.random() for _ in range(n)] for _ in range(n)]) * 0.08
    img = np.clip((np.array(color)[None, None, :] * (weave * border - noise)[..., None]) * 255, 0, 255)
    Image.fromarray(img.astype(np.uint8)).save(folder / "texture.png")
    Image.fromarray(img.astype(np.uint8)).resize((128, 128)).save(folder / "image.jpg", quality=85)
    return (hi - lo).round(6).tolist()


def wall_pieces(length: float, height: float, openings: list[tuple[float, float, float, float]]):
    """Rectangles (s0, s1, y0, y1) covering a wall of `length` x `height` minus the openings."""
    pieces, s = [], 0.0
    for s0, s1, y0, y1 in sorted(openings):
        if s0 > s:
            pieces.append((s, s0, 0.0, height))
        if y0 > 0:
            pieces.append((s0, s1, 0.0, y0))
        if y1 < height:
            pieces.append((s0, s1, y1, height))
        s = s1
    if s < length:
        pieces.append((s, length, 0.0, height))
    return pieces


class _MeshBuilder:
    """Appends layout meshes to a house in the real flat-array format."""

    def __init__(self, house: dict):
        self.house = house

    def add(self, uid: str, mtype: str, quads: list[list[tuple]], material: str, uv_axes=(0, 1),
            junk_normal=False, as_strings=False, null_uv=False) -> str:
        xyz: list[tuple] = []
        faces: list[int] = []
        uv: list[tuple] = []
        normal: list[tuple] = []
        for q in quads:
            base = len(xyz)
            p = np.array(q, dtype=float)
            n = np.cross(p[1] - p[0], p[2] - p[0])
            n = n / np.linalg.norm(n)
            for v in q:
                xyz.append(v)
                uv.append((v[uv_axes[0]], v[uv_axes[1]]))
                normal.append(tuple(np.add(q[0], n)) if junk_normal else tuple(n))
            faces += [base, base + 1, base + 2, base, base + 2, base + 3]

        def flat(vals):
            out = [round(float(c), 5) for t in vals for c in t]
            return [f"{c:.5f}" for c in out] if as_strings else out

        uvs = flat(uv)
        if null_uv:
            uvs[1] = None
        self.house["mesh"].append({"aid": [], "jid": "", "uid": uid, "xyz": flat(xyz), "normal": flat(normal),
                                   "uv": uvs, "faces": faces, "material": material, "type": mtype})
        return uid


def _wall_quads(p0, p1, height, openings, inward):
    """Quads of a vertical wall from p0 to p1 (x, z) with openings, winding so the normal is `inward`."""
    p0, p1 = np.array(p0, float), np.array(p1, float)
    length = float(np.linalg.norm(p1 - p0))
    d = (p1 - p0) / length
    quads = []
    for s0, s1, y0, y1 in wall_pieces(length, height, openings):
        a, b = p0 + d * s0, p0 + d * s1
        q = [(a[0], y0, a[1]), (b[0], y0, b[1]), (b[0], y1, b[1]), (a[0], y1, a[1])]
        n = np.cross(np.subtract(q[1], q[0]), np.subtract(q[2], q[0]))
        if np.dot(n, [inward[0], 0, inward[1]]) < 0:
            q = q[::-1]
        quads.append(q)
    return quads


def _reveal(x0, x1, z0, z1, y0, y1, axis):
    """Inner faces of an opening through a wall (door/window frame) between two wall planes."""
    if axis == "x":  # wall plane is x = const; opening spans z in [z0, z1]
        sides = [[(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0)],
                 [(x0, y0, z1), (x0, y1, z1), (x1, y1, z1), (x1, y0, z1)],
                 [(x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)]]
    else:  # wall plane z = const; opening spans x in [x0, x1]
        sides = [[(x0, y0, z0), (x0, y1, z0), (x0, y1, z1), (x0, y0, z1)],
                 [(x1, y0, z0), (x1, y0, z1), (x1, y1, z1), (x1, y1, z0)],
                 [(x0, y1, z0), (x0, y1, z1), (x1, y1, z1), (x1, y1, z0)]]
    if y0 > 0:
        sides.append([(x0, y0, z0), (x0, y0, z1), (x1, y0, z1), (x1, y0, z0)][:: 1 if axis == "x" else -1])
    return sides


FRAME_M = 0.05  # width of a window frame's or door jamb's strip


def _box_quads(x0, x1, y0, y1, z0, z1):
    """The six faces of an axis-aligned box, outward."""
    return [[(x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0)], [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)],
            [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)], [(x0, y1, z0), (x0, y1, z1), (x1, y1, z1), (x1, y1, z0)],
            [(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)], [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]]


def _window_frame(x0, x1, z0, z1, y0, y1):
    """A window's own mesh in real houses: a sill that juts 3 cm into the rooms and a thin frame in the
    middle of the wall, around glass that is not there."""
    f, zm = FRAME_M, (z0 + z1) / 2
    sill = _box_quads(x0, x1, y0, y0 + 0.04, z0 - 0.03, z1 + 0.03)
    frame = [[(x0, y0, zm), (x0 + f, y0, zm), (x0 + f, y1, zm), (x0, y1, zm)],
             [(x1 - f, y0, zm), (x1, y0, zm), (x1, y1, zm), (x1 - f, y1, zm)],
             [(x0, y1 - f, zm), (x1, y1 - f, zm), (x1, y1, zm), (x0, y1, zm)]]
    return sill + frame


def _door_frame(x0, x1, z0, z1, top):
    """A door's own mesh: a threshold across the wall and two jambs and a head in its middle plane."""
    f, xm = FRAME_M, (x0 + x1) / 2
    threshold = [[(x0, 0.005, z0), (x0, 0.005, z1), (x1, 0.005, z1), (x1, 0.005, z0)]]
    jambs = [[(xm, 0, z0), (xm, 0, z0 + f), (xm, top, z0 + f), (xm, top, z0)],
             [(xm, 0, z1 - f), (xm, 0, z1), (xm, top, z1), (xm, top, z1 - f)],
             [(xm, top - f, z0), (xm, top - f, z1), (xm, top, z1), (xm, top, z0)]]
    return threshold + jambs


def make_house(rng: random.Random, models: dict) -> tuple[dict, list]:
    """One house of 2-3 rooms in a row, as the real JSON has it, and its cameras. Every random draw
    happens in a fixed order, so a seed always gives the same bytes."""
    return _House(rng, models).build()


class _House:
    def __init__(self, rng: random.Random, models: dict):
        self.rng, self.models = rng, models
        self.house: dict[str, Any] = {"uid": _uuid(rng), "design_version": "0.1", "code_version": "0.4", "north_vector": [0, 1, 0],
                      "furniture": [], "mesh": [], "material": [],
                      "extension": {"door": [], "outdoor": "", "pano": {}, "mini_map": "",
                                    "perspective_view": {"link": []}, "area": []},
                      "scene": {"ref": "-1", "pos": [0, 0, 0], "rot": [0, 0, 0, 1], "scale": [1, 1, 1], "room": []},
                      "version": "2.0"}
        self.mats = {}
        for name, col in (("wall", (236, 230, 220, 255)), ("floor", (150, 110, 80, 255)),
                          ("ceiling", (245, 245, 245, 255)), ("door", (120, 90, 60, 255)),
                          ("window", (200, 200, 210, 255)), ("cabinet", (180, 170, 150, 255))):
            self.mats[name] = f"sge/{_uuid(rng)}/{rng.randrange(100, 999)}"
            self.house["material"].append({"uid": self.mats[name], "aid": [], "jid": "", "texture": "",
                                           "normaltexture": "", "color": list(col), "contentType": ["material", name]})
        self.mb = _MeshBuilder(self.house)
        self.n_rooms = rng.choice((2, 3))
        self.room_types = rng.sample(sorted(ROOM_PLANS), self.n_rooms)
        self.height = rng.choice((2.6, 2.7, 2.8))
        self.depth = round(rng.uniform(3.8, 4.6), 2)
        self.widths = [round(rng.uniform(3.8, 5.0), 2) for _ in self.room_types]
        self.door_z = (self.depth / 2 - 0.45, self.depth / 2 + 0.45)
        self.furniture_uids: dict[str, str] = {}
        self.mesh_counter = 100
        self.cameras: list = []

    def build(self) -> tuple[dict, list]:
        x0 = 0.0
        for ri, (rtype, w) in enumerate(zip(self.room_types, self.widths, strict=True)):
            self.room(ri, rtype, x0, x0 + w)
            x0 = x0 + w + WALL_T
        return self.house, self.cameras

    def furniture_entry(self, cls: str, variant: int) -> str:
        key = f"{cls}#{variant}"
        if key in self.furniture_uids:
            return self.furniture_uids[key]
        jid, extents = self.models[key]
        fuid = f"{self.rng.randrange(10**17, 10**18)}/model"
        entry = {"uid": fuid, "jid": jid, "aid": [], "category": _json_category(cls, self.rng), "bbox": extents,
                 "valid": True}
        self.house["furniture"].append(entry)
        if cls == "Dining Chair":  # real houses repeat entries
            self.house["furniture"].append(dict(entry))
        self.furniture_uids[key] = fuid
        return fuid

    def child_mesh(self, children: list, muid: str) -> None:
        self.mesh_counter += 1
        children.append({"ref": muid, "instanceid": f"mesh/{self.mesh_counter}", "pos": [0, 0, 0],
                         "rot": [0, 0, 0, 1], "scale": [1, 1, 1]})

    def room(self, ri: int, rtype: str, x0: float, x1: float) -> None:
        rng = self.rng
        rid = f"{rtype}-{rng.randrange(100, 99999)}"
        children: list = []
        num = f"{rng.randrange(10**15, 10**16)}"
        floor = [(x0, 0, 0), (x0, 0, self.depth), (x1, 0, self.depth), (x1, 0, 0)]
        self.child_mesh(children, self.mb.add(f"{num}/0", "Floor", [floor], self.mats["floor"], uv_axes=(0, 2),
                                              junk_normal=True))
        self.child_mesh(children, self.mb.add(f"{num}/1", "Ceiling", [[(x, self.height, z) for x, _, z in floor[::-1]]],
                                              self.mats["ceiling"], uv_axes=(0, 2), junk_normal=True))
        walls = self.walls(ri, x0, x1, children)
        self.openings(ri, rid, x0, x1, walls, children)
        if ri == 0:
            self.cabinet(x0, children)
        placed = _furnish(rng, rtype, x0, x1, self.depth, self.height)
        for n_child, (cls, variant, pos, yaw) in enumerate(placed):
            fuid = self.furniture_entry(cls, variant)
            half = math.radians(yaw) / 2
            q = [0.0, round(math.sin(half), 5), 0.0, round(math.cos(half), 5)]
            if rng.random() < 0.3:
                q = [-c for c in q]  # the whole quaternion's sign varies in real data
            s = [round(rng.uniform(0.92, 1.08), 4), round(rng.uniform(0.95, 1.05), 4), round(rng.uniform(0.92, 1.08), 4)]
            children.append({"ref": fuid, "instanceid": f"furniture/{ri}{n_child:02d}",
                             "pos": [round(p, 4) for p in pos], "rot": q, "scale": s})
        self.quirks(x0, children)
        self.house["scene"]["room"].append({"type": rtype, "instanceid": rid, "pos": [0, 0, 0], "rot": [0, 0, 0, 1],
                                            "scale": [1, 1, 1], "children": children, "empty": 0})
        self.cameras += _room_cameras(rng, x0, x1, self.depth, placed)

    def walls(self, ri: int, x0: float, x1: float, children: list) -> dict:
        """Back z=0 and front z=depth are exterior (windows); left/right are shared (doors) or exterior."""
        rng, w, depth, dz = self.rng, x1 - x0, self.depth, self.door_z
        win = (w / 2 - 0.6, w / 2 + 0.6, 0.9, 2.1)
        last = self.n_rooms - 1
        walls = {
            "back": ((x0, 0), (x1, 0), (0, 1), [win] if ri % 2 == 0 else []),
            "front": ((x1, depth), (x0, depth), (0, -1), [win] if ri % 2 == 1 or self.n_rooms == 2 else []),
            "left": ((x0, depth), (x0, 0), (1, 0), [(depth - dz[1], depth - dz[0], 0, DOOR_TOP)] if ri > 0 else []),
            "right": ((x1, 0), (x1, depth), (-1, 0), [(dz[0], dz[1], 0, DOOR_TOP)] if ri < last else []),
        }
        for k, (p0, p1, inward, openings) in enumerate(walls.values()):
            muid = f"{_uuid(rng)}/{rng.randrange(10**7, 10**8)}"
            uv_axes = (0, 1) if inward[0] == 0 else (2, 1)
            self.child_mesh(children, self.mb.add(muid, "WallInner", _wall_quads(p0, p1, self.height, openings, inward),
                                                  self.mats["wall"], uv_axes, junk_normal=True))
            outer = (np.add(p0, np.multiply(inward, -WALL_T)), np.add(p1, np.multiply(inward, -WALL_T)))
            if k < 2 or (k == 2 and ri == 0) or (k == 3 and ri == last):
                self.mb.add(f"{_uuid(rng)}/{rng.randrange(10**7, 10**8)}", "WallOuter",
                            _wall_quads(*outer, self.height, openings, (-inward[0], -inward[1])), self.mats["wall"],
                            uv_axes)
        return walls

    def openings(self, ri: int, rid: str, x0: float, x1: float, walls: dict, children: list) -> None:
        """Openings built from pieces as real houses store them: a Pocket lines each cut in the wall, a
        window has a sill and a thin frame (Window), a door a threshold and jambs (Door) and a door
        furniture without `valid`. Between the second and third room there is no door: a passage whose
        Hole is a closed box filling it, with a flat Hole on the floor, as some real houses have."""
        rng, depth, t = self.rng, self.depth, WALL_T
        cuts = [(x0 + s0, x0 + s1, -t, 0.0, y0, y1) for s0, s1, y0, y1 in walls["back"][3]]
        cuts += [(x1 - s1, x1 - s0, depth, depth + t, y0, y1) for s0, s1, y0, y1 in walls["front"][3]]
        for a0, a1, z0, z1, y0, y1 in cuts:
            self.mb.add(self._part_uid(), "Pocket", _reveal(a0, a1, z0, z1, y0, y1, "z"), self.mats["wall"])
            self.mb.add(self._part_uid(), "Window", _window_frame(a0, a1, z0, z1, y0, y1), self.mats["window"])
        if ri >= self.n_rooms - 1:
            return
        (z0, z1), top = self.door_z, DOOR_TOP
        if ri == 1:  # the passage
            box = _box_quads(x1, x1 + t, 0.0, top, z0, z1)
            self.mb.add(self._part_uid(), "Hole", box, self.mats["wall"])
            self.mb.add(self._part_uid(), "Hole", [[(x1, 0, z0), (x1, 0, z1), (x1 + t, 0, z1), (x1 + t, 0, z0)]],
                        self.mats["floor"])
            return
        self.mb.add(self._part_uid(), "Pocket", _reveal(x1, x1 + t, z0, z1, 0, top, "x"), self.mats["wall"])
        door_mesh = self.mb.add(self._part_uid(), "Door", _door_frame(x1, x1 + t, z0, z1, top), self.mats["door"])
        door_fur = f"{rng.randrange(1000, 9999)}/model"
        self.house["furniture"].append({"uid": door_fur, "jid": _uuid(rng), "aid": []})
        self.house["extension"]["door"].append({"type": "interiorDoor", "roomId": rid, "dir": "innerLeft",
                                                "ref": [door_fur, door_mesh]})
        children.append({"ref": door_fur, "instanceid": "furniture/door", "pos": [x1, 0, depth / 2],
                         "rot": [0, 0, 0, 1], "scale": [1, 1, 1]})

    def _part_uid(self) -> str:
        return f"{_uuid(self.rng)}/{self.rng.randrange(100, 999)}"

    def cabinet(self, x0: float, children: list) -> None:
        """A built-in cabinet with string numbers and a null uv, like real Cabinet meshes."""
        cx, cz = x0 + 0.02, self.depth - 0.62
        boxq = [[(cx, 0, cz), (cx, 0, cz + 0.6), (cx + 0.5, 0, cz + 0.6), (cx + 0.5, 0, cz)]]
        top = [[(cx, 0.9, cz), (cx + 0.5, 0.9, cz), (cx + 0.5, 0.9, cz + 0.6), (cx, 0.9, cz + 0.6)]]
        front = [[(cx + 0.5, 0, cz), (cx + 0.5, 0, cz + 0.6), (cx + 0.5, 0.9, cz + 0.6), (cx + 0.5, 0.9, cz)]]
        side = [[(cx, 0, cz), (cx + 0.5, 0, cz), (cx + 0.5, 0.9, cz), (cx, 0.9, cz)]]
        self.child_mesh(children, self.mb.add(_uuid(self.rng).upper(), "Cabinet", boxq + top + front + side,
                                              self.mats["cabinet"], as_strings=True, null_uv=True))

    def quirks(self, x0: float, children: list) -> None:
        """An unshipped plant (valid false, Chinese label) and a dangling ref, as real rooms have."""
        plant = f"{self.rng.randrange(10**17, 10**18)}/model"
        self.house["furniture"].append({"uid": plant, "jid": _uuid(self.rng), "aid": [], "category": "植物",
                                        "bbox": [0.4, 1.2, 0.4], "valid": False})
        children.append({"ref": plant, "instanceid": "furniture/plant", "pos": [x0 + 0.4, 0, 0.4],
                         "rot": [0, 0, 0, 1], "scale": [1, 1, 1]})
        children.append({"ref": "8356/model", "instanceid": "furniture/dangling", "pos": [0, 0, 0],
                         "rot": [0, 0, 0, 1], "scale": [1, 1, 1]})


def _json_category(cls: str, rng: random.Random) -> str:
    """House JSON strings are not normalised: vary the case like real files do."""
    return cls.lower() if rng.random() < 0.3 else cls


def _furnish(rng, rtype, x0, x1, depth, height):
    w = x1 - x0
    cx, cz = (x0 + x1) / 2, depth / 2
    out = []
    for cls, where in ROOM_PLANS[rtype]:
        v = rng.randrange(2)
        if where == "back":
            out.append((cls, v, (cx + rng.uniform(-0.3, 0.3), 0, 0.55 if cls != "Double Bed" else 1.1), 0))
        elif where == "back-left":
            out.append((cls, v, (cx - 1.25, 0, 0.35), 0))
        elif where == "back-right":
            out.append((cls, v, (cx + 1.25, 0, 0.35), 0))
        elif where == "front":
            out.append((cls, v, (cx + rng.uniform(-0.3, 0.3), 0, depth - 0.45), 180))
        elif where == "left":
            out.append((cls, v, (x0 + 0.4, 0, cz + rng.uniform(-0.3, 0.3)), 90))
        elif where == "right":
            out.append((cls, v, (x1 - 0.5, 0, cz + rng.uniform(-0.5, 0.0)), -90))
        elif where == "centre":
            out.append((cls, v, (cx, 0, cz + rng.uniform(-0.1, 0.2)), rng.choice((0, 90)) if w > 4.3 else 0))
        elif where == "ceiling":
            drop = 1.05 if cls == "Pendant Lamp" else 0.16
            out.append((cls, v, (cx, height - drop, cz), rng.uniform(0, 90)))
        elif where == "chairs":
            for dx, dz, yaw in ((-0.45, -0.65, 0), (0.45, -0.65, 0), (-0.45, 0.65, 180), (0.45, 0.65, 180)):
                out.append((cls, v, (cx + dx, 0, cz + dz), yaw))
        elif where == "desk-chair":
            out.append((cls, v, (cx, 0, 1.15), 180 + rng.uniform(-20, 20)))
    return out


def _room_cameras(rng, x0, x1, depth, placed):
    centre = np.mean([p for _, _, p, _ in placed if p[1] < 1.0], axis=0)
    cams = []
    for corner in ((x0 + 0.5, depth - 0.5), (x1 - 0.5, depth - 0.6), (x0 + (x1 - x0) / 2, depth - 0.35)):
        pos = [corner[0], round(rng.uniform(1.2, 1.6), 3), corner[1]]
        target = [float(centre[0]), round(rng.uniform(0.5, 0.8), 3), float(centre[2])]
        d = np.subtract(target, pos)
        target = (np.asarray(pos) + d / np.linalg.norm(d) * 0.8).round(6).tolist()
        cams.append({"aspect": 1.5, "far": 1000, "fov": 60.0 + round(rng.uniform(-2, 8), 2), "near": 0.1,
                     "pos": pos, "target": target, "up": [0, 1, 0]})
    return cams


def generate(out: Path, n_houses: int = 3, seed: int = 0, model_faces: int | None = None) -> list[str]:
    """Write OUT/3D-FRONT, OUT/3D-FUTURE-model (+ model_info.json) and OUT/camera_data.json.
    `model_faces`: dense models (about that many triangles each, 1024² textures) for benchmarks."""
    out = Path(out)
    rng = random.Random(seed)
    front, future = out / "3D-FRONT", out / "3D-FUTURE-model"
    front.mkdir(parents=True, exist_ok=True)
    future.mkdir(parents=True, exist_ok=True)
    models, info = {}, []
    for cls, (info_name, sup, build) in shapes.CATALOGUE.items():
        for variant in range(2):
            jid = _uuid(rng)
            color = [rng.uniform(0.25, 0.95) for _ in range(3)]
            extents = write_model(future / jid, build(variant), color, rng, model_faces)
            models[f"{cls}#{variant}"] = (jid, extents)
            info.append({"model_id": jid, "super-category": sup, "category": info_name, "style": "Modern",
                         "theme": None, "material": "Wood"})
    write_json(future / "model_info.json", info)
    houses = [make_house(rng, models) for _ in range(n_houses)]
    # The last house by uid (the default test house) reuses the earlier houses' Ceiling Lamp model so the
    # disjoint-split logic has a shared model to invalidate.
    houses.sort(key=lambda hc: hc[0]["uid"])
    _share_model(houses, models)
    camera_data = {}
    for house, cams in houses:
        write_json(front / f"{house['uid']}.json", house)
        for k, cam in enumerate(cams):
            camera_data[f"{house['uid']}_{k}.jpg"] = {"scene_file": f"data/camera_pos/{house['uid']}.json", "camera": cam}
    write_json(out / "camera_data.json", camera_data)
    return [h["uid"] for h, _ in houses]


def _share_model(houses, models):
    """Make the last house use the same model as an earlier house for one class both contain."""
    last = houses[-1][0]
    earlier = {f["jid"]: f for h, _ in houses[:-1] for f in h["furniture"] if f.get("valid")}
    jid_to_key = {jid: key for key, (jid, _) in models.items()}
    for f in last["furniture"]:
        if not f.get("valid"):
            continue
        cls = jid_to_key[f["jid"]].split("#")[0]
        for jid in earlier:
            if jid_to_key[jid].split("#")[0] == cls:
                f["jid"], f["bbox"] = jid, models[jid_to_key[jid]][1]
                return
    raise RuntimeError("sample houses share no furniture class; cannot build a shared model")
