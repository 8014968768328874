"""Per-model occupancy (the holistic family's inside / outside samples): counts and distributions as
InstPIFu's data_preparation/sample_points.py makes them, labels checked by the generalized winding number
of the watertight surface and against the raw model, made once per model content."""

from __future__ import annotations

import os
import random
from pathlib import Path

import numpy as np
import pytest
import trimesh

from front_render.core.objio import read_mesh
from front_render.export.occupancy import (
    MIN_INSIDE,
    SURFACE_SAMPLES,
    UNIFORM_SAMPLES,
    NotWatertight,
    Solid,
    sample,
    winding_number,
    write_occupancy,
)


def _write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    return path


def _read_points(path: Path) -> np.ndarray:
    """As their read_obj_point reads a points file: `v x y z` per line."""
    return np.array([[float(x) for x in line.rstrip("\n").lstrip("v ").split(" ")] for line in path.open()])


def test_a_box_is_sampled_with_their_counts_and_labelled_by_its_solid():
    box = trimesh.creation.box([1.0, 0.8, 0.8])
    box.apply_translation([0, 0.4, 0])  # a 3D-FUTURE model stands on y = 0
    s = Solid.of_mesh(np.asarray(box.vertices), np.asarray(box.faces), voxels=48)
    r = sample(s)
    assert len(r.inside) + len(r.outside) == SURFACE_SAMPLES + UNIFORM_SAMPLES
    assert r.near_inside + r.near_outside == SURFACE_SAMPLES
    lo, hi = np.array([-0.5, 0.0, -0.4]), np.array([0.5, 0.8, 0.4])
    tol = s.pitch  # the solid is the box to within a cell
    assert np.all((r.inside >= lo - tol) & (r.inside <= hi + tol))
    assert not np.all((r.outside > lo + tol) & (r.outside < hi - tol), axis=1).any()
    uniform = np.concatenate([r.inside[r.near_inside:], r.outside[r.near_outside:]])
    assert len(uniform) == UNIFORM_SAMPLES
    assert np.all(uniform >= lo * 1.1 - 1e-9) and np.all(uniform <= hi * 1.1 + 1e-9)
    assert uniform[:, 1].min() >= 0.0  # their bounds x 1.1: the floor gets no margin
    near = np.concatenate([r.inside[:r.near_inside], r.outside[:r.near_outside]])
    assert 0.8 * 0.05 < np.abs(near[:, 0]).max() - 0.5 < 0.05 * 6  # N(0, 5 cm) off the surface


@pytest.fixture(scope="module")
def sample_models(sample_data) -> list[Path]:
    paths = sorted((sample_data / "3D-FUTURE-model").glob("*/raw_model.obj"))
    return random.Random(0).sample(paths, 6)


def test_labels_agree_with_the_winding_number_of_the_watertight_surface_and_the_raw_model(sample_models):
    """Every sampled label equals the winding number of the watertight surface; against the raw model
    (open, not watertight: the sample houses' models are real-style), disagreements lie only within 1.5
    cells of its surface, the resolution of the watertight version."""
    rng = np.random.default_rng(0)
    agree_raw, checked = 0, 0
    for path in sample_models:
        v, f = read_mesh(path)
        s = Solid.of_mesh(v, f, voxels=32)
        r = sample(s)
        pts = np.concatenate([r.inside[rng.choice(len(r.inside), 150, replace=False)],
                              r.outside[rng.choice(len(r.outside), 150, replace=False)]])
        label = np.r_[np.ones(150, bool), np.zeros(150, bool)]
        sv, sf = s.surface()
        w = winding_number(pts, sv, sf)
        assert np.all(np.abs(w - label) < 1e-6), path  # closed: exactly 1 inside, 0 outside
        assert trimesh.Trimesh(sv, sf, process=False).is_watertight
        raw = winding_number(pts, v, f) > 0.5
        _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(v, f, process=False), pts)
        assert not np.any((raw != label) & (dist > 1.5 * s.pitch)), path
        agree_raw += int((raw == label).sum())
        checked += len(pts)
    assert agree_raw / checked > 0.7  # 79 % at 32 cells; 92 % at the default 128 (the band is thinner)


def test_occupancy_is_made_once_per_model_content(sample_models, tmp_path):
    raw = tmp_path / "model" / "raw_model.obj"
    raw.parent.mkdir()
    raw.write_bytes(sample_models[0].read_bytes())
    out = tmp_path / "occ"
    rec = write_occupancy(raw, out, voxels=32)
    inside, outside = _read_points(out / "inside_points.obj"), _read_points(out / "outside_points.obj")
    assert len(inside) == rec["inside"] >= MIN_INSIDE and len(outside) == rec["outside"] >= MIN_INSIDE
    assert trimesh.load(out / "watertight.obj", process=False).is_watertight
    stamp = (out / "inside_points.obj").stat().st_mtime_ns
    os.utime(raw)  # touched, not changed: kept
    assert write_occupancy(raw, out, voxels=32) == rec and (out / "inside_points.obj").stat().st_mtime_ns == stamp
    v, f = read_mesh(raw)
    _write_obj(raw, v * 1.5, f)  # another model under the same path: made again
    assert write_occupancy(raw, out, voxels=32)["source"]["raw"] != rec["source"]["raw"]


def test_a_model_without_a_solid_is_refused_not_sampled(tmp_path):
    flat = _write_obj(tmp_path / "a" / "raw_model.obj", np.zeros((3, 3)), np.array([[0, 1, 2]]))
    with pytest.raises(NotWatertight, match="no extent"):
        write_occupancy(flat, tmp_path / "occ_a")
    faceless = tmp_path / "b" / "raw_model.obj"
    faceless.parent.mkdir()
    faceless.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises((NotWatertight, ValueError)):
        write_occupancy(faceless, tmp_path / "occ_b")
    assert not (tmp_path / "occ_a").exists() and not (tmp_path / "occ_b").exists()
