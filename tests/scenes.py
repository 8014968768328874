"""Hand-built houses with known geometry, in the real 3D-FRONT format, for render tests."""

import json
import math
import random
from pathlib import Path

from front_render.sample import shapes
from front_render.sample.sample_houses import write_model

BOX_JID = "box-0000"
SOFA_JID = "lsofa-0000"
CAM_POS = [0.0, 0.4, 2.0]
BOX_POS = [0.0, 0.0, -1.0]  # 0.8 m cube: front face at z = -0.6, 2.6 m in front of the camera
SOFA_POS = [-1.4, 0.0, -1.8]
WINDOW = (1.0, 2.0, 0.9, 2.1)  # x0, x1, y0, y1 in the back wall z = -3


def _mesh(uid, mtype, quads):
    xyz, faces = [], []
    for q in quads:
        b = len(xyz)
        xyz += q
        faces += [b, b + 1, b + 2, b, b + 2, b + 3]
    return {"uid": uid, "jid": "", "aid": [], "type": mtype, "xyz": [c for v in xyz for c in v],
            "normal": [0, 1, 0] * len(xyz), "uv": [0.0] * (2 * len(xyz)), "faces": faces, "material": "m0"}


def box_house(root: Path, uid: str = "box-house", close_up: bool = False) -> tuple[Path, Path, Path]:
    """A 6 x 6 x 2.8 m room with a window, a cube and an L-shaped sofa; one camera. Returns
    (front dir, future dir, camera file)."""
    front, future = root / "3D-FRONT", root / "3D-FUTURE-model"
    front.mkdir(parents=True, exist_ok=True)
    rng = random.Random(0)
    write_model(future / BOX_JID, [(0, 0.4, 0, 0.8, 0.8, 0.8)], (0.8, 0.2, 0.2), rng)
    write_model(future / SOFA_JID, shapes.l_sofa(), (0.2, 0.4, 0.8), rng)
    (future / "model_info.json").write_text(json.dumps([
        {"model_id": BOX_JID, "category": "Wardrobe", "super-category": "Cabinet/Shelf/Desk"},
        {"model_id": SOFA_JID, "category": "L-shaped Sofa", "super-category": "Sofa"}]))
    h, s = 2.8, 3.0
    x0, x1, y0, y1 = WINDOW
    back = [[(-s, 0, -s), (x0, 0, -s), (x0, h, -s), (-s, h, -s)], [(x1, 0, -s), (s, 0, -s), (s, h, -s), (x1, h, -s)],
            [(x0, 0, -s), (x1, 0, -s), (x1, y0, -s), (x0, y0, -s)], [(x0, y1, -s), (x1, y1, -s), (x1, h, -s), (x0, h, -s)]]
    meshes = [
        _mesh("1/0", "Floor", [[(-s, 0, -s), (-s, 0, s), (s, 0, s), (s, 0, -s)]]),
        _mesh("1/1", "Ceiling", [[(-s, h, -s), (s, h, -s), (s, h, s), (-s, h, s)]]),
        _mesh("w/0", "WallInner", back),
        _mesh("w/1", "WallInner", [[(-s, 0, s), (-s, 0, -s), (-s, h, -s), (-s, h, s)]]),
        _mesh("w/2", "WallInner", [[(s, 0, -s), (s, 0, s), (s, h, s), (s, h, -s)]]),
        _mesh("w/3", "WallInner", [[(s, 0, s), (-s, 0, s), (-s, h, s), (s, h, s)]]),
    ]
    children = [{"ref": m["uid"], "instanceid": f"mesh/{i}", "pos": [0, 0, 0], "rot": [0, 0, 0, 1],
                 "scale": [1, 1, 1]} for i, m in enumerate(meshes)]
    children += [
        {"ref": "1/model", "instanceid": "furniture/box", "pos": BOX_POS, "rot": [0, 0, 0, 1], "scale": [1, 1, 1]},
        {"ref": "2/model", "instanceid": "furniture/sofa", "pos": SOFA_POS, "rot": [0, 0, 0, 1], "scale": [1, 1, 1]},
    ]
    house = {"uid": uid, "furniture": [
        {"uid": "1/model", "jid": BOX_JID, "aid": [], "category": "Wardrobe", "valid": True},
        {"uid": "2/model", "jid": SOFA_JID, "aid": [], "category": "L-shaped Sofa", "valid": True}],
        "mesh": meshes, "material": [{"uid": "m0", "color": [200, 200, 200, 255]}],
        "scene": {"room": [{"type": "LivingRoom", "instanceid": "LivingRoom-1", "children": children}]}}
    (front / f"{uid}.json").write_text(json.dumps(house))
    cams = root / "camera_data.json"
    entries = {f"{uid}_0.jpg": {"camera": {
        "pos": CAM_POS, "target": [0.0, 0.4, 1.0], "up": [0, 1, 0], "fov": 60.0, "near": 0.1, "far": 100,
        "aspect": 4 / 3}}}
    if close_up:  # view 1: only the cube, cut by the image border -> an image with boundary things only
        entries[f"{uid}_1.jpg"] = {"camera": {"pos": [0.5, 0.5, 0.0], "target": [0.5, 0.5, -1.0], "up": [0, 1, 0],
                                              "fov": 40.0, "near": 0.1, "far": 100, "aspect": 4 / 3}}
    cams.write_text(json.dumps(entries))
    return front, future, cams


def front_face_pixels(K, width, height):
    """Pixel centres strictly inside the cube's front face (which alone forms its silhouette)."""
    f, cx, cy = K[0][0], K[0][2], K[1][2]
    z = CAM_POS[2] - (BOX_POS[2] + 0.4)
    u0, u1 = cx - f * 0.4 / z, cx + f * 0.4 / z
    v0, v1 = cy - f * (0.8 - CAM_POS[1]) / z, cy + f * CAM_POS[1] / z
    return (u0, u1, v0, v1), z


def window_pixels(K):
    f, cx, cy = K[0][0], K[0][2], K[1][2]
    z = CAM_POS[2] + 3.0
    x0, x1, y0, y1 = WINDOW
    u0, u1 = cx + f * x0 / z, cx + f * x1 / z
    v0, v1 = cy - f * (y1 - CAM_POS[1]) / z, cy - f * (y0 - CAM_POS[1]) / z
    return [(u, v) for u in range(math.ceil(u0) + 1, math.floor(u1)) for v in range(math.ceil(v0) + 1, math.floor(v1))]


def seam_house(root: Path, n_views: int = 1, seed: int = 0, gap: float = 2e-4) -> tuple[Path, Path, Path]:
    """The box house with the real data's layered, non-watertight layout: a CustomizedCeiling 14 cm under
    the ceiling, and a CustomizedFeatureWall 2 cm in front of the left wall, both made of tiles that
    leave `gap`-wide cracks (0.2 mm) and T-junctions between them (real ceilings are built like that). Cameras look
    up into the seams from random places; view 0 is the box house's."""
    front, future, cams = box_house(root)
    path = front / "box-house.json"
    house = json.loads(path.read_text())
    tile = 1.5
    ceiling, wall = [], []
    for row in range(4):  # rows offset by half a tile: each tile corner sits on its neighbour's edge
        z0, z1 = -3 + row * tile + gap, -3 + (row + 1) * tile - gap
        xs = [-3.0] + [-3 + tile * (k + 0.5 * (row % 2)) for k in range(1, 4)] + [3.0]
        for x0, x1 in zip(xs, xs[1:], strict=False):
            ceiling.append([(x0 + gap, 2.66, z0), (x0 + gap, 2.66, z1), (x1 - gap, 2.66, z1), (x1 - gap, 2.66, z0)])
    for row in range(2):
        y0, y1 = row * 1.4 + gap, (row + 1) * 1.4 - gap
        for k in range(4):
            z0, z1 = -3 + k * tile + gap, -3 + (k + 1) * tile - gap
            wall.append([(-2.98, y0, z0), (-2.98, y1, z0), (-2.98, y1, z1), (-2.98, y0, z1)])
    extra = [_mesh("c/0", "CustomizedCeiling", ceiling), _mesh("f/0", "CustomizedFeatureWall", wall)]
    house["mesh"] += extra
    house["scene"]["room"][0]["children"] += [{"ref": m["uid"], "instanceid": f"mesh/x{i}", "pos": [0, 0, 0],
                                               "rot": [0, 0, 0, 1], "scale": [1, 1, 1]} for i, m in enumerate(extra)]
    path.write_text(json.dumps(house))
    entries = json.loads(cams.read_text())
    rng = random.Random(seed)
    for k in range(1, n_views):
        pos = [rng.uniform(-2.0, 2.0), rng.uniform(1.0, 1.8), rng.uniform(-1.0, 2.5)]
        target = [rng.uniform(-3.0, 3.0), rng.uniform(2.2, 2.8), rng.uniform(-3.0, 3.0)]
        entries[f"box-house_{k}.jpg"] = {"camera": {"pos": pos, "target": target, "up": [0, 1, 0], "fov": 60.0,
                                                    "near": 0.1, "far": 100, "aspect": 4 / 3}}
    cams.write_text(json.dumps(entries))
    return front, future, cams


CRAMPED = (2.2, 3.0, 2.6)  # x, z, height of the bedroom


def cramped_house(root: Path) -> tuple[Path, Path]:
    """A small, full bedroom as real houses have them (a bed filling the back, wardrobes on both sides of
    the space in front of it, two nightstands) and a roomy living room with two things. Returns (front
    dir, future dir)."""
    front, future = root / "3D-FRONT", root / "3D-FUTURE-model"
    front.mkdir(parents=True, exist_ok=True)
    rng = random.Random(1)
    w, d, h = CRAMPED
    furniture = {  # jid: (category, size x, y, z, position of the bottom centre)
        "bed": ("Double Bed", (1.4, 0.55, 2.0), (w / 2, 0, d - 1.0)),
        "wardrobe-a": ("Wardrobe", (0.6, 2.1, 1.4), (0.3, 0, 0.7)),
        "wardrobe-b": ("Wardrobe", (0.6, 2.1, 1.4), (w - 0.3, 0, 0.7)),
        "stand-a": ("Nightstand", (0.45, 0.5, 0.45), (0.25, 0, d - 0.25)),
        "stand-b": ("Nightstand", (0.45, 0.5, 0.45), (w - 0.25, 0, d - 0.25)),
        "sofa": ("Three-Seat / Multi-person sofa", (2.0, 0.8, 0.9), (w + 2.6, 0, d - 0.5)),
        "table": ("Tea Table", (1.0, 0.45, 0.6), (w + 2.6, 0, 1.2)),
    }
    info, fur, kids = [], [], {"Bedroom-1": [], "LivingRoom-2": []}
    for k, (jid, (cat, (sx, sy, sz), pos)) in enumerate(furniture.items()):
        write_model(future / jid, [(0, sy / 2, 0, sx, sy, sz)], (0.6, 0.5, 0.4), rng)
        info.append({"model_id": jid, "category": cat, "super-category": "x"})
        fur.append({"uid": f"{k}/model", "jid": jid, "aid": [], "category": cat, "valid": True})
        room = "LivingRoom-2" if pos[0] > w else "Bedroom-1"
        kids[room].append({"ref": f"{k}/model", "instanceid": f"furniture/{k}", "pos": list(pos),
                           "rot": [0, 0, 0, 1], "scale": [1, 1, 1]})
    (future / "model_info.json").write_text(json.dumps(info))
    meshes = []
    for room, (x0, x1) in (("Bedroom-1", (0.0, w)), ("LivingRoom-2", (w + 0.1, w + 5.1))):
        n = len(meshes)
        meshes += [
            _mesh(f"{n}/0", "Floor", [[(x0, 0, 0), (x0, 0, d), (x1, 0, d), (x1, 0, 0)]]),
            _mesh(f"{n}/1", "Ceiling", [[(x0, h, 0), (x1, h, 0), (x1, h, d), (x0, h, d)]]),
            _mesh(f"{n}/2", "WallInner", [[(x0, 0, 0), (x1, 0, 0), (x1, h, 0), (x0, h, 0)],
                                          [(x1, 0, d), (x0, 0, d), (x0, h, d), (x1, h, d)],
                                          [(x0, 0, d), (x0, 0, 0), (x0, h, 0), (x0, h, d)],
                                          [(x1, 0, 0), (x1, 0, d), (x1, h, d), (x1, h, 0)]]),
        ]
        kids[room] += [{"ref": m["uid"], "instanceid": f"mesh/{m['uid']}", "pos": [0, 0, 0], "rot": [0, 0, 0, 1],
                        "scale": [1, 1, 1]} for m in meshes[n:]]
    house = {"uid": "cramped", "furniture": fur, "mesh": meshes, "material": [{"uid": "m0", "color": [200, 200, 200, 255]}],
             "scene": {"room": [{"type": r.split("-")[0], "instanceid": r, "children": c} for r, c in kids.items()]}}
    (front / "cramped.json").write_text(json.dumps(house))
    return front, future


def trimmed_real_house(root: Path, cameras: list[tuple[list, list, float]]) -> tuple[Path, Path, Path]:
    """The trimmed real 3D-FRONT house of the fixtures (two-layer ceilings, a CustomizedFeatureWall, windows
    and a door, walls cut away by the trim: not watertight) with a stand-in table for every valid model,
    and an official-format camera file of (pos, target, vertical fov) views. Returns front, future, cameras."""
    from .conftest import fixture_path

    data = json.loads(fixture_path("front3d/sample_house_v2.json").read_text())
    for f in data["furniture"]:
        if f.get("valid"):
            write_model(root / "future" / f["jid"], shapes.table(0.6, 0.5, 0.4), (0.5, 0.5, 0.5), random.Random(0))
    (root / "front").mkdir()
    (root / "front" / f"{data['uid']}.json").write_text(json.dumps(data))
    cams = {f"{data['uid']}_{k}.jpg": {"scene_file": "", "camera": {"aspect": 4 / 3, "far": 1000, "fov": fov,
                                                                     "near": 0.1, "pos": pos, "target": target,
                                                                     "up": [0, 1, 0]}}
            for k, (pos, target, fov) in enumerate(cameras)}
    (root / "cams.json").write_text(json.dumps(cams))
    return root / "front", root / "future", root / "cams.json"
