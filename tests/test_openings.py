"""The opening rule (docs/openings.md) on pieces built like real 3D-FRONT ones: pure, no Blender."""

from pathlib import Path

import numpy as np

from front_render.core import categories, openings
from front_render.core.scene import StuffMesh
from front_render.load.front3d import load_house

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "front3d" / "sample_house_v2.json"  # the real house


def _boxmesh(uid, mtype, lo, hi, yaw_deg=0.0):
    """An axis-aligned box's 12 triangles, turned by `yaw_deg` about the vertical through the origin."""
    lo, hi = np.array(lo, float), np.array(hi, float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    a = np.radians(yaw_deg)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return StuffMesh(uid, mtype, 0, "R-1", corners @ R.T, faces, None)


def _window(yaw=0.0, x0=1.0):
    """A window in a wall z in [-0.24, 0]: sill and frame (Window), the reveal grown by 5 cm (Pocket)."""
    return [_boxmesh("w", "Window", (x0, 0.9, -0.2), (x0 + 1.2, 0.95, 0.03), yaw),
            _boxmesh("p", "Pocket", (x0 - 0.05, 0.9, -0.24), (x0 + 1.25, 2.15, 0.0), yaw),
            StuffMesh("f", "Floor", 36, "R-1", np.array([[-5, 0, -5], [5, 0, -5], [5, 0, 5.0]]), np.array([[0, 1, 2]]),
                      None)]


def test_the_real_fixture_has_two_windows_and_a_door():
    scene = load_house(FIXTURE, FIXTURE.parent)
    kinds = sorted(categories.BY_ID[op.category_id].name for op in scene.openings)
    assert kinds == ["door", "window", "window"]
    for op in scene.openings:  # the box is the pieces' extent, the wall's thickness across
        assert 0.05 < op.hi[2] - op.lo[2] < 0.5 and op.hi[0] - op.lo[0] > 0.5


def test_pieces_of_a_window_group_and_its_box_follows_a_turned_wall():
    for yaw in (0.0, 30.0):
        (op,) = openings.find(_window(yaw))
        assert op.category_id == categories.WINDOW and sorted(op.uids) == ["p", "w"]
        assert abs((op.hi[0] - op.lo[0]) - 1.3) < 1e-6  # along the wall, whatever its direction
        assert abs((op.hi[2] - op.lo[2]) - 0.27) < 1e-6  # through it: wall + the sill's 3 cm
        a = np.radians(yaw)
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        cam = R @ np.array([1.6, 1.5, 3.0])
        centre, beside = R @ np.array([1.6, 1.5, -0.1]), R @ np.array([3.5, 1.5, 0.0])
        dirs = np.array([centre - cam, beside - cam])
        t_wall = np.array([np.inf, 1.0])  # the sky through the window; the wall beside it, at the wall plane
        through = openings.seen_through_windows([op], cam, dirs, t_wall)
        assert through.tolist() == [True, False]


def test_a_hole_is_no_surface_and_a_lining_takes_its_place():
    hole = _boxmesh("h", "Hole", (2.0, 0.0, -0.24), (2.9, 2.1, 0.0))
    flat = StuffMesh("h2", "Hole", 0, "R-1", np.array([[2, 0, -0.24], [2.9, 0, -0.24], [2.9, 0, 0]]),
                     np.array([[0, 1, 2]]), None)
    stuff, found = openings.resolve([hole, flat])
    assert [m.uid for m in stuff] == ["h2", "h#lining"]  # the box goes, the floor patch stays
    (op,) = found
    assert op.category_id == categories.DOOR  # no Door piece, but it starts at the floor
    lining = stuff[1].vertices[stuff[1].faces]
    assert len(lining) == 6  # two sides and the head: nothing across the opening
    normals = np.cross(lining[:, 1] - lining[:, 0], lining[:, 2] - lining[:, 0])
    centre = np.array([2.45, 1.05, -0.12])
    assert np.all(np.einsum("tc,tc->t", normals, centre - lining.mean(1)) > 0)  # they face into the opening
    assert openings.label(stuff[1], found, "extended", 0) == categories.DOOR
    assert openings.label(stuff[1], found, "seed", 0) == categories.VOID
    high = _boxmesh("h3", "Hole", (2.0, 0.8, -0.24), (2.9, 2.1, 0.0))
    assert openings.find([high])[0].category_id == categories.WINDOW  # high up: a window without a Window


def test_a_lined_opening_gets_no_second_lining_and_bay_pieces_are_one_window():
    stuff, found = openings.resolve(_window() + [_boxmesh("h", "Hole", (1.0, 0.9, -0.24), (2.2, 2.1, 0.0))])
    assert "h" not in [m.uid for m in stuff] and not any(m.uid.endswith("#lining") for m in stuff)
    bay = [_boxmesh(f"b{k}", "BayWindow", (k * 0.5, 0.5, -0.6), (k * 0.5 + 0.45, 0.55, 0.0)) for k in range(4)]
    (op,) = openings.find(bay)
    assert op.category_id == categories.WINDOW and len(op.uids) == 4
    cam = np.array([[0.5, 0.52, -0.3]])  # standing in the bay: no entry, so nothing is relabelled
    assert not openings.seen_through_windows([op], cam[0], np.array([[0, 0, 1.0]]), np.array([np.inf]))[0]


def test_a_portal_fills_the_window_from_outside_and_shines_into_the_room():
    """The room is on the +z side of a wall at z in [-0.24, 0]; the portal sits on the outer face and its
    -Z (where an area light shines) points into the room, whichever way the wall is turned."""
    for yaw in (0.0, 30.0, 150.0):
        a = np.radians(yaw)
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        stuff = _window(yaw)
        stuff[2] = StuffMesh("f", "Floor", 36, "R-1", np.array([[-5, 0, 0.0], [5, 0, 0], [0, 0, 6]]) @ R.T,
                             np.array([[0, 1, 2]]), None)
        (op,) = openings.find(stuff)
        side = openings.room_side(op, [stuff[2].vertices[stuff[2].faces]])
        m, size = openings.portal(op, side)
        assert side != 0 and np.isclose(np.linalg.det(m[:3, :3]), 1.0)
        np.testing.assert_allclose(size, [1.3, 1.25], atol=1e-6)
        into_room = R @ np.array([0, 0, 1.0])
        np.testing.assert_allclose(-m[:3, 2], into_room, atol=1e-9)
        np.testing.assert_allclose(m[:3, 3], R @ np.array([1.6, 1.525, -0.24]), atol=1e-6)  # outer face centre
    lone = openings.find(_window()[:2])[0]
    assert openings.room_side(lone, []) == 0  # no room on either side: no portal
