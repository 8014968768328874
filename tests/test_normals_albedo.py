"""Surface normals and albedo (--normals, --albedo): known planes have known normals in the camera frame,
files are referenced, read back, validated and previewed; the default build has neither."""

import json

import numpy as np
import pytest
from PIL import Image

from front_render.cli import main
from front_render.consume.dataset import FrontPanoptic3D
from front_render.consume.validate import validate
from front_render.core import categories

from . import scenes


def _angle_deg(n, want):
    return np.degrees(np.arccos(np.clip(n @ np.array(want, float), -1, 1)))


@pytest.mark.render
def test_normals_of_walls_floor_and_ceiling_are_the_plane_normals(normals_build):
    r = FrontPanoptic3D(normals_build, "test")[0]
    n = r.normals()
    assert n.shape == (r.height, r.width, 3)
    stuff = np.asarray(Image.open(normals_build / "panoptic_stuff" / "test" / f"{r.house_uid}_{r.view_index}.png"))
    depth = r.depth()
    # the camera looks along world -z with +y up: the floor's +y is camera (0, -1, 0), the ceiling's -y is
    # (0, 1, 0), the back wall's +z (towards the camera) is (0, 0, -1)
    cases = {"floor": (stuff == categories.stuff_index(categories.FLOOR), (0, -1, 0)),
             "ceiling": (stuff == categories.stuff_index(categories.CEILING), (0, 1, 0)),
             "back wall": ((stuff == categories.stuff_index(categories.WALL)) & (np.abs(depth - 5.0) < 1e-3),
                           (0, 0, -1))}
    for name, (sel, want) in cases.items():
        assert sel.sum() > 50, name
        assert np.mean(_angle_deg(n[sel], want) < 2.0) >= 0.99, name
    assert np.all(n[depth == 0] == 0)  # the window: no surface, no normal
    length = np.linalg.norm(n[depth > 0], axis=-1)
    np.testing.assert_allclose(length, 1.0, atol=1e-4)


@pytest.mark.render
def test_albedo_is_the_diffuse_colour_and_everything_is_referenced(normals_build):
    ds = FrontPanoptic3D(normals_build, "test")
    r = ds[0]
    im = json.loads((normals_build / "annotations" / "instances_test.json").read_text())["images"][0]
    assert im["normal_file"] == f"normals/test/{r.house_uid}_{r.view_index}.exr"
    assert im["albedo_file"] == f"albedo/test/{r.house_uid}_{r.view_index}.png"
    a = r.albedo()
    assert a.shape == (r.height, r.width, 3)
    cube = next(x for x in r.instances if x.jid == scenes.BOX_JID)
    inner = cube.mask()
    red, green = a[inner][:, 0].astype(float).mean(), a[inner][:, 1].astype(float).mean()
    assert red > 2 * green  # the cube's texture is red (no light, no shading: the albedo)
    b = ds.torch()[0]
    assert b["normals"].shape == (3, r.height, r.width) and b["albedo"].shape == (3, r.height, r.width)
    rep = validate(normals_build)
    assert rep.ok, rep.as_dict()
    assert rep.checks["normals"].checked > 0
    assert main(["preview", str(normals_build)]) == 0


@pytest.mark.render
def test_validate_catches_normals_that_face_away(normals_build, tmp_path):
    import shutil

    from front_render.core.exrio import read_vectors, write_vectors

    ds = tmp_path / "ds"
    shutil.copytree(normals_build, ds, ignore=shutil.ignore_patterns("raw", "shards"))
    p = next((ds / "normals" / "test").glob("*.exr"))
    write_vectors(p, -read_vectors(p))
    rep = validate(ds)
    assert rep.checks["normals"].failures


@pytest.mark.render
def test_the_default_build_has_no_normals_or_albedo(built_dataset):
    im = json.loads((built_dataset.root / "annotations" / "instances_test.json").read_text())["images"][0]
    assert "normal_file" not in im and "albedo_file" not in im
    assert not (built_dataset.root / "normals").exists() and not (built_dataset.root / "albedo").exists()
