"""Camera sampler: deterministic, inside rooms, looking at furniture, never into the void."""

import json

import numpy as np
import pytest

from front_render.cli import main
from front_render.core import categories
from front_render.core.conventions import camera_to_world
from front_render.core.exrio import read_passes
from front_render.core.paths import Layout
from front_render.load.cameras import CameraFile
from front_render.load.front3d import load_house, load_model_info
from front_render.render.camera_sampler import SamplerConfig, sample_views


def _scenes(sample_data):
    mi = load_model_info(sample_data / "3D-FUTURE-model" / "model_info.json")
    return [load_house(h, sample_data / "3D-FUTURE-model", mi) for h in sorted((sample_data / "3D-FRONT").glob("*.json"))]


def _inside(p, tris):
    for a, b, c in tris[:, :, [0, 2]]:
        d = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
        w1 = ((p[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (p[1] - a[1])) / d
        w2 = ((b[0] - a[0]) * (p[1] - a[1]) - (p[0] - a[0]) * (b[1] - a[1])) / d
        if w1 >= 0 and w2 >= 0 and w1 + w2 <= 1:
            return True
    return False


def test_sampled_views_are_deterministic_and_inside_rooms(sample_data):
    cfg = SamplerConfig(views_per_room=2)
    for scene in _scenes(sample_data):
        a, b = sample_views(scene, cfg, 4 / 3), sample_views(scene, cfg, 4 / 3)
        assert a and [v.world_to_camera.tolist() for v in a] == [v.world_to_camera.tolist() for v in b]
        other = sample_views(scene, SamplerConfig(views_per_room=2, seed=1), 4 / 3)
        assert [v.world_to_camera.tolist() for v in a] != [v.world_to_camera.tolist() for v in other]
        floors = np.concatenate([m.vertices[m.faces] for m in scene.stuff if m.category_id == categories.FLOOR])
        ceiling = max(m.vertices[:, 1].max() for m in scene.stuff if m.category_id == categories.CEILING)
        for v in a:
            pos = camera_to_world(v.world_to_camera)[:3, 3]
            assert _inside(pos[[0, 2]], floors) and cfg.height[0] <= pos[1] <= min(cfg.height[1], ceiling)
            fwd = camera_to_world(v.world_to_camera)[:3, 2]
            pitch = np.degrees(np.arcsin(fwd[1]))
            assert cfg.pitch_deg[0] - 1e-6 <= pitch <= cfg.pitch_deg[1] + 1e-6


@pytest.mark.render
def test_sampled_views_render_furniture_and_no_void(sample_data, tmp_path):
    out = tmp_path / "out"
    house = sorted((sample_data / "3D-FRONT").glob("*.json"))[-1].stem
    args = ["render", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
            "--out", str(out), "--houses", house, "--resolution", "64x48", "--samples", "1", "--views-per-room", "2"]
    assert main(args) == 0
    raw = Layout(out).raw(house)
    meta = json.loads(raw.meta.read_text())
    assert len(meta["views"]) >= 3
    for v in meta["views"]:
        b = read_passes(raw.id_pass(v["index"]))
        assert np.mean(b["Depth"] > 1e6) < 0.005  # (almost) no pixel looks into the void
        things = {i for i in np.unique(b["IndexOB"]) if 0 < i < 30000}
        assert len(things) >= 2
    # the chosen views were written in the official format and reproduce the same poses
    cams = CameraFile(out / "camera_data.json").views(house)
    np.testing.assert_allclose([c.world_to_camera for c in cams], [v["world_to_camera"] for v in meta["views"]],
                               atol=1e-9)


def test_a_cramped_bedroom_gets_its_views_by_relaxing_one_step(tmp_path, monkeypatch):
    """The issue's case: every strict candidate in a small, full bedroom is too close to a wall or a
    wardrobe; relaxing the clearance finds both views, and the report says so."""
    from front_render.render import camera_sampler

    from . import scenes

    front, future = scenes.cramped_house(tmp_path)
    scene = load_house(front / "cramped.json", future, load_model_info(future / "model_info.json"))
    cfg = SamplerConfig(views_per_room=2)
    report: list = []
    views = sample_views(scene, cfg, 4 / 3, report)
    bedroom, living = report
    assert bedroom["found"] == 2 and bedroom["step"] == "clearance" and "why" not in bedroom
    assert living["found"] == 2 and living["step"] == "strict"
    floor = next(m for m in scene.stuff if m.room == "Bedroom-1" and m.category_id == categories.FLOOR)
    for v in views[:2]:
        assert _inside(camera_to_world(v.world_to_camera)[:3, 3][[0, 2]], floor.vertices[floor.faces])
    monkeypatch.setattr(camera_sampler, "RELAXATION", camera_sampler.RELAXATION[:1])
    strict: list = []
    sample_views(scene, cfg, 4 / 3, strict)
    assert strict[0]["found"] == 0 and strict[0]["why"].endswith("too close to a wall or furniture")


def test_every_furnished_sample_room_gets_the_views_asked(sample_data):
    for scene in _scenes(sample_data):
        report: list = []
        sample_views(scene, SamplerConfig(views_per_room=2), 4 / 3, report)
        for room in report:
            if room["things"] >= 2:
                assert room["found"] == 2, room
