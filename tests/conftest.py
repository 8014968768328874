"""Fixtures shared by the tests, and the rule that keeps `make test-pure` (`-m "not render"`) honest:
a test that uses a fixture marked @renders (one that runs Blender) is a render test whether or not it
says so, and in the pure tier any attempt to start Blender fails the test that made it."""

import json
from pathlib import Path

import pytest

from front_render.render import workers
from front_render.sample.sample_houses import generate

FIXTURES = Path(__file__).resolve().parent / "fixtures"
BLENDER_WORKER = workers.WORKER  # the real one, whatever a fixture swaps in (fake_worker.py)
FAKE_WORKER = Path(__file__).resolve().parent / "fake_worker.py"


def fixture_path(name: str) -> Path:
    """The project's copies of the shared test vectors (tests/fixtures)."""
    return FIXTURES / name


def renders(fn):
    """Marks a fixture that runs Blender: every test using it (directly or through other fixtures) is a
    render test."""
    fn.front_render_renders = True
    return fn


def pytest_collection_modifyitems(config, items):
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        defs = [d for name in getattr(item, "fixturenames", ()) for d in (info.name2fixturedefs.get(name, ())
                                                                          if info else ())]
        if any(getattr(d.func, "front_render_renders", False) for d in defs):
            item.add_marker(pytest.mark.render)


class BlenderStarted(AssertionError):
    """A test outside the render tier tried to start Blender."""


@pytest.fixture(autouse=True)
def _no_blender_outside_the_render_tier(request, monkeypatch):
    if request.node.get_closest_marker("render") is not None:
        return
    real = workers.subprocess.Popen

    def popen(args, *a, **kw):
        if any(str(x) == str(BLENDER_WORKER) for x in (args if isinstance(args, (list, tuple)) else [args])):
            raise BlenderStarted(f"{request.node.nodeid} starts Blender but is not a render test: mark it "
                                 "@pytest.mark.render, or its fixture @renders")
        return real(args, *a, **kw)

    monkeypatch.setattr(workers.subprocess, "Popen", popen)


@pytest.fixture(scope="session")
def conventions():
    return json.loads(fixture_path("conventions.json").read_text())


@pytest.fixture(scope="session")
def sample_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sample")
    generate(root, n_houses=3, seed=0)
    return root


@pytest.fixture(scope="session")
@renders
def built_dataset(sample_data, tmp_path_factory):
    """The sample houses built end to end at tiny resolution: the dataset build CI relies on."""
    from front_render.cli import main
    from front_render.core.paths import Layout

    out = tmp_path_factory.mktemp("ds")
    rc = main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
               "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "96x72",
               "--samples", "2", "--views-per-house", "4"])
    assert rc == 0
    return Layout(out)


@pytest.fixture(scope="session")
@renders
def normals_build(tmp_path_factory) -> Path:
    """The box house built with --normals and --albedo (128x96, 4 spp)."""
    from front_render.cli import main

    from . import scenes

    root = tmp_path_factory.mktemp("normals")
    front, future, cams = scenes.box_house(root / "in")
    out = root / "out"
    assert main(["build", "--front", str(front), "--future", str(future), "--cameras", str(cams), "--out", str(out),
                 "--resolution", "128x96", "--samples", "4", "--normals", "--albedo"]) == 0
    return out


@pytest.fixture(scope="session")
def fake_built(sample_data, tmp_path_factory):
    """The sample houses built end to end by the real render and post stages, with tests/fake_worker.py
    (an Embree ray cast in the worker's raw-file contract) in place of Blender: the pure tier's dataset."""
    from front_render.cli import main
    from front_render.core.paths import Layout

    out = tmp_path_factory.mktemp("fake") / "ds"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workers, "WORKER", FAKE_WORKER)
        rc = main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
                   "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "96x72",
                   "--samples", "1", "--views-per-house", "4", "--normals", "--albedo"])
    assert rc == 0
    return Layout(out)


def reseal(out: Path, *edited: Path) -> None:
    """A test that edits a per-view file on purpose (a seam pixel, a swapped label) records its new digest in
    the dataset's manifest, so that validate judges the edit by the rule under test, not as damage."""
    from front_render.core.raw_contract import file_record

    manifest = Path(out) / "manifest.json"
    doc = json.loads(manifest.read_text())
    for p in edited:
        doc["views"][str(Path(p).relative_to(out))] = file_record(p)
    manifest.write_text(json.dumps(doc, sort_keys=True, separators=(",", ":")))
