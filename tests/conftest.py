import json
from pathlib import Path

import pytest

from front_render.samplegen import generate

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
