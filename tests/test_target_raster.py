"""meshrcnn_targets.covered (where Mesh R-CNN's mesh target covers the ROI grid) against the point-by-point
test it replaced: per triangle, every grid point's barycentric coordinates. Pure numpy: no Mesh R-CNN."""

import numpy as np

from front_render.train.meshrcnn_targets import covered


def _every_point(verts, faces, xs, ys):
    p, out = verts[:, :2], np.zeros(xs.shape, bool)
    for a, b, c in faces:
        t = p[[a, b, c]]
        d = (t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[2, 0] - t[0, 0]) * (t[1, 1] - t[0, 1])
        if abs(d) < 1e-12:
            continue
        w1 = ((xs - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[2, 0] - t[0, 0]) * (ys - t[0, 1])) / d
        w2 = ((t[1, 0] - t[0, 0]) * (ys - t[0, 1]) - (xs - t[0, 0]) * (t[1, 1] - t[0, 1])) / d
        out |= (w1 >= 0) & (w2 >= 0) & (w1 + w2 <= 1)
    return out


def test_covered_equals_the_point_by_point_test_on_any_grid_and_mesh():
    rng = np.random.default_rng(0)
    hits = 0
    for k in range(300):
        verts = rng.uniform(-1.3, 1.3, (30, 3))
        faces = rng.integers(0, 30, (40, 3))  # degenerate (repeated-vertex) faces included
        xa = np.sort(rng.uniform(-1, 1, rng.integers(1, 40)))
        ya = rng.uniform(-1, 1, rng.integers(1, 40))  # unsorted
        xs, ys = np.meshgrid(xa[::-1] if k % 2 else xa, ya)  # and decreasing, as the flipped voxel axis
        got = covered(verts, faces, xs, ys)
        assert np.array_equal(got, _every_point(verts, faces, xs, ys)), k
        hits += int(got.sum())
    assert hits > 1000  # the cases cover points, not only empty grids


def test_a_point_on_a_triangle_edge_or_vertex_counts_as_covered():
    verts = np.array([[0.0, 0.0, 0], [1.0, 0.0, 0], [0.0, 1.0, 0]])
    xs, ys = np.meshgrid(np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.5, 1.0]))
    got = covered(verts, np.array([[0, 1, 2]]), xs, ys)
    assert got.tolist() == [[True, True, True], [True, True, False], [True, False, False]]
