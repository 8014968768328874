import json
from pathlib import Path

import pytest

from front_render.sample_houses import generate

SHARED = Path(__file__).resolve().parents[2] / "shared"
FIXTURES = Path(__file__).resolve().parent / "fixtures"


def fixture_path(name: str) -> Path:
    """The shared fixtures live beside the checkout; a copy is kept in tests/fixtures for clean clones."""
    for base in (FIXTURES, SHARED / "fixtures"):
        if (base / name).exists():
            return base / name
    raise FileNotFoundError(name)


@pytest.fixture(scope="session")
def conventions():
    return json.loads(fixture_path("conventions.json").read_text())


@pytest.fixture(scope="session")
def sample_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sample")
    generate(root, n_houses=3, seed=0)
    return root


@pytest.fixture(scope="session")
def built_dataset(sample_data, tmp_path_factory):
    """The sample houses built end to end at tiny resolution: the dataset build CI relies on."""
    from front_render.cli import main
    from front_render.paths import Dataset

    out = tmp_path_factory.mktemp("ds")
    rc = main(["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
               "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "96x72",
               "--samples", "2", "--views-per-house", "4"])
    assert rc == 0
    return Dataset(out)
