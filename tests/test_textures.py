"""Texture library: choice, world-space scale, fallbacks — and a real render showing the scale."""

import json

import numpy as np
import pytest
from PIL import Image

from front_render.core import categories
from front_render.core.config import RenderConfig
from front_render.core.exrio import read_passes
from front_render.core.paths import Layout
from front_render.core.scene import Room, Scene, StuffMesh, Warnings
from front_render.load.front3d import load_house
from front_render.load.textures import BUNDLED, RoomFinder, TextureLibrary, surface_of, world_uvs
from front_render.render.render import Execution, render_houses

from . import scenes


def test_bundled_library_has_eight_per_class_with_manifest():
    lib = TextureLibrary(BUNDLED)
    assert all(len(ts) >= 8 for ts in lib.by_class.values())
    manifest = json.loads((BUNDLED / "manifest.json").read_text())
    assert all(t["licence"] == "CC0-1.0" and t["tile_m"] > 0 for t in manifest)
    assert not lib.warnings


def test_bundled_textures_tile_seamlessly():
    for p in sorted(BUNDLED.glob("*/*.png")):
        a = np.asarray(Image.open(p).convert("RGB"), dtype=float)
        for img in (a, a.transpose(1, 0, 2)):
            steps = np.abs(np.diff(img, axis=1)).mean(axis=(0, 2))  # mean step at each column boundary
            seam = np.abs(img[:, 0] - img[:, -1]).mean()
            assert seam <= 2 * steps.max() + 2, p  # the wrap-around is like a step inside, not a seam


def test_world_uvs_keep_physical_size():
    # a wall along x at z = 2 and a floor: 0.3 m along the wall / floor is 1 tile of 0.3 m
    wall = StuffMesh("w", "WallInner", categories.WALL, "r", np.array([[0, 0, 2], [3, 0, 2], [3, 2.5, 2], [0, 2.5, 2.0]]),
                     np.array([[0, 1, 2], [0, 2, 3]]), None)
    uv = world_uvs(wall, 0.3).reshape(2, 3, 2)
    assert abs(abs(uv[0, 1, 0] - uv[0, 0, 0]) - 10.0) < 1e-9  # 3 m = 10 tiles
    assert abs(uv[0, 2, 1] - uv[0, 1, 1] - 2.5 / 0.3) < 1e-9
    side = StuffMesh("s", "WallInner", categories.WALL, "r", np.array([[1, 0, 0], [1, 0, 3], [1, 2, 3.0]]),
                     np.array([[0, 1, 2]]), None)
    uv = world_uvs(side, 0.5).reshape(3, 2)
    assert abs(abs(uv[1, 0] - uv[0, 0]) - 6.0) < 1e-9


def test_one_texture_per_room_and_surface_and_deterministic(sample_data):
    """Every mesh that looks like a room's wall (walls, reveals, linings), floor or ceiling wears that room's
    one texture for it; a changed seed changes the draw."""
    lib = TextureLibrary(BUNDLED)
    for house in sorted((sample_data / "3D-FRONT").glob("*.json")):
        scene = load_house(house, sample_data / "3D-FUTURE-model")
        a, b = lib.assign(scene, seed=0), lib.assign(scene, seed=0)
        assert {k: v["texture"] for k, v in a.items()} == {k: v["texture"] for k, v in b.items()}
        rooms = RoomFinder(scene)
        per_room: dict = {}
        for m in scene.stuff:
            if surface_of(m) is not None and m.mesh_type != "WallOuter":
                per_room.setdefault((rooms.room_of(m), surface_of(m)), set()).add(a[m.uid]["texture"])
        assert all(len(v) == 1 for v in per_room.values()), per_room
        pockets = [m for m in scene.stuff if m.mesh_type == "Pocket"]
        assert pockets and all(m.uid in a for m in pockets)  # reveals are the room's wall, not a colour
    c = lib.assign(scene, seed=1)
    assert {k: v["texture"] for k, v in a.items()} != {k: v["texture"] for k, v in c.items()}


def test_textures_suit_the_room_type_and_feature_walls_stand_out():
    lib = TextureLibrary(BUNDLED)
    by_name = {t.name: t for ts in lib.by_class.values() for t in ts}
    draws = {(g, s): {lib.choose(seed, "h", "r", s, g).name for seed in range(200)}
             for g in ("bedroom", "bathroom", "kitchen", "living") for s in ("floor", "wall")}
    assert "beige_carpet" in draws["bedroom", "floor"] and not draws["bedroom", "floor"] & {"white_ceramic_tiles"}
    assert not draws["bathroom", "floor"] & {"beige_carpet", "oak_planks", "walnut_planks"}
    assert "white_wall_tiles" in draws["bathroom", "wall"] and "white_wall_tiles" not in draws["bedroom", "wall"]
    assert "red_brick" not in draws["bedroom", "wall"] | draws["living", "wall"]  # brick: feature walls only
    walls = [lib.choose(seed, "h", "r", "wall", "living").name for seed in range(400)]
    assert walls.count("white_plaster") > walls.count("sage_paint")  # plaster on most walls
    features = {lib.choose(seed, "h", "r", "feature").name for seed in range(100)}
    assert features and all(by_name[n].feature for n in features)


def test_a_wall_listed_under_the_neighbouring_room_wears_the_room_it_faces():
    floor = lambda room, x0, x1: StuffMesh(f"f{room}", "Floor", categories.FLOOR, room,  # noqa: E731
                                           np.array([[x0, 0, 0], [x0, 0, 4], [x1, 0, 4], [x1, 0, 0.0]]),
                                           np.array([[0, 1, 2], [0, 2, 3]]), None)
    # a pillar face at x = 2.9 facing -x, into room A (x 0..3), but listed under room B (x 3.1..6)
    face = StuffMesh("p", "WallInner", categories.WALL, "B", np.array([[2.9, 0, 1], [2.9, 0, 2], [2.9, 2.5, 2],
                                                                       [2.9, 2.5, 1.0]]),
                     np.array([[0, 2, 1], [0, 3, 2]]), None)
    scene = Scene("h", None, [Room("A", "Bedroom", 1), Room("B", "Kitchen", 1)], [floor("A", 0, 3), floor("B", 3.1, 6), face],
                  [], [], Warnings())
    assert RoomFinder(scene).room_of(face) == "A"
    lone = StuffMesh("q", "Column", 0, None, face.vertices - [0.5, 0, 0], face.faces, None)  # listed nowhere
    assert RoomFinder(scene).room_of(lone) == "A" and surface_of(lone) == "wall"


def test_user_library_with_broken_and_missing_textures(tmp_path, caplog):
    (tmp_path / "wall").mkdir()
    Image.new("RGB", (8, 8), "red").save(tmp_path / "wall" / "red.jpg")
    (tmp_path / "wall" / "broken.png").write_bytes(b"not a png")
    lib = TextureLibrary(tmp_path)
    assert [t.name for t in lib.by_class["wall"]] == ["red"]
    assert any("broken.png" in w for w in lib.warnings)
    assert any("no usable floor textures" in w for w in lib.warnings)
    assert lib.choose(0, "h", "r", "floor") is None
    assert lib.choose(0, "h", "r", "feature").name == "red"  # no feature textures: the walls' own


@pytest.mark.render
def test_rendered_wall_texture_has_its_physical_period(tmp_path):
    lib_root = tmp_path / "lib"
    (lib_root / "wall").mkdir(parents=True)
    stripe = np.zeros((64, 64, 3), np.uint8)
    stripe[:, 32:] = 255
    Image.fromarray(stripe).save(lib_root / "wall" / "stripe.png")
    (lib_root / "manifest.json").write_text(json.dumps([{"name": "stripe", "class": "wall", "file": "wall/stripe.png",
                                                         "tile_m": 0.5, "licence": "CC0-1.0"}]))
    front, future, cams = scenes.box_house(tmp_path / "in")
    W, H = 128, 96
    res = render_houses(front, future, tmp_path / "out", RenderConfig(width=W, height=H, samples=8), cameras=cams,
                        texture_lib=TextureLibrary(lib_root), execution=Execution(progress=False))
    assert res[0].status == "ok"
    meta = json.loads(Layout(tmp_path / "out").raw("box-house").meta.read_text())
    K = meta["views"][0]["K"]
    rgb = read_passes(Layout(tmp_path / "out").raw("box-house").beauty(0))["Combined"][..., :3].mean(-1)
    f, cx, cy = K[0][0], K[0][2], K[1][2]
    row = int(round(cy - f * (2.35 - scenes.CAM_POS[1]) / 5.0))  # back wall, above the window
    u0, u1 = int(cx - f * 2.8 / 5.0), int(cx + f * 2.8 / 5.0)
    sig = rgb[row, u0:u1] - rgb[row, u0:u1].mean()
    spec = np.abs(np.fft.rfft(sig * np.hanning(len(sig)), n=1024))
    period = 1024 / (np.argmax(spec[5:]) + 5)
    assert abs(period - f * 0.5 / 5.0) < 0.8
