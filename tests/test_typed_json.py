"""typed_json: one walker for the strict worker contract and the lenient output records. The compiled
yes/no check and the walker that says why must agree on every record, good or broken."""

from __future__ import annotations

import copy
import dataclasses
import json
import random
from typing import Literal, get_args

import pytest

from front_render.core import records, typed_json
from front_render.core.raw_contract import ContractError, Job


def _mutations(d: dict, rng: random.Random, n: int):
    """Copies of `d`, each with one field (at any depth) dropped, retyped or added."""
    paths = []

    def walk(v, path):
        if isinstance(v, dict):
            for k, x in v.items():
                paths.append((*path, k))
                walk(x, (*path, k))
        elif isinstance(v, list) and v:
            paths.append((*path, 0))
            walk(v[0], (*path, 0))

    walk(d, ())
    for _ in range(n):
        out = copy.deepcopy(d)
        *parent, last = rng.choice(paths)
        node = out
        for k in parent:
            node = node[k]
        how = rng.choice(["drop", "str", "bool", "none", "list", "extra"])
        if how == "drop" and isinstance(node, dict):
            del node[last]
        elif how == "extra" and isinstance(node, dict):
            node["surprise"] = 1
        else:
            node[last] = {"str": "x", "bool": True, "none": None, "list": [], "drop": 1.5, "extra": {}}[how]
        yield out


@pytest.mark.parametrize("cls, kind", [(records.ThingAnnotation, "instances"), (records.AmodalAnnotation, "amodal"),
                                       (records.ImageEntry, "instances"), (records.PanopticEntry, "panoptic")])
def test_the_compiled_check_and_the_walker_agree_on_good_and_broken_records(fake_built, cls, kind):
    doc = json.loads(fake_built.annotations(kind, "train").read_text())
    good = doc["images"][0] if cls is records.ImageEntry else doc["annotations"][0]
    assert records.problems(cls, good) == []
    assert typed_json.to_json(records.from_json(cls, good)) == good  # the round trip is exact
    rng, broken = random.Random(0), 0
    for strict in (False, True):
        for d in _mutations(good, rng, 150):
            said = typed_json.problems(cls, d, strict=strict)
            assert bool(said) != typed_json._check(cls, strict)(d), (d, said)
            broken += bool(said)
    assert broken > 100  # most mutations break a record: the test did test something


def test_lenient_records_accept_newer_files_and_strict_contracts_do_not(fake_built, tmp_path):
    doc = json.loads(fake_built.annotations("instances", "train").read_text())
    a = dict(doc["annotations"][0], added_by_a_newer_version=1)
    assert records.problems(records.ThingAnnotation, a) == []
    del a["bbox3d"]
    assert records.problems(records.ThingAnnotation, a) == ["bbox3d: missing"]
    a["area"] = "12"
    assert "area: expected int, got str \"12\"" in records.problems(records.ThingAnnotation, a)
    job = json.loads(next(fake_built.raw_root.glob("*/job.json")).read_text())
    job["views"][0]["added"] = 1
    with pytest.raises(ContractError, match=r"job\.views\[0\]\.added: unknown field"):
        Job.from_dict(job)


@dataclasses.dataclass
class Rec:
    mode: Literal["camera", "natural"]


def test_a_literal_field_takes_only_its_values():
    """A lighting mode, status or stage is a Literal: the walker names the allowed values, the compiled check
    agrees, and the render settings' options are exactly the Literal's."""
    from front_render.core.config import LIGHTING, MODES, Lighting, RenderConfig

    for value, ok in (("camera", True), ("natural", True), ("sunny", False), (1, False), (True, False)):
        why = typed_json.problems(Rec, {"mode": value}, strict=True)
        assert (not why) == ok == typed_json._fits(Rec, {"mode": value}, True), (value, why)
        if not ok:
            assert '"camera", "natural"' in why[0], why
    assert set(MODES) == set(LIGHTING) == set(get_args(Lighting))
    choices = next(f for f in dataclasses.fields(RenderConfig) if f.name == "lighting").metadata["choices"]
    assert tuple(choices) == LIGHTING
