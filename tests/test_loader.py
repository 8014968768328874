"""The 3D-FRONT loader on the real (trimmed) house, on generated houses and on broken input."""

import copy
import json
import math

import numpy as np
import pytest

from front_render.cli import main
from front_render.core import categories, objio
from front_render.core.errors import InputError
from front_render.load.cameras import CameraFile
from front_render.load.front3d import load_house, load_model_info
from front_render.sample.sample_houses import generate, write_model
from front_render.sample.shapes import table

from .conftest import fixture_path

REAL = fixture_path("front3d/sample_house_v2.json")


@pytest.fixture()
def real_house(tmp_path):
    """The real house with a 3D-FUTURE root holding a model for every valid=true furniture."""
    data = json.loads(REAL.read_text())
    future = tmp_path / "future"
    import random

    for f in data["furniture"]:
        if f.get("valid"):
            write_model(future / f["jid"], table(0.6, 0.5, 0.4), (0.5, 0.5, 0.5), random.Random(0))
    house = tmp_path / "front" / f"{data['uid']}.json"
    house.parent.mkdir()
    house.write_text(json.dumps(data))
    return house, future, data


def test_real_house_counts_categories_and_quirks(real_house):
    house, future, data = real_house
    bed_jid = next(f["jid"] for f in data["furniture"] if f.get("category") == "Bed")
    scene = load_house(house, future, {bed_jid: "King-size Bed"})  # model_info beats the JSON's "Bed"
    cats = sorted(t.category_id for t in scene.things)
    # sofa 28, tea table 5, nightstand 2, lounge chair 19 (JSON strings), bed 13 (model_info)
    assert cats == sorted([28, 5, 2, 19, 13])
    w = scene.warnings.counts
    assert w["dangling_ref"] == 1  # 8356/model
    assert w["invalid_model"] == 1  # the valid=false "Others"
    assert w["missing_model"] == 3  # 3120/model twice, 3127/model: not shipped
    assert not scene.void
    by_type = {m.mesh_type: m.category_id for m in scene.stuff}
    assert by_type["Floor"] == categories.FLOOR and by_type["CustomizedCeiling"] == categories.CEILING
    assert by_type["WallInner"] == categories.WALL and by_type["Door"] == categories.VOID
    assert len({t.instance_key for t in scene.things}) == len(scene.things)


def test_real_house_placement_by_hand(real_house, conventions):
    house, future, _ = real_house
    scene = load_house(house, future)
    sofa = next(t for t in scene.things if t.instance_key.endswith("furniture/105"))
    np.testing.assert_allclose(sofa.object_to_world, conventions["furniture"]["object_to_world"], atol=1e-5)
    # by hand: rot = [0, -0.70711, 0, -0.70711] is a yaw of +90 degrees about +Y; v = (0.3, 0.8, -0.2)
    # scaled (0.51229, 0.8, -0.20372) -> R: x' = z = -0.20372, z' = -x = -0.51229; + pos
    v = sofa.object_to_world @ np.array([0.3, 0.8, -0.2, 1.0])
    np.testing.assert_allclose(v[:3], [-1.4015 - 0.2 * 1.0186147589, 0.8, -0.5533 - 0.3 * 1.7076187134], atol=1e-4)


def test_model_info_is_authoritative_and_spellings_merge():
    assert categories.thing_id("Coffee Table") == categories.thing_id("Tea Table") == 5
    assert categories.thing_id("three-seat / multi-seat sofa") == 26
    assert categories.thing_id("Lounge Chair / Cafe Chair / Office Chair") == 19
    assert categories.thing_id("植物") == categories.VOID
    assert categories.thing_id(None) == categories.VOID
    assert len(categories.THING_IDS) == 34 and categories.THING_IDS == tuple(range(1, 35))


def test_generated_houses(sample_data):
    mi = load_model_info(sample_data / "3D-FUTURE-model" / "model_info.json")
    houses = sorted(p for p in (sample_data / "3D-FRONT").glob("*.json"))
    classes = set()
    for h in houses:
        s = load_house(h, sample_data / "3D-FUTURE-model", mi)
        classes |= {t.category_id for t in s.things}
        assert s.warnings.counts["dangling_ref"] >= 1 and s.warnings.counts["invalid_model"] >= 1
        assert {m.category_id for m in s.stuff} >= {categories.WALL, categories.FLOOR, categories.CEILING}
        assert any(m.mesh_type == "Cabinet" for m in s.stuff)  # string numbers parsed
    assert len(classes) >= 12
    cams = CameraFile(sample_data / "camera_data.json")
    assert set(cams.houses) == {h.stem for h in houses} and not cams.bad_keys


def test_sample_is_deterministic(tmp_path):
    generate(tmp_path / "a", 2, seed=5)
    generate(tmp_path / "b", 2, seed=5)
    files_a = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert files_a == files_b
    for rel in files_a:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    generate(tmp_path / "c", 2, seed=6)
    assert sorted((tmp_path / "c" / "3D-FRONT").iterdir()) != sorted((tmp_path / "a" / "3D-FRONT").iterdir())


def test_shared_model_in_last_house(sample_data):
    houses = sorted((sample_data / "3D-FRONT").glob("*.json"))
    jids = [{f["jid"] for f in json.loads(h.read_text())["furniture"] if f.get("valid")} for h in houses]
    assert jids[-1] & set().union(*jids[:-1])


def _broken(real_house, tmp_path, mutate):
    house, future, data = real_house
    d = copy.deepcopy(data)
    mutate(d)
    p = tmp_path / "broken.json"
    p.write_text(json.dumps(d) if not isinstance(d, str) else d)
    return p, future


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.pop("scene"), "$.scene"),
    (lambda d: d.__setitem__("furniture", {}), "$.furniture"),
    (lambda d: d["mesh"][0].__setitem__("xyz", "1,2,3"), "$.mesh[0].xyz"),
    (lambda d: d["mesh"][1]["xyz"].__setitem__(4, "abc"), "$.mesh[1].xyz[4]"),
    (lambda d: d["mesh"][2].__setitem__("faces", [0, 1, 99999]), "$.mesh[2].faces"),
    (lambda d: d["scene"]["room"][0]["children"][9].__setitem__("pos", [1, 2]), "$.scene.room[0].children[9].pos"),
    (lambda d: d["furniture"][2].__setitem__("jid", "../../etc"), "$.furniture[2].jid"),
    (lambda d: d["furniture"][2].__setitem__("jid", "a/b"), "$.furniture[2].jid"),
    (lambda d: d.__setitem__("uid", "../x"), "$.uid"),
    (lambda d: d["scene"]["room"][0].__setitem__("children", None), "$.scene.room[0].children"),
])
def test_malformed_input_names_file_and_field(real_house, tmp_path, mutate, field):
    p, future = _broken(real_house, tmp_path, mutate)
    with pytest.raises(InputError) as e:
        load_house(p, future)
    assert e.value.field == field and str(p) in str(e.value)


def test_truncated_json(tmp_path):
    p = tmp_path / "t.json"
    p.write_text(REAL.read_text()[:5000])
    with pytest.raises(InputError, match="malformed JSON at line"):
        load_house(p, tmp_path)


@pytest.mark.parametrize("scale, code", [([0, 1, 1], "bad_scale"), ([float("nan"), 1, 1], "bad_scale"),
                                         ([1e4, 1, 1], "bad_scale")])
def test_bad_scales_are_skipped_and_counted(real_house, tmp_path, scale, code):
    def mutate(d):
        d["scene"]["room"][0]["children"][9]["scale"] = scale

    house, future, data = real_house
    d = copy.deepcopy(data)
    mutate(d)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    s = load_house(p, future)
    assert s.warnings.counts[code] == 1
    assert not any(t.instance_key.endswith("furniture/105") for t in s.things)


def test_string_numbers_and_null_uvs(real_house, tmp_path):
    house, future, data = real_house
    d = copy.deepcopy(data)
    d["mesh"][0]["xyz"] = [str(v) for v in d["mesh"][0]["xyz"]]
    d["mesh"][0]["uv"][0] = None
    p = tmp_path / "q.json"
    p.write_text(json.dumps(d))
    s = load_house(p, future)
    m = next(m for m in s.stuff if m.uid == d["mesh"][0]["uid"])
    np.testing.assert_allclose(m.vertices.ravel(), [float(v) for v in d["mesh"][0]["xyz"]])
    assert m.uvs is None and s.warnings.counts["null_uv"] == 1


def test_inspect_json(real_house, capsys):
    house, future, _ = real_house
    assert main(["inspect", "--front", str(house.parent), "--future", str(future), house.stem, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"rooms", "things", "stuff", "void", "warnings"}
    assert len(out["things"]) == 4  # the bed is void without model_info ("Bed" is a super-category)
    assert out["warnings"]["dangling_ref"]["count"] == 1
    t = out["things"][0]
    assert set(t) >= {"instance_key", "jid", "category_id", "object_to_world"}
    assert all(math.isfinite(v) for row in t["object_to_world"] for v in row)


def test_inspect_bad_house_is_a_clear_error(tmp_path, caplog):
    (tmp_path / "front").mkdir()
    (tmp_path / "front" / "h.json").write_text("{\"uid\": 3")
    assert main(["inspect", "--front", str(tmp_path / "front"), "--future", str(tmp_path), "h"]) == 2
    assert "h.json: $: malformed JSON at line 1" in caplog.text


def test_instance_keys_made_unique_even_when_the_suffix_is_taken(sample_data, tmp_path):
    """Children sharing one instance id, one of them already named like the first suffix: the
    de-duplication must terminate with distinct keys (it once looped forever)."""
    house = sorted((sample_data / "3D-FRONT").glob("*.json"))[0]
    d = json.loads(house.read_text())
    room = d["scene"]["room"][0]
    fur = next(c for c in room["children"] if c["instanceid"].startswith("furniture/0"))
    n = len(room["children"])
    # child n is named like the suffix child n + 1 would get: the old loop set that same key forever
    room["children"] += [dict(fur, instanceid=f"{fur['instanceid']}#{n + 1}"), dict(fur)]
    p = tmp_path / house.name
    p.write_text(json.dumps(d))
    s = load_house(p, sample_data / "3D-FUTURE-model")
    keys = [i.instance_key for i in s.instances]
    mine = [k for k in keys if k.startswith(f"{room['instanceid']}/{fur['instanceid']}")]
    assert len(mine) == 3 and len(keys) == len(set(keys))


def test_resampled_cameras_replace_only_their_own_house(tmp_path):
    from front_render.core.paths import Layout
    from front_render.load.cameras import View, write_official

    ds = Layout(tmp_path)
    ds.cameras.write_text(json.dumps({"house_1.jpg": {"camera": {}}, "house_b_0.jpg": {"camera": {}}}))
    write_official(ds.cameras, {"house": [View(0, 60.0, np.eye(4))]}, 4 / 3)
    assert sorted(json.loads(ds.cameras.read_text())) == ["house_0.jpg", "house_b_0.jpg"]


@pytest.mark.parametrize("text,verts,tris", [
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1/1 2/2/2 3/3/3\n", 3, [[0, 1, 2]]),  # 3D-FUTURE's v/vt/vn faces
    (b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n", 4, [[0, 1, 2], [0, 2, 3]]),  # a quad: fanned
    (b"v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\nf -3 -2 -1\n", 3, [[0, 1, 2]]),  # vertex colours, negative
])
def test_obj_reader_fast_and_careful_paths_agree(tmp_path, text, verts, tris):
    p = tmp_path / "m.obj"
    p.write_bytes(text)
    v, t = objio.read_mesh(p)
    assert v.shape == (verts, 3) and t.tolist() == tris


@pytest.mark.parametrize("text,msg", [(b"v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n", "line 2: malformed vertex"),
                                      (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "face index outside 1..3"),
                                      (b"v 0 0 nan\nf 1 1 1\n", "non-finite vertex")])
def test_obj_reader_names_what_is_wrong(tmp_path, text, msg):
    p = tmp_path / "m.obj"
    p.write_bytes(text)
    with pytest.raises(ValueError, match=msg):
        objio.read_mesh(p)


def test_every_mesh_type_becomes_what_the_docs_say():
    """docs/front3d_format.md's table of 3D-FRONT mesh types is the code's (Baseboards are wall)."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "front3d_format.md").read_text()
    table = text.split("<!-- mesh-types -->")[1].split("<!-- /mesh-types -->")[0]
    names = {"wall": categories.WALL, "floor": categories.FLOOR, "ceiling": categories.CEILING, "void": categories.VOID,
             "door": categories.DOOR, "window": categories.WINDOW}
    seen = set()
    for row in table.strip().splitlines()[2:]:
        types, seed, extended = (c.strip() for c in row.strip("|").split("|")[:3])
        for t in (x.strip().strip("`").replace('""', "") for x in types.split(",")):
            seen.add(t)
            assert categories.stuff_class(t, "seed") == names[seed], t
            if " or " not in extended:  # pieces of an opening are labelled by openings.py, not by type
                assert categories.stuff_class(t, "extended") == names[extended], t
    assert categories.stuff_class("Baseboard") == categories.WALL
    assert {"Baseboard", "Cornice", "Pocket", "Hole", "WallOuter", "CustomizedCeiling", ""} <= seen
