"""Real Cycles renders at tiny resolution: geometry, masks and depth checked against known truth."""

import json

import numpy as np
import pytest

from front_render.core import masks, objio
from front_render.core.config import RenderConfig
from front_render.core.exrio import read_passes
from front_render.core.paths import Layout
from front_render.core.raw_contract import InstanceSpec, Job, ViewSpec, from_json
from front_render.post.house_rays import HouseRays
from front_render.render import jobs as jobs_mod
from front_render.render import jobspec
from front_render.render.render import Execution, render_houses

from . import raster, scenes
from .conftest import renders

W, H = 128, 96


def _render(root, out, **kw):
    front, future, cams = scenes.box_house(root)
    cfg = RenderConfig(width=W, height=H, samples=4, **kw)
    res = render_houses(front, future, out, cfg, cameras=cams, execution=Execution(progress=False))
    assert [r.status for r in res] == ["ok"], res
    raw = Layout(out).raw("box-house")
    meta = json.loads(raw.meta.read_text())
    return raw, meta, future


@pytest.fixture(scope="module")
@renders
def box(tmp_path_factory):
    root = tmp_path_factory.mktemp("box")
    return _render(root / "in", root / "out")


def _pass(meta, jid):
    return next(i["pass_index"] for i in meta["instances"] if i["jid"] == jid)


@pytest.mark.render
def test_box_depth_equals_planar_geometry(box):
    raw, meta, _ = box
    b = read_passes(raw.id_pass(0))
    K = meta["views"][0]["K"]
    (u0, u1, v0, v1), z = scenes.front_face_pixels(K, W, H)
    us, vs = np.meshgrid(np.arange(W), np.arange(H))
    inner = (us > u0 + 0.5) & (us < u1 - 0.5) & (vs > v0 + 0.5) & (vs < v1 - 0.5)
    assert inner.sum() > 100
    assert np.all(b["IndexOB"][inner] == _pass(meta, scenes.BOX_JID))
    assert np.max(np.abs(b["Depth"][inner] - z)) < 1e-3


@pytest.mark.render
def test_box_lands_where_K_and_pose_say(box):
    raw, meta, _ = box
    ids = read_passes(raw.id_pass(0))["IndexOB"]
    K = meta["views"][0]["K"]
    (u0, u1, v0, v1), _ = scenes.front_face_pixels(K, W, H)
    x, y, w, h = masks.bbox(ids == _pass(meta, scenes.BOX_JID))
    # pixel centres inside [u0, u1] x [v0, v1] exactly
    assert (x, x + w - 1) == (np.ceil(u0), np.floor(u1))
    assert (y, y + h - 1) == (np.ceil(v0), np.floor(v1))


def _amodal(raw, meta, view=0):
    """pass index -> ray-cast silhouette, as post computes it."""
    rays = HouseRays(Job.load(raw.job), meta["future_root"])
    v = from_json(ViewSpec, meta["views"][view], "view")
    return {i["pass_index"]: rays.amodal_mask(InstanceSpec(**i), v, W, H) for i in meta["instances"]}


@pytest.mark.render
def test_l_sofa_is_not_mirrored(box):
    raw, meta, future = box
    inst = next(i for i in meta["instances"] if i["jid"] == scenes.SOFA_JID)
    full = _amodal(raw, meta)[inst["pass_index"]]
    v, t = objio.read_mesh(future / inst["model"])
    w2c = np.array(meta["views"][0]["world_to_camera"])
    o2c = w2c @ np.array(inst["object_to_world"])
    K = np.array(meta["views"][0]["K"])
    right = raster.silhouette(v, t, o2c, K, W, H)
    mirrored = raster.silhouette(v * [-1, 1, 1], t, o2c, K, W, H)
    iou = lambda a, b: (a & b).sum() / (a | b).sum()  # noqa: E731
    assert iou(full, right) > 0.98
    assert iou(full, mirrored) < 0.9
    # the chaise (model +X) faces the camera, so it reaches lowest in the image, on the sofa's right
    ys, xs = np.nonzero(full)
    bottom = xs[ys >= ys.max() - 2]
    assert bottom.mean() > (xs.min() + xs.max()) / 2


@pytest.mark.render
def test_modal_subset_of_amodal_and_occlusion(box):
    raw, meta, _ = box
    ids = read_passes(raw.id_pass(0))["IndexOB"]
    amodal = _amodal(raw, meta)
    for inst in meta["instances"]:
        modal = ids == inst["pass_index"]
        assert modal.any()
        # Cycles' id rays are at most 0.005 px off the centres the silhouette rays go through: an edge
        # pixel may differ (post takes the union); anything more would be a real disagreement
        assert (modal & ~amodal[inst["pass_index"]]).sum() <= 2
    sofa = _pass(meta, scenes.SOFA_JID)
    assert (amodal[sofa] & ~(ids == sofa)).sum() > 0  # the cube hides part of the sofa


@pytest.mark.render
def test_layout_depth_and_stuff_ids(box):
    raw, meta, _ = box
    b = read_passes(raw.id_pass(0))
    lay = HouseRays(Job.load(raw.job), meta["future_root"]).layout_depth(from_json(ViewSpec, meta["views"][0], "view"), W, H)
    stuff = b["IndexOB"] >= 30000
    assert stuff.sum() > 0.3 * W * H
    # the same surface through (almost) the same ray: equal to float precision and the 0.005 px jitter
    np.testing.assert_allclose(lay[stuff], b["Depth"][stuff], rtol=1e-3)
    things = (b["IndexOB"] > 0) & ~stuff
    assert np.all(lay[things] >= b["Depth"][things])
    assert np.all(lay[things] > 0)  # behind every thing there is a wall or floor


@pytest.mark.render
def test_window_is_no_surface(box, tmp_path):
    from front_render.post.convert import _depth

    raw, meta, _ = box
    b = read_passes(raw.id_pass(0))
    px = scenes.window_pixels(meta["views"][0]["K"])
    assert len(px) >= 4
    d = _depth(b["Depth"], meta["views"][0]["far"])
    for u, v in px:
        assert b["IndexOB"][v, u] == 0 and d[v, u] == 0.0


@pytest.mark.render
def test_same_seed_same_ids_and_depth(box, tmp_path):
    raw, meta, _ = box
    raw2, meta2, _ = _render(tmp_path / "in", tmp_path / "out")
    a, b = read_passes(raw.id_pass(0)), read_passes(raw2.id_pass(0))
    np.testing.assert_array_equal(a["IndexOB"], b["IndexOB"])
    np.testing.assert_array_equal(a["Depth"], b["Depth"])
    assert meta["views"] == meta2["views"]


@pytest.mark.render
def test_failures_are_isolated_and_rerun_resumes(tmp_path, caplog):
    front, future, cams = scenes.box_house(tmp_path / "in")
    (front / "broken-house.json").write_text('{"uid": "broken-house", "furniture": [')
    out = tmp_path / "out"
    cfg = RenderConfig(width=32, height=24, samples=1)
    res = {r.house: r for r in render_houses(front, future, out, cfg, cameras=cams, execution=Execution(progress=False))}
    assert res["box-house"].status == "ok" and res["broken-house"].status == "failed"
    fails = [json.loads(line) for line in (out / "failures.jsonl").read_text().splitlines()]
    assert [f["house"] for f in fails] == ["broken-house"] and "malformed JSON" in fails[0]["reason"]
    done = Layout(out).raw("box-house").done.stat().st_mtime_ns
    res = {r.house: r for r in render_houses(front, future, out, cfg, cameras=cams, execution=Execution(progress=False))}
    assert res["box-house"].status == "skipped"
    # a failure of an earlier run stays a failure (never a silent skip) until it is retried
    assert res["broken-house"].status == "failed" and res["broken-house"].stage == "earlier"
    assert "--retry-failed" in res["broken-house"].reason
    assert Layout(out).raw("box-house").done.stat().st_mtime_ns == done


@pytest.mark.render
def test_timeout_kills_the_worker(tmp_path):
    front, future, cams = scenes.box_house(tmp_path / "in")
    out = tmp_path / "out"
    cfg = RenderConfig(width=32, height=24, samples=1, timeout_s=0.3)
    (r,) = render_houses(front, future, out, cfg, cameras=cams, execution=Execution(progress=False))
    assert r.status == "failed" and "timeout" in r.reason
    assert not Layout(out).raw("box-house").done.exists()


@pytest.mark.render
def test_gpu_request_falls_back_to_cpu_with_a_warning(box, tmp_path):
    raw, meta, _ = box
    raw2, meta2, _ = _render(tmp_path / "in", tmp_path / "out", device="gpu")
    if any("rendering on the CPU" in w for w in meta2["warnings"]):  # no GPU here: same pixels as the CPU run
        a, b = read_passes(raw.id_pass(0)), read_passes(raw2.id_pass(0))
        np.testing.assert_array_equal(a["IndexOB"], b["IndexOB"])
        np.testing.assert_array_equal(a["Depth"], b["Depth"])
    else:
        assert "device" in raw2.log.read_text()


@pytest.mark.render
def test_one_served_process_renders_house_after_house_as_fresh_ones_would(sample_data, tmp_path, monkeypatch):
    import re

    from front_render.render import executors, workers

    cfg = RenderConfig(width=32, height=24, samples=1)
    args = (sample_data / "3D-FRONT", sample_data / "3D-FUTURE-model")
    served = render_houses(*args, tmp_path / "served", cfg, cameras=sample_data / "camera_data.json", execution=Execution(progress=False))
    monkeypatch.setattr(executors, "SERVE_HOUSES", 0)  # a new process for every house
    fresh = render_houses(*args, tmp_path / "fresh", cfg, cameras=sample_data / "camera_data.json", execution=Execution(progress=False))
    assert [r.status for r in served] == [r.status for r in fresh] == ["ok"] * 3
    pids = {}
    for name in ("served", "fresh"):
        ds = Layout(tmp_path / name)
        pids[name] = {re.search(r"by process (\d+)", ds.raw(r.house).log.read_text()).group(1) for r in served}
    assert len(pids["served"]) == 1 and len(pids["fresh"]) == 3
    for r in served:  # nothing of one house leaks into the next: the same pixels as a fresh process
        a, b = Layout(tmp_path / "served").raw(r.house), Layout(tmp_path / "fresh").raw(r.house)
        for k in range(r.views):
            for pa, pb in ((a.beauty(k), b.beauty(k)), (a.id_pass(k), b.id_pass(k))):
                x, y = read_passes(pa), read_passes(pb)
                assert x.keys() == y.keys() and all(np.array_equal(x[n], y[n]) for n in x)
    assert workers.SERVE_HOUSES > 1


@pytest.mark.render
def test_a_house_the_served_process_cannot_run_fails_alone(sample_data, tmp_path, monkeypatch):
    real = jobspec.build_job

    def foreign(*a, **kw):  # a job written by another front-render version
        job = real(*a, **kw)
        job.format = 99
        return job

    monkeypatch.setattr(jobs_mod, "build_job", foreign)
    cfg = RenderConfig(width=32, height=24, samples=1)
    res = render_houses(sample_data / "3D-FRONT", sample_data / "3D-FUTURE-model", tmp_path / "out", cfg,
                        cameras=sample_data / "camera_data.json", execution=Execution(progress=False))
    assert [r.status for r in res] == ["failed"] * 3  # every job refused, each one named, no hang
    assert all("see its log" in r.reason for r in res)
    assert all("ContractError" in Layout(tmp_path / "out").raw(r.house).log.read_text() for r in res)


@pytest.mark.render
def test_baseboards_are_wall_in_the_labels_and_in_layout_depth(tmp_path):
    from PIL import Image

    from front_render.cli import main
    from front_render.core.exrio import read_depth

    front, future, cams = scenes.box_house(tmp_path / "in")
    house = json.loads((front / "box-house.json").read_text())
    z = -2.99  # 1 cm in front of the back wall, 12 cm tall, right of the cube
    house["mesh"].append(scenes._mesh("bb/0", "Baseboard", [[(1.2, 0, z), (2.8, 0, z), (2.8, 0.12, z), (1.2, 0.12, z)]]))
    house["scene"]["room"][0]["children"].append({"ref": "bb/0", "instanceid": "mesh/bb", "pos": [0, 0, 0],
                                                   "rot": [0, 0, 0, 1], "scale": [1, 1, 1]})
    (front / "box-house.json").write_text(json.dumps(house))
    out = tmp_path / "out"
    assert main(["build", "--front", str(front), "--future", str(future), "--cameras", str(cams), "--out", str(out),
                 "--resolution", "160x120", "--samples", "1", "--test-houses", "1"]) == 0
    ds = Layout(out)
    (im,) = ds.load("instances", "test")["images"]
    K, w2c = np.array(im["K"]), np.array(im["world_to_camera"])
    stem = im["file_name"][:-4]
    stuff = np.asarray(Image.open(ds.path("panoptic_stuff", "test", stem)))
    depth, layout = read_depth(ds.path("depth", "test", stem)), read_depth(ds.path("layout_depth", "test", stem))
    for x in (1.5, 2.0, 2.5):
        c = w2c @ [x, 0.06, z, 1.0]
        u, v = (K @ c[:3])[:2] / c[2]
        px = int(round(v)), int(round(u))
        assert stuff[px] == 1, (x, stuff[px])  # wall, not void (255)
        assert depth[px] == pytest.approx(c[2], abs=0.005)  # the baseboard's own depth, 1 cm before the wall
        assert layout[px] == pytest.approx(depth[px], abs=1e-3)  # and layout depth sees it as wall
