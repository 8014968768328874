"""The contract across the bpy boundary: the job a Blender worker executes and the meta it writes back.

Both are versioned, typed dataclasses (the render config included, as the RenderConfig itself, so a
renamed setting breaks a type check, not a render inside Blender) with a JSON round trip that checks
every field's type and presence and names the one that is wrong. The worker refuses a job of another
version and post a meta of another version, so a half-upgraded install fails loudly instead of
misreading. Every raw file name the worker writes is carried in the job (docs/raw_contract.md), taken
from paths.RawHouse: one place names them.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import typed_json
from .config import RenderConfig
from .errors import FrontRenderError, InputError
from .jsonio import read_object

FORMAT = 7  # bump when a field changes meaning; part of every settings fingerprint
DONE_FORMAT = 2  # 2: a size and a content checksum per file, and the house's inputs
PROGRESS_MARKER = "front-render: view done"  # one line per finished view in the worker's log


class ContractError(FrontRenderError, ValueError):
    """A job or meta file of another format version, or not one at all."""


@dataclass
class StuffSpec:
    uid: str
    type: str
    category_id: int
    pass_index: int
    color: list[float]
    vertices: list[float]  # flat x, y, z in the Blender frame
    faces: list[int]  # flat triangles
    texture: str | None = None
    loop_uvs: list[float] | None = None  # flat u, v per face corner


@dataclass
class OpeningSpec:
    """A door or window (openings.py): its pieces and its box in the frame (along the wall, up, through
    it), in the 3D-FRONT world frame; post labels what is seen through a window's box."""

    category_id: int
    uids: list[str]
    origin: list[float]
    axes: list[list[float]]  # rows: along, up, through; world -> box frame
    lo: list[float]
    hi: list[float]


@dataclass
class PortalSpec:
    """A Cycles light portal filling a window (natural and mixed light): it guides the sky's light in."""

    matrix_world: list[list[float]]  # Blender frame; the area light's -Z points into the room
    size: list[float]  # x (along the wall), y (up), metres


@dataclass
class ModelSpec:
    obj: str  # the OBJ Blender imports (a copy without mtllib when the original has one)
    texture: str  # "" = plain colour (absent or refused in the parent, with a warning)
    emission: float = 0.0  # W/m² (a lamp under natural lighting), in emission_color
    emission_color: list[float] | None = None


@dataclass
class InstanceSpec:
    pass_index: int  # 1..N for things, 0 for void objects
    instance_key: str
    jid: str
    category_id: int
    thing: bool
    object_to_world: list[list[float]]
    matrix_world: list[list[float]]  # Blender frame
    model: str  # <jid>/raw_model.obj, relative to the 3D-FUTURE root
    obj_path: str  # the original raw_model.obj, for post's 3D annotation


@dataclass
class ViewSpec:
    index: int
    fov_y: float
    near: float
    far: float
    K: list[list[float]]
    world_to_camera: list[list[float]]
    camera_matrix_world: list[list[float]]
    seed: int
    files: list[str]  # beauty (RGB), id pass (depth + object index at the pixel centres): names in the folder
    lighting: ViewLighting | None = None  # natural and mixed lighting; None: the camera light


@dataclass
class ViewLighting:
    """One view's daylight (lighting.view_lighting): what the worker sets and the image entry records."""

    mode: str  # natural | mixed
    sun_elevation_deg: float
    sun_azimuth_deg: float
    turbidity: float
    sun_direction_world: list[float]  # towards the sun, 3D-FRONT world frame
    sun_direction_blender: list[float]
    sun_strength: float
    sky_strength: float
    fill_energy: float  # the camera fill of `mixed`; 0 in `natural`


@dataclass
class RawFiles:
    """The house-level file names the worker writes (from paths.RawHouse)."""

    meta: str
    done: str  # RENDERED: the worker's last file; the run holding the lock certifies it as DONE
    job: str  # post reads the stuff triangles from it: the ones Blender rendered


@dataclass
class Job:
    house: str
    out_dir: str
    config: RenderConfig
    stuff: list[StuffSpec]
    models: dict[str, ModelSpec]
    instances: list[InstanceSpec]
    views: list[ViewSpec]
    files: RawFiles
    openings: list[OpeningSpec] = field(default_factory=list)
    portals: list[PortalSpec] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    gt_filter_width: float = 0.01  # px: the id pass puts its rays through the pixel centres
    settings_fingerprint: str = ""
    fingerprint: str = ""
    future_root: str = ""
    loader_warnings: dict[str, Any] = field(default_factory=dict)
    inputs: dict[str, Any] = field(default_factory=dict)  # house_inputs by content (house, models, views)
    format: int = FORMAT

    @classmethod
    def from_dict(cls, d: dict) -> Job:
        _check_format(d, "job")
        return from_json(cls, d, "job")

    @classmethod
    def load(cls, path: Path) -> Job:
        return cls.from_dict(_read(path))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Timing:
    """Worker seconds of one house, by stage (report.STAGES)."""

    build: float = 0.0
    beauty: float = 0.0
    id_pass: float = 0.0


@dataclass
class RenderedHouse:
    """What the worker rendered: written last but one (before DONE)."""

    house: str
    config: RenderConfig
    blender: str
    future_root: str
    views: list[ViewSpec]
    instances: list[InstanceSpec]  # those Blender could import; post annotates these
    timing_s: Timing
    warnings: list[str]
    loader_warnings: dict[str, Any] = field(default_factory=dict)  # the loader's counted ones, for the report
    format: int = FORMAT

    @classmethod
    def from_dict(cls, d: dict) -> RenderedHouse:
        _check_format(d, "meta")
        return from_json(cls, d, "meta")

    @classmethod
    def load(cls, path: Path) -> RenderedHouse:
        return cls.from_dict(_read(path))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _hasher():
    """The one content hash of front-render (DONE checksums, input digests): blake2b reads ~1 GB/s."""
    return hashlib.blake2b(digest_size=16)


def bytes_digest(data: bytes) -> str:
    h = _hasher()
    h.update(data)
    return h.hexdigest()


def file_record(path: Path) -> dict:
    """Size and content checksum of one file, as DONE lists it (a view's 3 MB cost 3 ms against seconds
    of rendering)."""
    h = _hasher()
    size = 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
            size += len(block)
    return {"size": size, "blake2b": h.hexdigest()}


def done_record(job: Job, files: dict[str, dict]) -> dict:
    """DONE's content: every file of the house with its size and checksum (file_record), the job's
    fingerprints and inputs, so resume and post can prove the house complete, intact and made with the
    current settings, and name what changed when it was not."""
    return {"format": DONE_FORMAT, "fingerprint": job.fingerprint, "settings_fingerprint": job.settings_fingerprint,
            "inputs": job.inputs, "files": files}


def _read(path: Path) -> dict:
    try:
        return read_object(path)
    except InputError as e:
        raise ContractError(str(e)) from None


def from_json(cls, d, where: str):
    """`cls` built from parsed JSON by typed_json.py's strict rules: every field present and checked against
    its type hint all the way down; ContractError names the first field that is missing, unknown or
    mistyped."""
    if bad := typed_json.problems(cls, d, where, strict=True):
        raise ContractError(f"{bad[0]} (format {FORMAT})")
    try:
        return typed_json.build(cls, d, where)
    except typed_json.RecordError as e:  # RenderConfig's own bounds
        raise ContractError(str(e)) from None


def _check_format(d: dict, what: str) -> None:
    if d.get("format") != FORMAT:
        raise ContractError(f"{what} format {d.get('format')!r} != {FORMAT}: written by another front-render "
                            "version; render the house again")
