"""Frames, K and placement against the independent vectors in fixtures/conventions.json."""

import numpy as np

from front_render.core.conventions import (
    FRONT_TO_BLENDER,
    blender_camera_matrix,
    camera_to_world,
    object_to_world,
    project,
    transform_points,
)
from front_render.load.cameras import parse_camera


def test_official_camera_K_and_pose(conventions):
    c = conventions["camera"]
    view = parse_camera("conventions.json", c["entry"], c["camera"], 0)
    K = view.K(c["width"], c["height"])
    np.testing.assert_allclose(K, c["K"], atol=1e-6)
    np.testing.assert_allclose(view.world_to_camera, c["world_to_camera"], atol=1e-6)
    pc = transform_points(view.world_to_camera, np.array([c["point_world"]]))
    np.testing.assert_allclose(pc[0], c["point_camera"], atol=1e-6)
    np.testing.assert_allclose(project(K, pc)[0], c["pixel"], atol=1e-4)


def test_furniture_placement(conventions):
    f = conventions["furniture"]
    ch = f["child"]
    m = object_to_world(ch["pos"], ch["rot"], ch["scale"])
    np.testing.assert_allclose(m, f["object_to_world"], atol=1e-5)
    np.testing.assert_allclose(transform_points(m, np.array([f["vertex_raw"]]))[0], f["vertex_world"], atol=1e-5)


def test_blender_frame_is_a_rotation(conventions):
    b = conventions["blender_frame"]
    np.testing.assert_allclose(transform_points(FRONT_TO_BLENDER, np.array([b["point_world"]]))[0], b["point_blender"])
    assert np.isclose(np.linalg.det(FRONT_TO_BLENDER[:3, :3]), 1.0)  # not a mirror


def test_blender_camera_looks_along_opencv_z(conventions):
    c = conventions["camera"]
    view = parse_camera("c.json", c["entry"], c["camera"], 0)
    m = blender_camera_matrix(view.world_to_camera)
    c2w = camera_to_world(view.world_to_camera)
    # Blender cameras look down their local -Z; that must be the OpenCV +z axis mapped into Blender
    np.testing.assert_allclose(-m[:3, 2], FRONT_TO_BLENDER[:3, :3] @ c2w[:3, 2], atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], FRONT_TO_BLENDER[:3, :3] @ np.array(c["camera"]["pos"]), atol=1e-12)


def test_tone_curve_is_monotonic_with_white_at_one():
    from front_render.core.image_files import TONE_WHITE, linear_to_srgb, tonemap

    x = np.linspace(0, 10, 1001)
    y = tonemap(x)
    assert np.all(np.diff(y) > 0) and y[0] == 0
    assert abs(float(tonemap(np.array(TONE_WHITE))) - 1.0) < 1e-12
    assert abs(float(tonemap(np.array(0.01))) - 0.01) < 2e-4  # linear in the shadows
    assert linear_to_srgb(np.array([0.0, 1.0, 2.0])).tolist() == [0, 255, 255]
