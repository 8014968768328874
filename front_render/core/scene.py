"""The typed scene model every stage consumes. Everything is in the 3D-FRONT world frame."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .raw_contract import OpeningSpec


@dataclass
class StuffMesh:
    """One layout mesh (wall, floor, ceiling, door, window...). category_id 0 = void."""

    uid: str
    mesh_type: str
    category_id: int
    room: str | None
    vertices: np.ndarray  # (N, 3) float64, world
    faces: np.ndarray  # (T, 3) int64
    uvs: np.ndarray | None  # (N, 2) or None when the JSON has nulls or none
    color: tuple[float, float, float] = (0.8, 0.8, 0.8)


@dataclass
class Instance:
    """A placed 3D-FUTURE model. Things have category 1..34; category 0 is rendered but void."""

    instance_key: str
    jid: str
    category_id: int
    room: str
    object_to_world: np.ndarray  # 4x4 = T(pos) R(q) S(scale)
    model_dir: Path
    lamp: str | None = None  # categories.LAMP_POWER key: emits under natural lighting

    @property
    def raw_model(self) -> Path:
        return self.model_dir / "raw_model.obj"

    @property
    def texture(self) -> Path:
        return self.model_dir / "texture.png"


@dataclass
class Room:
    instance_id: str
    room_type: str
    n_children: int


@dataclass
class Warnings:
    """Counted warnings: the loader skips what it cannot use and says how often."""

    counts: Counter = field(default_factory=Counter)
    examples: dict[str, list[str]] = field(default_factory=dict)

    def add(self, code: str, message: str) -> None:
        self.counts[code] += 1
        ex = self.examples.setdefault(code, [])
        if len(ex) < 5:
            ex.append(message)

    def as_dict(self) -> dict:
        return {code: {"count": n, "examples": self.examples.get(code, [])} for code, n in sorted(self.counts.items())}


@dataclass
class Scene:
    uid: str
    source: Path
    rooms: list[Room]
    stuff: list[StuffMesh]
    things: list[Instance]
    void: list[Instance]
    warnings: Warnings
    furniture_refs: int = 0  # room children that reference a valid furniture entry (found or not)
    openings: list[OpeningSpec] = field(default_factory=list)  # openings.resolve: doors and windows

    @property
    def missing_models(self) -> int:
        return self.warnings.counts.get("missing_model", 0)

    @property
    def instances(self) -> list[Instance]:
        return self.things + self.void
