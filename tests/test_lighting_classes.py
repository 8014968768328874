"""--lighting natural|mixed and --classes extended: the decisions (pure) and real Cycles builds of the
sample houses, checked against the oracle rasteriser (tests/raster.py) and the properties users see."""

import json
import math

import numpy as np
import pytest
from PIL import Image

from front_render.cli import main
from front_render.consume.validate import validate
from front_render.core import categories
from front_render.core.config import CAMERA_SAMPLES, MODES, NATURAL_SAMPLES, RenderConfig
from front_render.core.conventions import FRONT_TO_BLENDER, transform_points
from front_render.core.image_files import CLIP_QUANTILE, MIDDLE_GREY, beauty_to_srgb, exposed_to_srgb
from front_render.core.paths import Layout
from front_render.load.front3d import load_house, load_model_info
from front_render.render.lighting import daylight, lamp_strength, view_lighting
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


def test_every_lighting_mode_says_what_it_adds_to_the_scene_and_the_record():
    """What the worker, post and validate see of a mode follows from its MODES entry alone."""
    for m in MODES.values():
        cfg = RenderConfig(lighting=m.name, exposure="fixed", portals=True)
        lights = cfg.lights()
        assert lights.camera_light_w == (getattr(cfg, m.camera_light) if m.camera_light else 0.0)
        assert (lights.camera_light_radius_m > 0) == bool(m.camera_light)
        day = view_lighting(cfg, 3)
        assert (day is not None) == m.house_light  # the record's sun and sky
        assert (lights.sun_strength > 0 and lights.lamp_scale > 0 and lights.portals) == m.house_light
        assert (lights.exposure == "auto") == m.exposed("fixed") == m.house_light  # always exposed with daylight
        assert m.exposed("auto") and cfg.samples == m.samples
        if day is not None:
            assert day.mode == m.name and day.fill_energy == lights.camera_light_w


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
    """The sample houses under natural lighting with doors and windows as classes and window portals: one
    real Cycles build."""
    out = tmp_path_factory.mktemp("natural")
    rc = main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
               "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "96x72",
               "--samples", "4", "--lighting", "natural", "--classes", "extended", "--portals", "--keep-empty"])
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
    for house in {im["house_uid"] for _, im in _images(ds)}:  # a portal per window (each room has one)
        job = json.loads(ds.raw(house).job.read_text())
        windows = [op for op in job["openings"] if op["category_id"] == categories.WINDOW]
        assert windows and len(job["portals"]) == len(windows)
    assert main(["preview", str(ds.root), "--max", "1"]) == 0
    assert "natural light, sun" in (ds.root / "preview" / "index.html").read_text()


def _luma(ds, sp, im):
    rgb = np.asarray(Image.open(ds.path("images", sp, im["file_name"][:-4])).convert("RGB")).astype(float)
    return rgb @ [0.2126, 0.7152, 0.0722], rgb


def test_lamps_glow_and_the_sky_shows_through_openings(natural_extended):
    ds = natural_extended
    from front_render.core.image_files import rgb_to_id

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
            H, W = depth.shape
            vs, us = np.mgrid[0:H, 0:W]
            rays = np.stack([us, vs, np.ones_like(us)], -1) @ np.linalg.inv(im["K"]).T
            up = (rays @ np.array(im["camera_to_world"])[:3, :3].T)[..., 1] > 0  # above the horizon
            out = depth == 0
            sky.append((luma[out].mean() / luma.mean(), rgb[out & up].mean(0) if (out & up).any() else None,
                        rgb[out & ~up].mean(0) if (out & ~up).any() else None))
    assert lamp_ratio and np.median(lamp_ratio) > 1.5, lamp_ratio  # lamps are among the brightest things
    assert sky, "no sample view looks out of a window"
    assert all(ratio > 1.0 for ratio, _, _ in sky)  # daylight outside is brighter than the room
    above = [c for _, c, _ in sky if c is not None]
    below = [c for _, _, c in sky if c is not None]
    assert above and np.mean([c[2] >= c[0] for c in above]) > 0.5  # the sky is blue rather than red
    assert below, "no view sees the ground outside"  # a horizon, not a sky below the window sill
    assert np.mean([c[1] / c[2] for c in below]) > np.mean([c[1] / c[2] for c in above])  # greener than the sky


def _oracle_openings(house: dict) -> tuple[list, list, dict]:
    """The sample house's openings as the rule in docs/openings.md describes them, written here on its own
    terms (axis-aligned walls): (triangles with their labels, window boxes, mesh uid -> label). A Window or
    Door piece and the Pockets and Holes within 10 cm of it are one opening; a Hole with height is not a
    surface and a Hole-only opening is lined by its box's sides; an opening at the floor is a door."""
    parts = [m for m in house["mesh"] if m["type"] in ("Window", "Door", "Pocket", "Hole")]
    box = {m["uid"]: (np.reshape(m["xyz"], (-1, 3)).min(0), np.reshape(m["xyz"], (-1, 3)).max(0)) for m in parts}
    groups: list[list[dict]] = []
    for m in sorted(parts, key=lambda m: m["type"] not in ("Window", "Door")):
        lo, hi = box[m["uid"]]
        home = next((g for g in groups if any(np.all(lo <= box[o["uid"]][1] + 0.1) and
                                              np.all(box[o["uid"]][0] - 0.1 <= hi) for o in g)), None)
        if home is None:
            groups.append([m])
        else:
            home.append(m)
    tris, labels, windows, by_uid = [], [], [], {}
    for g in groups:
        types = {m["type"] for m in g}
        lo = np.min([box[m["uid"]][0] for m in g], axis=0)
        hi = np.max([box[m["uid"]][1] for m in g], axis=0)
        cid = categories.WINDOW if "Window" in types or ("Door" not in types and lo[1] > 0.3) else categories.DOOR
        by_uid.update({m["uid"]: cid for m in g})
        if cid == categories.WINDOW:
            windows.append((lo, hi))
        if "Pocket" not in types:  # a passage: its box's sides and head
            thin = 0 if hi[0] - lo[0] < hi[2] - lo[2] else 2
            side = 2 - thin
            for k, v in ((side, lo[side]), (side, hi[side]), (1, hi[1])):
                i, j = (a_ for a_ in range(3) if a_ != k)
                corners = []
                for ci, cj in ((lo[i], lo[j]), (hi[i], lo[j]), (hi[i], hi[j]), (lo[i], hi[j])):
                    p = np.zeros(3)
                    p[k], p[i], p[j] = v, ci, cj
                    corners.append(p)
                tris += [np.array(corners[:3]), np.array([corners[0], corners[2], corners[3]])]
                labels += [cid, cid]
    return list(zip(tris, labels, strict=True)), windows, by_uid


def _entry(lo, hi, origin, dirs):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - origin) / dirs, (hi - origin) / dirs
    t_in = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(-1)
    t_out = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(-1)
    return np.where((t_out >= t_in) & (t_in > 0), t_in, np.inf)


def test_door_and_window_pixels_agree_with_the_oracle(natural_extended, sample_data):
    """Every stuff class against an independent z-buffer of the house's meshes and its placed models at
    the pixel centres, with the opening rule of docs/openings.md: a window's pieces and whatever is seen
    through its box are window, a door's pieces are door, what is seen through a doorway is itself."""
    from front_render.core.objio import read_mesh

    ds = natural_extended
    mi = load_model_info(sample_data / "3D-FUTURE-model" / "model_info.json")
    scenes, agree, total = {}, {c: 0 for c in categories.stuff_ids("extended")}, dict.fromkeys(
        categories.stuff_ids("extended"), 0)
    seen_through = 0
    for sp, im in _images(ds):
        h = im["house_uid"]
        if h not in scenes:
            house = json.loads((sample_data / "3D-FRONT" / f"{h}.json").read_text())
            extra, windows, by_uid = _oracle_openings(house)
            tris, labels = [t for t, _ in extra], [lab for _, lab in extra]
            for m in house["mesh"]:
                xyz = np.reshape(np.array(m["xyz"], float), (-1, 3))
                if m["type"] == "Hole" and np.ptp(xyz[:, 1]) > 0.01:
                    continue
                t = np.reshape(m["faces"], (-1, 3))
                tris += list(xyz[t])
                plain = categories.stuff_class(m["type"], "extended")
                labels += [by_uid.get(m["uid"], plain)] * len(t)
            scene = load_house(sample_data / "3D-FRONT" / f"{h}.json", sample_data / "3D-FUTURE-model", mi)
            for inst in scene.instances:
                v, t = read_mesh(inst.raw_model)
                tris += list(transform_points(inst.object_to_world, v)[t])
                labels += [-1] * len(t)
            scenes[h] = (np.array(tris), np.array(labels), windows)
        tris, labels, windows = scenes[h]
        w2c = np.array(im["world_to_camera"])
        K = np.array(im["K"])
        cam = transform_points(w2c, tris.reshape(-1, 3)).reshape(-1, 3, 3)
        depth, want = raster.zbuffer(cam, labels, K, im["width"], im["height"], im["near"])
        vs, us = np.mgrid[0:im["height"], 0:im["width"]]
        d_cam = np.stack([us, vs, np.ones_like(us)], -1).reshape(-1, 3) @ np.linalg.inv(K).T
        c2w = np.linalg.inv(w2c)
        dirs, origin = d_cam @ c2w[:3, :3].T, c2w[:3, 3]
        t_hit = np.where(depth.ravel() > 0, depth.ravel(), np.inf)
        through = np.zeros(len(dirs), bool)
        for lo, hi in windows:
            t_in = _entry(lo, hi, origin, dirs)
            through |= np.isfinite(t_in) & (t_hit > t_in + 1e-3)
        through = through.reshape(want.shape) & (want != -1)
        seen_through += int((through & (depth == 0)).sum())
        want[through] = categories.WINDOW
        got = np.asarray(Image.open(ds.path("panoptic_stuff", sp, im["file_name"][:-4])))
        for cid in total:
            a, b = want == cid, got == categories.stuff_index(cid)
            agree[cid] += int((a & b).sum())
            total[cid] += int((a | b).sum())
    for cid in (categories.DOOR, categories.WINDOW):
        assert total[cid] > 20, f"no sample view shows a {categories.BY_ID[cid].name}"
    assert seen_through > 20, "no sample view sees the outdoors through a window"
    for cid in total:
        assert agree[cid] / total[cid] > 0.995, (categories.BY_ID[cid].name, agree[cid], total[cid])


def test_the_seed_build_has_no_new_classes_and_records_only_its_exposure(built_dataset):
    pan = json.loads(built_dataset.annotations("panoptic", "train").read_text())
    assert [c["id"] for c in pan["categories"]] == [c.id for c in categories.CATEGORIES]
    # the camera light is the seed's: an image records only the exposure post gave it
    assert all(set(im["lighting"]) == {"mode", "exposure", "white", "middle_grey"} and im["lighting"]["mode"] == "camera"
               for im in pan["images"])
    info = json.loads(built_dataset.dataset_info.read_text())
    assert "classes" not in info and info["config"]["lighting"] == "camera"


def test_mixed_adds_a_camera_fill_to_the_same_daylight(natural_extended, sample_data, tmp_path):
    from front_render.core.exrio import read_passes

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
        assert lin["mixed"] > 1.01 * lin["natural"], lin  # a weak fill (20 W) on brighter openings: ~1.4 %


def test_detectron2_metadata_follows_the_class_set():
    from front_render.train.integrations import panoptic_separated_metadata

    seed, ext = panoptic_separated_metadata(), panoptic_separated_metadata("extended")
    assert seed["stuff_classes"] == ["things", "wall", "floor", "ceiling"]
    assert ext["stuff_classes"] == seed["stuff_classes"] + ["door", "window"]
    # the contiguous id is the value panoptic_stuff holds, in both sets
    assert ext["stuff_dataset_id_to_contiguous_id"] == {c: categories.stuff_index(c) for c in categories.stuff_ids("extended")}


@pytest.mark.render
def test_camera_exposure_evens_views_out_and_leaves_ground_truth_alone(sample_data, tmp_path):
    """--exposure auto (the default) against the seed's fixed curve on the same views: only the RGB and
    its exposure record differ; every view lands in the stated band with nothing clipped."""
    house = sorted(p.stem for p in (sample_data / "3D-FRONT").glob("*.json"))[0]
    built = {}
    for mode in ("fixed", "auto"):
        out = tmp_path / mode
        assert main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                     "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--houses", house,
                     "--resolution", "80x60", "--samples", "4", "--exposure", mode, "--keep-empty"]) == 0
        built[mode] = Layout(out)
        assert validate(out).ok
    fixed, auto = built["fixed"], built["auto"]
    means = []
    for sp, im in _images(auto):
        stem = im["file_name"][:-4]
        for kind in ("panoptic", "panoptic_stuff", "depth_mm"):
            assert np.array_equal(np.asarray(Image.open(auto.path(kind, sp, stem))),
                                  np.asarray(Image.open(fixed.path(kind, sp, stem)))), kind
        rgb = np.asarray(Image.open(auto.path("images", sp, stem)))
        means.append(rgb.mean())
        assert (rgb.max(-1) == 255).mean() <= 0.005
        assert im["lighting"]["mode"] == "camera" and im["lighting"]["exposure"] > 0
    assert all(90 <= m <= 130 for m in means), means
    for kind in ("instances", "amodal"):
        a = json.loads(auto.annotations(kind, "test").read_text())
        f = json.loads(fixed.annotations(kind, "test").read_text())
        assert a["annotations"] == f["annotations"]
        assert [{k: v for k, v in im.items() if k != "lighting"} for im in a["images"]] == f["images"]
