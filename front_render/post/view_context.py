"""What a per-view output's producer gets (ViewContext) and what it is (Producer, GlobalIds): the base a post
plug-in imports, never convert."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..core import shard
from ..core.paths import Layout
from ..core.raw_contract import Job, RenderedHouse, ViewSpec
from .house_rays import HouseRays


@dataclass
class ViewContext:
    """What an optional output's producer (producers.PRODUCERS) gets for one view: the shard's image entry (`image`:
    `stem`, `instances` in annotation order with their masks), the view's decoded id pass, the house's
    rays against the triangles Blender rendered, and the output's settings (outputs.ViewOutput.settings)."""

    ds: Layout
    meta: RenderedHouse
    job: Job
    view: ViewSpec
    split: str
    image: shard.View
    rays: HouseRays
    passes: dict[str, np.ndarray[Any, Any]]
    settings: dict[str, Any] | None = None
    _house: dict[str, Any] = field(default_factory=dict, repr=False)  # shared by the house's views

    def path(self, kind: str) -> Path:
        return self.ds.path(kind, self.split, self.image.stem)

    def per_house(self, key: str, make: Callable[[], Any]) -> Any:
        """`make()` once per house (its labelled triangles, say), shared by the house's views."""
        if key not in self._house:
            self._house[key] = make()
        return self._house[key]


class Producer(Protocol):
    """Makes one view's file of an optional output; returns its record for the image entry (a dict, when
    the output has a `record_field`), else None."""

    def __call__(self, ctx: ViewContext) -> dict[str, Any] | None: ...


class GlobalIds(Protocol):
    """Merge's global ids in a record that names things: (record, {pass index: annotation id}, next free
    id) -> (record, next free id)."""

    def __call__(self, record: dict[str, Any], ann_of: dict[int, int], next_id: int) -> tuple[dict[str, Any], int]: ...
