"""A house's shard: what convert made of its raw renders (per-view files written, masks and 3D annotations
with local ids) and what merge reads back to give the dataset its global ids. Typed, and written and read
with the records' machinery (records.to_json / from_json), so convert and merge cannot disagree on a key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import records
from .atomic import write_json
from .jsonio import read_object

VERSION = 6  # 4: window labels seen through openings, camera-mode exposure records; 5: records and
# outputs by kind (outputs.py); 6: every file's size and digest (the version's manifest is made of them)


@dataclass
class Thing:
    """A visible thing of a view: its modal and amodal masks (compressed RLE) and its 3D annotation."""

    pass_index: int  # its panoptic PNG id
    instance_key: str
    category_id: int
    jid: str
    model: str
    segmentation: dict[str, Any]  # modal
    area: int
    bbox: list[float]
    amodal_segmentation: dict[str, Any]
    amodal_area: int
    amodal_bbox: list[float]
    invisible_mask: dict[str, Any]
    occlude_rate: float
    scale: list[float]
    object_to_camera: list[list[float]]
    bbox3d: list[list[float]]
    z_center: float
    depth_extent: float
    boundary: bool


@dataclass
class Stuff:
    """A stuff class's segment of a view (its PNG id is 30000 + class)."""

    id: int
    category_id: int
    area: int
    bbox: list[float]


@dataclass
class View:
    stem: str
    house_uid: str
    view_index: int
    width: int
    height: int
    K: list[list[float]]
    world_to_camera: list[list[float]]
    camera_to_world: list[list[float]]
    near: float
    far: float
    instances: list[Thing]
    stuff: list[Stuff]
    optional: list[str]  # the optional per-view files written (outputs.OPTIONAL)
    lighting: dict[str, Any] | None = None  # the exposure applied and, natural or mixed, the view's sun and sky
    records: dict[str, dict[str, Any]] | None = None  # an optional output's record, by kind (the producer's:
    # segment ids local)
    files: dict[str, dict[str, Any]] = field(default_factory=dict)  # kind -> size and digest of every file
    # written (raw_contract.file_record): a shard is reused only while they are all there, unchanged


@dataclass
class Shard:
    house: str
    split: str
    images: list[View]
    fingerprint: str | None = None  # the render's (DONE): another render makes the shard again
    outputs: dict[str, dict[str, Any] | None] | None = None  # the post outputs asked for (outputs.POST), each
    # with its settings, when any
    version: int = VERSION

    def write(self, path: Path) -> None:
        write_json(path, records.to_json(self))

    @classmethod
    def read(cls, path: Path) -> Shard:
        return records.from_json(cls, read_object(path))
