"""The decisions the Blender worker only executes (seeds, lamp emission, file names), and the rays post casts."""

import numpy as np

from front_render.core.config import RenderConfig
from front_render.core.raycast import mesh_silhouette, pixel_box
from front_render.load.cameras import CameraFile
from front_render.load.front3d import load_house, load_model_info
from front_render.render.jobspec import build_job, view_seed


def test_pixel_box_is_conservative_and_culls():
    K = np.array([[100.0, 0, 49.5], [0, 100, 49.5], [0, 0, 1]])
    cube = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.1, 0.1) for z in (1.9, 2.1)])
    x0, y0, x1, y1 = pixel_box(cube, K, 100, 100, 0.1)
    assert x0 <= 49.5 - 100 * 0.1 / 1.9 and x1 >= 49.5 + 100 * 0.1 / 1.9
    assert pixel_box(cube - [0, 0, 5], K, 100, 100, 0.1) is None  # behind the camera
    x0, _, x1, _ = pixel_box(cube + [10, 0, 0], K, 100, 100, 0.1)
    assert x0 > x1  # off to the side: an empty range
    assert pixel_box(cube - [0, 0, 2], K, 100, 100, 0.1) == (0, 0, 99, 99)  # straddles the near plane


def test_silhouette_rays_go_through_pixel_centres():
    """A square facing the camera covers exactly the pixel centres inside its projection."""
    K = np.array([[50.0, 0, 31.5], [0, 50, 23.5], [0, 0, 1]])
    v = np.array([[-0.51, -0.31, 2.0], [0.51, -0.31, 2.0], [0.51, 0.31, 2.0], [-0.51, 0.31, 2.0]])
    m = mesh_silhouette(v, np.array([[0, 1, 2], [0, 2, 3]]), np.eye(4), K, 64, 48)
    us, vs = np.meshgrid(np.arange(64), np.arange(48))
    want = (np.abs(us - 31.5) < 12.75) & (np.abs(vs - 23.5) < 7.75)  # edges a quarter pixel off the centres
    np.testing.assert_array_equal(m, want)


def test_job_for_a_sample_house(sample_data):
    mi = load_model_info(sample_data / "3D-FUTURE-model" / "model_info.json")
    house = sorted((sample_data / "3D-FRONT").glob("*.json"))[-1]
    scene = load_house(house, sample_data / "3D-FUTURE-model", mi)
    views = CameraFile(sample_data / "camera_data.json").views(scene.uid)
    job = build_job(scene, views, RenderConfig(lighting="natural"), sample_data)
    things = [i for i in job.instances if i.thing]
    assert [i.pass_index for i in things] == list(range(1, len(things) + 1))
    assert len(job.models) == len({i.jid for i in job.instances}) < len(job.instances)  # instancing
    lamps = {i.jid for i in scene.instances if i.lamp}  # pendant and ceiling lamps (things), floor lamps (void)
    assert {i.category_id for i in job.instances if i.jid in lamps} <= {0, 33, 34}
    assert lamps and all((job.models[j].emission > 0) == (j in lamps) for j in job.models)
    assert all(v.lighting is not None and v.lighting.mode == "natural" for v in job.views)
    seed_job = build_job(scene, views, RenderConfig(), sample_data)  # the camera light: nothing glows
    assert not any(m.emission for m in seed_job.models.values()) and all(v.lighting is None for v in seed_job.views)
    assert len({v.seed for v in job.views}) == len(views)
    assert job.views[0].seed == view_seed(0, scene.uid, views[0].index)
    # the raw file names travel in the job: the beauty render and the id pass
    assert all(v.files == [f"beauty_{v.index}.exr", f"ids_{v.index}.exr"] for v in job.views)


def test_job_and_meta_round_trip_and_refuse_another_format(sample_data):
    import json

    import pytest

    from front_render.core.raw_contract import ContractError, Job

    house = sorted((sample_data / "3D-FRONT").glob("*.json"))[0]
    scene = load_house(house, sample_data / "3D-FUTURE-model")
    views = CameraFile(sample_data / "camera_data.json").views(scene.uid)
    job = build_job(scene, views, RenderConfig(), sample_data)
    d = json.loads(json.dumps(job.to_dict()))
    assert Job.from_dict(d) == job
    with pytest.raises(ContractError, match="job format 1"):
        Job.from_dict(d | {"format": 1})
    with pytest.raises(ContractError, match=r"job\.surprise: unknown field"):
        Job.from_dict(d | {"surprise": 1})
    # every field is typed across the boundary: the message names the one that is wrong
    bad_view = dict(d["views"][0], fov_y="sixty")
    with pytest.raises(ContractError, match=r"job\.views\[0\]\.fov_y: expected float, got str"):
        Job.from_dict(d | {"views": [bad_view]})
    with pytest.raises(ContractError, match=r"job\.config\.samples: expected int, got str"):
        Job.from_dict(d | {"config": dict(d["config"], samples="lots")})
    no_bounces = {k: v for k, v in d["config"].items() if k != "max_bounces"}
    with pytest.raises(ContractError, match=r"job\.config\.max_bounces: missing"):
        Job.from_dict(d | {"config": no_bounces})
    with pytest.raises(ContractError, match=r"job\.files: missing"):
        Job.from_dict({k: v for k, v in d.items() if k != "files"})
    with pytest.raises(ContractError, match=r"job\.config: --max-bounces: must be >= 0"):
        Job.from_dict(d | {"config": dict(d["config"], max_bounces=-1)})
    with pytest.raises(ContractError, match=r"job\.stuff\[0\]\.faces\[0\]: expected int, got bool"):
        Job.from_dict(d | {"stuff": [dict(d["stuff"][0], faces=[True, 1, 2])] + d["stuff"][1:]})
