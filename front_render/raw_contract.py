"""The contract across the bpy boundary: the job a Blender worker executes and the meta it writes back.

Both are versioned dataclasses with a JSON round trip; the worker refuses a job of another version and
post refuses a meta of another version, so a half-upgraded install fails loudly instead of
misreading. Every raw file name the worker writes is carried in the job (see docs/raw_contract.md).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

FORMAT = 5  # bump when a field changes meaning; part of every settings fingerprint
DONE_FORMAT = 2  # 2: a size and a content checksum per file, and the house's inputs
PROGRESS_MARKER = "front-render: view done"  # one line per finished view in the worker's log


class ContractError(ValueError):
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
    files: list[str]  # beauty (RGB), ids (depth + object index at the pixel centres): names in the folder
    lighting: dict = field(default_factory=dict)  # lighting.view_lighting: sun, sky, fill; {} = camera light


@dataclass
class Job:
    house: str
    out_dir: str
    config: dict
    stuff: list[StuffSpec]
    models: dict[str, ModelSpec]
    instances: list[InstanceSpec]
    views: list[ViewSpec]
    warnings: list[str] = field(default_factory=list)
    meta_file: str = "meta.json"
    done_file: str = "DONE"
    job_file: str = "job.json"  # post reads the stuff triangles from it: the ones Blender rendered
    gt_filter_width: float = 0.01  # px: the ids pass puts its rays through the pixel centres
    settings_fingerprint: str = ""
    fingerprint: str = ""
    future_root: str = ""
    loader_warnings: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)  # house_inputs by content (house, models, views), for DONE
    bare: bool = False  # benchmark baseline: the beauty render alone, no passes, no files
    format: int = FORMAT

    @classmethod
    def from_dict(cls, d: dict) -> Job:
        _check_format(d, "job")
        with _fields_checked("job"):
            return cls(**d | {"stuff": [StuffSpec(**s) for s in d["stuff"]],
                              "models": {k: ModelSpec(**m) for k, m in d["models"].items()},
                              "instances": [InstanceSpec(**i) for i in d["instances"]],
                              "views": [ViewSpec(**v) for v in d["views"]]})

    @classmethod
    def load(cls, path: Path) -> Job:
        return cls.from_dict(_read(path))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Meta:
    """What the worker rendered: written last but one (before DONE)."""

    house: str
    config: dict
    blender: str
    future_root: str
    views: list[ViewSpec]
    instances: list[InstanceSpec]  # those Blender could import; post annotates these
    timing_s: dict
    warnings: list[str]
    loader_warnings: dict = field(default_factory=dict)  # the loader's counted warnings, for the run report
    format: int = FORMAT

    @classmethod
    def from_dict(cls, d: dict) -> Meta:
        _check_format(d, "meta")
        with _fields_checked("meta"):
            return cls(**d | {"views": [ViewSpec(**v) for v in d["views"]],
                              "instances": [InstanceSpec(**i) for i in d["instances"]]})

    @classmethod
    def load(cls, path: Path) -> Meta:
        return cls.from_dict(_read(path))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def file_record(path: Path) -> dict:
    """Size and content checksum of one raw file, as DONE lists it. blake2b reads ~1 GB/s: a view's
    3 MB cost 3 ms against seconds of rendering."""
    h = hashlib.blake2b(digest_size=16)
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
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ContractError(f"{path}: unreadable ({e})") from None
    if not isinstance(d, dict):
        raise ContractError(f"{path}: not a JSON object")
    return d


@contextmanager
def _fields_checked(what: str):
    try:
        yield
    except (TypeError, KeyError, AttributeError) as e:
        raise ContractError(f"{what}: fields do not match format {FORMAT}: {e}") from None


def _check_format(d: dict, what: str) -> None:
    if d.get("format") != FORMAT:
        raise ContractError(f"{what} format {d.get('format')!r} != {FORMAT}: written by another front-render "
                            "version; render the house again")
