"""The output records — image entries, thing annotations, panoptic entries — as one schema.

Post writes them (`to_json`), validate checks them (`problems`), the reader reads them (`from_json`:
typed_json.py's lenient rules, the worker contract's walker)
and docs/output_contract.md's field tables are generated from them (`markdown`; a test keeps the doc in
sync). A field renamed here is renamed for all four, and a type checker finds every use.
JSON keys follow the field order; an optional field that is None is left out.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from . import typed_json
from .conventions import CONVENTIONS
from .errors import InputError

T = TypeVar("T")


def doc(text: str, default: Any = dataclasses.MISSING) -> Any:
    """A field with its documentation (the doc tables are made from it)."""
    if default is dataclasses.MISSING:
        return field(metadata={"doc": text})
    return field(default=default, metadata={"doc": text})


@dataclass
class ImageEntry:
    """One image, identical in the instances, amodal and panoptic files."""

    id: int = doc("image id, from 1, unique over both splits")
    file_name: str = doc("`<stem>.jpg` under `images/<split>/`; `<stem>` = `<house uid>_<view index>`")
    width: int = doc("pixels")
    height: int = doc("pixels")
    house_uid: str = doc("the 3D-FRONT house")
    view_index: int = doc("the view's index in the camera file")
    K: list[list[float]] = doc(f"{CONVENTIONS['K']} (docs/conventions.md)")
    world_to_camera: list[list[float]] = doc("4×4: 3D-FRONT world → OpenCV camera (x right, y down, z forward)")
    camera_to_world: list[list[float]] = doc("its inverse")
    near: float = doc("clip range start, m; depth is 0 outside the clip range")
    far: float = doc("clip range end, m")
    depth_file: str = doc("`depth/<split>/<stem>.exr`, relative to OUT")
    layout_depth_file: str = doc("`layout_depth/<split>/<stem>.exr`")
    normal_file: str | None = doc("with `--normals`: `normals/<split>/<stem>.exr`", None)
    albedo_file: str | None = doc("with `--albedo`: `albedo/<split>/<stem>.png`", None)
    lighting: dict[str, Any] | None = doc("the exposure post applied and, with `--lighting natural|mixed`, the "
                                          "view's sun, sky and fill (see below); absent with `--exposure fixed`",
                                          None)
    volume: dict[str, Any] | None = doc("with `--volume`: the view's frustum grid (see below): `file`, "
                                        "`grid_to_camera`, `voxel_size`, `size`, `truncation`, `depth_range`, "
                                        "`voxels`, `things`", None)
    files: dict[str, str] | None = doc("the post outputs the build asked for (`front_render/core/outputs.py`, the table "
                                       "above): kind → path relative to OUT", None)

    def written(self, kind: str) -> bool:
        """Whether the build wrote this image's file of that kind (outputs.written, on the record)."""
        from . import outputs

        return outputs.written(vars(self), kind)

    def named(self, kind: str) -> object:
        """The path (relative to OUT) the entry gives its file of that kind, or None."""
        from . import outputs

        return outputs.named(vars(self), kind)


@dataclass
class AnnotationBase:
    id: int = doc("annotation id, from 1; the same thing has the same id in instances, amodal and panoptic")
    image_id: int = doc("its image")
    category_id: int = doc("1–34, a thing class (`categories.py`)")
    iscrowd: int = doc("1 for a sliver below `--min-visible-px` / `--min-visible-fraction` (COCO's ignore: "
                       "detectron2 and COCOeval skip it), else 0; always 0 by default")
    segmentation: dict[str, Any] = doc("compressed COCO RLE (str counts): the modal mask in instances, the "
                                       "amodal mask in amodal")
    area: int = doc("pixels of `segmentation`")
    bbox: list[float] = doc("xywh of `segmentation`")


@dataclass
class AmodalExtras:
    visible_mask: dict[str, Any] = doc("amodal only: RLE of the visible part (= the instances mask)")
    invisible_mask: dict[str, Any] = doc("amodal only: RLE of amodal − visible")
    occlude_rate: float = doc("amodal only: invisible / amodal area")


@dataclass
class Geometry3D:
    jid: str = doc("the 3D-FUTURE model id")
    model: str = doc("`<jid>/raw_model.obj`, relative to the 3D-FUTURE root (`dataset_info.json`'s "
                     "`config.future_root`)")
    object_to_camera: list[list[float]] = doc("4×4: raw-model coordinates → OpenCV camera")
    scale: list[float] = doc("the instance's scale per model axis")
    bbox3d: list[list[float]] = doc("8 corners of the model's box, camera frame")
    z_center: float = doc("camera z of the box centre, m")
    depth_extent: float = doc("the model's extent along camera z, m")
    boundary: bool = doc("the model's projection is cut by the image border")
    valid_3d: bool = doc("false for a train annotation whose model also appears in test")


@dataclass
class ThingAnnotation(Geometry3D, AnnotationBase):
    """A thing in `instances_<split>.json`."""


@dataclass
class AmodalAnnotation(Geometry3D, AmodalExtras, AnnotationBase):
    """The same thing in `amodal_<split>.json`."""


@dataclass
class Segment:
    id: int = doc("the PNG id: a thing's pass index, or 30000 + class for stuff")
    category_id: int = doc("its class")
    area: int = doc("pixels")
    bbox: list[float] = doc("xywh")
    iscrowd: int = doc("a thing's as in instances; 0 for stuff")
    instance_id: int | None = doc("things only: the annotation id in instances and amodal", None)


@dataclass
class PanopticEntry:
    image_id: int = doc("its image")
    file_name: str = doc("`<stem>.png` under `panoptic/<split>/`")
    segments_info: list[Segment] = doc("one per thing and stuff class in the PNG")


def is_sliver(area: int, amodal_area: int, min_visible_px: int, min_visible_fraction: float) -> bool:
    """A thing too little of which is visible to learn from (--min-visible-px, --min-visible-fraction):
    marked iscrowd 1 (ignored) and not usable for shape."""
    return area < min_visible_px or area < min_visible_fraction * amodal_area


def usable_for_shape(ann: dict[str, Any]) -> bool:
    """The seed's rule for the 3D losses and metrics: a model of this split (valid_3d), not cut by the
    image border, and not an ignored sliver."""
    return bool(ann["valid_3d"] and not ann["boundary"] and not ann.get("iscrowd", 0))


RECORDS = {"image entries": ImageEntry, "thing annotations (instances)": ThingAnnotation,
           "thing annotations (amodal)": AmodalAnnotation, "panoptic entries": PanopticEntry,
           "panoptic segments": Segment}


def to_json(record: object) -> dict[str, Any]:
    """The record as written: keys in field order, optional Nones left out."""
    return typed_json.to_json(record)


def from_json(cls: type[T], d: dict[str, Any]) -> T:
    """The record of a written dict (unknown keys are ignored: readers accept newer files)."""
    return typed_json.build(cls, d)


def problems(cls: type, d: object) -> list[str]:
    """What makes `d` not a `cls` record: missing fields and fields of the wrong JSON type (in the
    records a list field holds, too)."""
    return typed_json.problems(cls, d)


ANNOTATION_RECORDS = {"instances": ThingAnnotation, "amodal": AmodalAnnotation, "panoptic": PanopticEntry}


def check_document(path: Path, doc: dict[str, Any], kind: str) -> dict[str, Any]:
    """An annotation file (instances | amodal | panoptic) as readers need it: `images`, `annotations` and
    `categories` lists whose records have every field with its JSON type. InputError names the file,
    the record and the field; readers then never meet a KeyError."""
    for key in ("images", "annotations", "categories"):
        if not isinstance(doc.get(key), list):
            raise InputError(path, f"$.{key}", "missing" if key not in doc else f"is {type(doc[key]).__name__}, "
                             "not a list")
    for key, cls in (("images", ImageEntry), ("annotations", ANNOTATION_RECORDS[kind])):
        for i, rec in enumerate(doc[key]):
            if bad := problems(cls, rec):
                raise InputError(path, f"$.{key}[{i}]", bad[0])
    return doc


def _optional(f: dataclasses.Field[Any]) -> bool:
    return f.default is None


def _list_item(tp: Any) -> Any:
    tp = _strip_none(tp)
    return typing.get_args(tp)[0] if typing.get_origin(tp) is list else None


def _strip_none(tp: Any) -> Any:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def _type_name(tp: Any) -> str:
    tp = _strip_none(tp)
    origin = typing.get_origin(tp) or tp
    item = _list_item(tp)
    if origin is list and isinstance(item, type) and dataclasses.is_dataclass(item):
        return f"list of {item.__name__}"
    return {float: "number", int: "int", str: "str", bool: "bool", list: "list", dict: "object"}[origin]


def markdown() -> str:
    """The field tables of docs/output_contract.md."""
    lines = []
    for title, cls in RECORDS.items():
        hints = typing.get_type_hints(cls)
        lines += [f"**{title}** (`records.{cls.__name__}`)", "", "| field | type | meaning |", "|---|---|---|"]
        for f in dataclasses.fields(cls):
            opt = " (optional)" if _optional(f) else ""
            lines.append(f"| `{f.name}` | {_type_name(hints[f.name])}{opt} | {f.metadata['doc']} |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"
