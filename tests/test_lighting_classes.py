"""--lighting natural|mixed and --classes extended: the decisions (pure) and real Cycles builds of the
sample houses, checked against the oracle rasteriser (tests/raster.py) and the properties users see."""

import json
import math

import numpy as np
import pytest
from PIL import Image

from front_render import categories
from front_render.cli import main
from front_render.config import CAMERA_SAMPLES, NATURAL_SAMPLES, RenderConfig
from front_render.conventions import FRONT_TO_BLENDER, transform_points
from front_render.front3d import load_house, load_model_info
from front_render.image_files import CLIP_QUANTILE, MIDDLE_GREY, beauty_to_srgb, exposed_to_srgb
from front_render.lighting import daylight, lamp_strength, view_lighting
from front_render.paths import Layout
from front_render.validate import validate
from tests import raster

from .conftest import renders


def test_daylight_is_per_view_deterministic_and_physical():
    a, b = daylight(1234), daylight(1235)
    assert a == daylight(1234) and a != b
    for d in (a, b):
        w = np.array(d["sun_direction_world"])
        assert abs(np.linalg.norm(w) - 1) < 1e-5
        assert w[1] > 0 and math.isclose(math.degrees(math.asin(w[1])), d["sun_elevation_deg"], abs_tol=1e-3)
        np.testing.assert_allclose(FRONT_TO_BLENDER[:3, :3] @ w, d["sun_direction_blender"], atol=1e-5)
        assert 1 <= d["turbidity"] <= 10


def test_lighting_modes_and_their_defaults():
    assert view_lighting(RenderConfig(), 7) is None  # the seed's camera light: nothing per view
    nat, mix = view_lighting(RenderConfig(lighting="natural"), 7), view_lighting(RenderConfig(lighting="mixed"), 7)
    assert nat is not None and mix is not None
    assert nat.mode == "natural" and nat.fill_energy == 0 and mix.fill_energy > 0
    assert nat.sun_direction_world == mix.sun_direction_world  # same view, same sun
    assert RenderConfig().samples == CAMERA_SAMPLES and RenderConfig(lighting="natural").samples == NATURAL_SAMPLES
    assert RenderConfig(lighting="natural", samples=5).samples == 5
    assert RenderConfig().light_tree is True and RenderConfig(lighting="mixed").light_tree is False
    assert RenderConfig(lighting="natural", light_tree=True).light_tree is True
    with pytest.raises(ValueError, match="--lighting"):
        RenderConfig(lighting="sunny")
    with pytest.raises(ValueError, match="--classes"):
        RenderConfig(classes="all")


def test_lamp_power_is_spread_over_the_lamp_surface():
    assert lamp_strength("ceiling lamp", 2.0) == pytest.approx(lamp_strength("ceiling lamp", 1.0) / 2)
    assert lamp_strength("pendant lamp", 1.0, scale=2.0) == pytest.approx(2 * lamp_strength("pendant lamp", 1.0))
    assert categories.lamp_kind("Floor Lamp") == "floor lamp" and categories.lamp_kind("floor  lamp") == "floor lamp"
    assert categories.lamp_kind("Nightstand") is None and categories.lamp_kind(None) is None


def test_class_sets_extend_the_seed_without_moving_it():
    seed, ext = categories.class_set("seed"), categories.class_set("extended")
    assert ext[:len(seed)] == seed and [c.id for c in ext[len(seed):]] == [categories.DOOR, categories.WINDOW]
    assert categories.stuff_ids("extended") == categories.LAYOUT_IDS + (38, 39)
    assert [categories.stuff_index(c) for c in categories.stuff_ids("extended")] == [1, 2, 3, 4, 5]
    assert categories.stuff_class("Door") == categories.VOID == categories.stuff_class("Window")
    assert categories.stuff_class("Door", "extended") == 38 and categories.stuff_class("BayWindow", "extended") == 39
    assert categories.stuff_class("Hole", "extended") == categories.VOID


def test_exposure_puts_the_log_average_at_middle_grey_and_clips_little():
    rng = np.random.default_rng(0)
    scene = rng.lognormal(mean=-3.0, sigma=1.5, size=(60, 80, 3)).astype(np.float32)
    scene[:10, :20] = np.linspace(100, 1000, 200).reshape(10, 20, 1)  # a window onto the sky: 4 % of the image
    for scale in (1e-3, 1.0, 1e3):  # any absolute brightness: the same image
        rgb, ex = exposed_to_srgb(scene * scale)
        lum = (scene * scale) @ np.array([0.2126, 0.7152, 0.0722])
        assert math.isclose(ex["exposure"] * math.exp(np.log(lum).mean()), MIDDLE_GREY, rel_tol=1e-3)
        clipped = (rgb == 255).any(-1).mean()
        assert clipped <= 1 - CLIP_QUANTILE + 1e-3  # the shoulder rolls the sky off instead of clipping it
        window = rgb[:10, :20].mean(-1)
        assert window.min() > 200 and len(np.unique(window)) > 10  # bright, with its gradient kept
        assert 60 < rgb.mean() < 180
    np.testing.assert_array_equal(exposed_to_srgb(scene)[0], exposed_to_srgb(scene * 1e3)[0])
    assert beauty_to_srgb(scene).dtype == np.uint8  # the camera mode's fixed curve is untouched


@pytest.fixture(scope="module")
@renders
def natural_extended(sample_data, tmp_path_factory):
    """The sample houses under natural lighting with doors and windows as classes: one real Cycles build."""
    out = tmp_path_factory.mktemp("natural")
    rc = main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
               "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "96x72",
               "--samples", "4", "--lighting", "natural", "--classes", "extended", "--keep-empty"])
    assert rc == 0
    return Layout(out)


def _images(ds: Layout) -> list[tuple[str, dict]]:
    return [(sp, im) for sp in ("train", "test")
            for im in json.loads(ds.annotations("panoptic", sp).read_text())["images"]]


def test_natural_build_is_valid_exposed_and_records_its_light(natural_extended):
    ds = natural_extended
    rep = validate(ds.root)
    assert rep.ok, {k: v for k, v in rep.as_dict().items() if v["failed"]}
    info = json.loads(ds.dataset_info.read_text())
    assert info["config"]["lighting"] == "natural" and info["config"]["samples"] == 4
    suns = set()
    for sp, im in _images(ds):
        light = im["lighting"]
        assert light["mode"] == "natural" and light["exposure"] > 0 and light["white"] >= 1
        suns.add(tuple(light["sun_direction_world"]))
        rgb = np.asarray(Image.open(ds.path("images", sp, im["file_name"][:-4])).convert("RGB"))
        assert 40 < rgb.mean() < 200, im["file_name"]
        assert (rgb == 255).any(-1).mean() < 0.01, im["file_name"]  # fewer than 1 % of pixels clip (the JPEG)
    assert len(suns) == len(_images(ds))  # the sun moves from view to view
    assert main(["preview", str(ds.root), "--max", "1"]) == 0
    assert "natural light: sun" in (ds.root / "preview" / "index.html").read_text()


def _luma(ds, sp, im):
    rgb = np.asarray(Image.open(ds.path("images", sp, im["file_name"][:-4])).convert("RGB")).astype(float)
    return rgb @ [0.2126, 0.7152, 0.0722], rgb


def test_lamps_glow_and_the_sky_shows_through_openings(natural_extended):
    ds = natural_extended
    from front_render.image_files import rgb_to_id

    lamp_ratio, sky = [], []
    for sp, im in _images(ds):
        luma, rgb = _luma(ds, sp, im)
        pan = rgb_to_id(np.asarray(Image.open(ds.path("panoptic", sp, im["file_name"][:-4]))))
        seg = json.loads(ds.annotations("panoptic", sp).read_text())["annotations"]
        for s in next(a for a in seg if a["image_id"] == im["id"])["segments_info"]:
            if s["category_id"] in (33, 34) and s["area"] >= 6:
                lamp_ratio.append(luma[pan == s["id"]].mean() / luma.mean())
        depth = np.asarray(Image.open(ds.path("depth_mm", sp, im["file_name"][:-4])))
        if (depth == 0).mean() > 0.01:  # the camera looks out through a window or door
            sky.append((luma[depth == 0].mean() / luma.mean(), rgb[depth == 0].mean(0)))
    assert lamp_ratio and np.median(lamp_ratio) > 1.5, lamp_ratio  # lamps are among the brightest things
    assert sky, "no sample view looks out of a window"
    assert all(ratio > 1.0 for ratio, _ in sky)  # daylight outside is brighter than the room
    # blue rather than red, but for a low sun or the ground below the horizon
    assert np.mean([colour[2] >= colour[0] for _, colour in sky]) > 0.5


def test_door_and_window_pixels_agree_with_the_oracle(natural_extended, sample_data):
    """Every stuff class, door and window included, against an independent z-buffer of the house's meshes
    and its placed models at the pixel centres."""
    from front_render.objio import read_mesh

    ds = natural_extended
    mi = load_model_info(sample_data / "3D-FUTURE-model" / "model_info.json")
    scenes, agree, total = {}, {c: 0 for c in categories.stuff_ids("extended")}, dict.fromkeys(
        categories.stuff_ids("extended"), 0)
    for sp, im in _images(ds):
        h = im["house_uid"]
        if h not in scenes:
            scene = load_house(sample_data / "3D-FRONT" / f"{h}.json", sample_data / "3D-FUTURE-model", mi)
            tris = [m.vertices[m.faces] for m in scene.stuff]
            labels = [np.full(len(m.faces), categories.stuff_class(m.mesh_type, "extended")) for m in scene.stuff]
            for inst in scene.instances:
                v, t = read_mesh(inst.raw_model)
                tris.append(transform_points(inst.object_to_world, v)[t])
                labels.append(np.full(len(t), -1))
            scenes[h] = (np.concatenate(tris), np.concatenate(labels))
        tris, labels = scenes[h]
        w2c = np.array(im["world_to_camera"])
        cam = transform_points(w2c, tris.reshape(-1, 3)).reshape(-1, 3, 3)
        _, want = raster.zbuffer(cam, labels, np.array(im["K"]), im["width"], im["height"], im["near"])
        got = np.asarray(Image.open(ds.path("panoptic_stuff", sp, im["file_name"][:-4])))
        for cid in total:
            a, b = want == cid, got == categories.stuff_index(cid)
            agree[cid] += int((a & b).sum())
            total[cid] += int((a | b).sum())
    for cid in (categories.DOOR, categories.WINDOW):
        assert total[cid] > 20, f"no sample view shows a {categories.BY_ID[cid].name}"
    for cid in total:
        assert agree[cid] / total[cid] > 0.995, (categories.BY_ID[cid].name, agree[cid], total[cid])


def test_the_seed_build_has_neither_new_classes_nor_light_records(built_dataset):
    pan = json.loads(built_dataset.annotations("panoptic", "train").read_text())
    assert [c["id"] for c in pan["categories"]] == [c.id for c in categories.CATEGORIES]
    assert all("lighting" not in im for im in pan["images"])
    info = json.loads(built_dataset.dataset_info.read_text())
    assert "classes" not in info and info["config"]["lighting"] == "camera"


def test_mixed_adds_a_camera_fill_to_the_same_daylight(natural_extended, sample_data, tmp_path):
    from front_render.exrio import read_passes

    house = sorted(p.stem for p in (sample_data / "3D-FRONT").glob("*.json"))[0]
    out = tmp_path / "mixed"
    assert main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                 "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--houses", house,
                 "--resolution", "96x72", "--samples", "4", "--lighting", "mixed", "--views-per-house", "2",
                 "--keep-empty"]) == 0
    mixed, natural = Layout(out), natural_extended
    images = [im for _, im in _images(mixed)]
    assert images and all(im["lighting"]["mode"] == "mixed" and im["lighting"]["fill_energy"] > 0 for im in images)
    for im in images:  # the same view under the same sun and sky, plus the fill: more light everywhere
        k = im["view_index"]
        lin = {name: read_passes(ds.raw(house).beauty(k))["Combined"][..., :3].mean() for name, ds in
               (("mixed", mixed), ("natural", natural))}
        assert lin["mixed"] > 1.02 * lin["natural"], lin


def test_detectron2_metadata_follows_the_class_set():
    from front_render.integrations import panoptic_separated_metadata

    seed, ext = panoptic_separated_metadata(), panoptic_separated_metadata("extended")
    assert seed["stuff_classes"] == ["things", "wall", "floor", "ceiling"]
    assert ext["stuff_classes"] == seed["stuff_classes"] + ["door", "window"]
    # the contiguous id is the value panoptic_stuff holds, in both sets
    assert ext["stuff_dataset_id_to_contiguous_id"] == {c: categories.stuff_index(c) for c in categories.stuff_ids("extended")}
