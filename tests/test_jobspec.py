"""The decisions the Blender worker only executes: amodal grouping, boxes, seeds, lamp emission."""

import itertools

import numpy as np

from front_render.cameras import load_camera_file
from front_render.config import RenderConfig
from front_render.front3d import load_house, load_model_info
from front_render.jobspec import amodal_groups, build_job, projected_box, view_seed


def test_amodal_groups_never_overlap_and_cover_everything():
    rng = np.random.default_rng(0)
    boxes = {}
    for i in range(1, 40):
        x, y = rng.uniform(0, 600, 2)
        boxes[i] = [x, y, x + rng.uniform(5, 150), y + rng.uniform(5, 150)]
    groups = amodal_groups(boxes)
    assert sorted(i for g in groups for i in g) == sorted(boxes)
    for g in groups:
        for a, b in itertools.combinations(g, 2):
            A, B = boxes[a], boxes[b]
            assert not (A[0] < B[2] and B[0] < A[2] and A[1] < B[3] and B[1] < A[3])
    assert len(groups) < len(boxes)  # grouping saves passes


def test_projected_box_is_conservative_and_culls():
    K = np.array([[100.0, 0, 49.5], [0, 100, 49.5], [0, 0, 1]])
    w2c = np.eye(4)
    cube = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.1, 0.1) for z in (1.9, 2.1)])
    b = projected_box(cube, w2c, K, 100, 100, 0.1)
    assert b[0] <= 49.5 - 100 * 0.1 / 2.1 and b[2] >= 49.5 + 100 * 0.1 / 1.9
    assert projected_box(cube - [0, 0, 5], w2c, K, 100, 100, 0.1) is None  # behind the camera
    assert projected_box(cube + [10, 0, 0], w2c, K, 100, 100, 0.1) is None  # off to the side
    assert projected_box(cube - [0, 0, 2], w2c, K, 100, 100, 0.1) == [0.0, 0.0, 100.0, 100.0]  # straddles near


def test_job_for_a_sample_house(sample_data):
    mi = load_model_info(sample_data / "3D-FUTURE-model" / "model_info.json")
    house = sorted((sample_data / "3D-FRONT").glob("*.json"))[-1]
    scene = load_house(house, sample_data / "3D-FUTURE-model", mi)
    views = load_camera_file(sample_data / "camera_data.json")[scene.uid]
    job = build_job(scene, views, RenderConfig(emissive_lamps=True), sample_data)
    things = [i for i in job.instances if i.thing]
    assert [i.pass_index for i in things] == list(range(1, len(things) + 1))
    assert len(job.models) == len({i.jid for i in job.instances}) < len(job.instances)  # instancing
    lamps = {i.jid for i in things if i.category_id in (33, 34)}
    assert lamps and all((job.models[j].emission > 0) == (j in lamps) for j in job.models)
    assert len({v.seed for v in job.views}) == len(views)
    assert job.views[0].seed == view_seed(0, scene.uid, views[0].index)
    assert all(v.amodal_groups for v in job.views)
    # the raw file names travel in the job: beauty, layout, one per amodal group
    assert all(len(v.files) == 2 + len(v.amodal_groups) for v in job.views)


def test_job_and_meta_round_trip_and_refuse_another_format(sample_data):
    import json

    import pytest

    from front_render.raw_contract import ContractError, Job

    house = sorted((sample_data / "3D-FRONT").glob("*.json"))[0]
    scene = load_house(house, sample_data / "3D-FUTURE-model")
    views = load_camera_file(sample_data / "camera_data.json")[scene.uid]
    job = build_job(scene, views, RenderConfig(), sample_data)
    d = json.loads(json.dumps(job.to_dict()))
    assert Job.from_dict(d) == job
    with pytest.raises(ContractError, match="job format 1"):
        Job.from_dict(d | {"format": 1})
    with pytest.raises(ContractError, match="fields do not match"):
        Job.from_dict(d | {"surprise": 1})
