"""The annotation files read one image at a time.

At 3D-FRONT's full size one split's files hold gigabytes of JSON, which `json.load` turns into tens of
gigabytes of Python objects. Here they are streamed (ijson's C parser): an outline of the top level
(whose lists are skipped, not built), the items of one list one by one, and the join of a file's images
with their annotations. The join needs the order merge writes and the contract states: images in
increasing id order, annotations (and panoptic entries) in the order of their images.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import ijson

from ..core import records
from ..core.bounded_json import bounded_open
from ..core.errors import InputError
from ..core.jsonio import reading

# ijson's event for the start of each JSON type
_TYPES = {"start_map": "object", "start_array": "list", "string": "str", "number": "number", "boolean": "bool",
          "null": "null"}
Image = TypeVar("Image")  # a join's image: a dict, or a record
KEPT = ("categories",)  # the small top-level values an outline holds


@dataclass
class Outline:
    """A COCO file's top level: the JSON type of every key, and the values of the small ones."""

    types: dict[str, str]
    values: dict[str, Any]


@contextmanager
def _errors(path: Path):
    """ijson's errors, and the file system's (jsonio.reading), as the InputError every reader raises."""
    with reading(path):
        try:
            yield
        except ijson.JSONError as e:
            raise InputError(path, "$", f"malformed JSON: {str(e).strip()}") from None


def outline(path: Path) -> Outline:
    """One pass of parser events that builds only `KEPT` (a top level that is not an object: InputError)."""
    types: dict[str, str] = {}
    builders: dict[str, ijson.ObjectBuilder] = {}
    key = None
    with _errors(path), bounded_open(path) as f:
        for n, (prefix, event, value) in enumerate(ijson.parse(f)):
            if n == 0 and event != "start_map":
                raise InputError(path, "$", f"expected an object, got {_TYPES.get(event, event)}")
            if prefix == "" and event == "map_key":
                key = value
                continue
            if key is not None and prefix == key and key not in types:
                types[key] = _TYPES.get(event, event)
                if key in KEPT:
                    builders[key] = ijson.ObjectBuilder()
            if key in builders and prefix.split(".", 1)[0] == key and prefix != "":
                builders[key].event(event, value)
    return Outline(types, {k: b.value for k, b in builders.items()})


def items(path: Path, key: str) -> Iterator[Any]:
    """The elements of the top-level list `key`, one at a time (none when it is absent or not a list)."""
    with _errors(path), bounded_open(path) as f:
        yield from ijson.items(f, f"{key}.item", use_float=True)


_NONE, _END = object(), object()  # nothing held yet; the stream has ended


class _Lookahead:
    """An iterator of records sorted by image id, taken one image at a time."""

    def __init__(self, it: Iterable[Any]):
        self.it, self.index, self.held = iter(it), -1, _NONE

    def _next(self):
        if self.held is _NONE:
            self.held = next(self.it, _END)
            self.index += 1
        return self.held

    def take(self, image_id: int | None, stray: Callable[[int, Any], None]) -> list[dict]:
        """The records of image `image_id` (None: the end, every record left is a stray). A record before
        it, or not an object with an int image_id, names no image in order: `stray(index, record)`."""
        out = []
        while (rec := self._next()) is not _END:
            rid = rec.get("image_id") if isinstance(rec, dict) else None
            if image_id is not None and isinstance(rid, int) and not isinstance(rid, bool) and rid > image_id:
                break
            if rid == image_id and image_id is not None:
                out.append(rec)
            else:
                stray(self.index, rec)
            self.held = _NONE
        return out


def join(images: Iterable[Image], streams: Mapping[str, Iterable[Any]], stray: Callable[[str, int, Any], None],
         image_id: Callable[[Any], int] = lambda im: im["id"]) -> Iterator[tuple[Image, dict[str, list[dict]]]]:
    """(image, {stream name: its records}) per image; `stray(name, index, record)` for a record that names
    an unknown image or comes out of the images' order. `images` (dicts, or records with `image_id`) must
    have increasing ids."""
    heads = {name: _Lookahead(it) for name, it in streams.items()}

    def stray_of(name: str) -> Callable[[int, Any], None]:
        return lambda i, r: stray(name, i, r)

    for im in images:
        yield im, {name: h.take(image_id(im), stray_of(name)) for name, h in heads.items()}
    for name, h in heads.items():
        h.take(None, stray_of(name))


def out_of_order(path: Path, what: str) -> Callable[[int, Any], None]:
    """A reader's `stray`: the file cannot be read one image at a time, so it is an error naming the record."""
    def fail(index: int, rec: Any) -> None:
        image = rec.get("image_id") if isinstance(rec, dict) else None
        raise InputError(path, f"$.{what}[{index}]", f"image_id {image!r} is no image of the file, or comes out "
                         "of the images' order (records follow their images; docs/output_contract.md)")
    return fail


def checked(path: Path, key: str, cls: type) -> Iterator[dict]:
    """`items` whose every record is a `cls` (records.py); the first that is not: InputError naming the file,
    `$.key[i]` and the field. An empty stream is looked at once more: a missing list is an error, never an
    empty split."""
    n = -1
    for n, rec in enumerate(items(path, key)):
        if bad := records.problems(cls, rec):
            raise InputError(path, f"$.{key}[{n}]", bad[0])
        yield rec
    if n < 0 and (kind := outline(path).types.get(key)) != "list":
        raise InputError(path, f"$.{key}", "missing" if kind is None else f"is {kind}, not a list")


def increasing(path: Path, images: Iterable[dict]) -> Iterator[dict]:
    """`images`, failing on the first whose id does not follow the one before (the join needs the order)."""
    last = None
    for i, im in enumerate(images):
        if last is not None and not im["id"] > last:
            raise InputError(path, f"$.images[{i}].id", f"{im['id']} after {last}: images are not in increasing "
                             "id order (docs/output_contract.md)")
        last = im["id"]
        yield im


KINDS = ("instances", "amodal", "panoptic")


def split_groups(ds, split: str) -> Iterator[tuple[dict, dict[str, list[dict]]]]:
    """A split's images with their instances, amodal and panoptic records (all checked, records.py), one
    image in memory at a time: the readers' way through a split of any size. The image entries are those
    of the instances file (validate compares the three files')."""
    paths = {k: ds.annotations(k, split) for k in KINDS}
    images = increasing(paths["instances"], checked(paths["instances"], "images", records.ImageEntry))
    streams = {k: checked(p, "annotations", records.ANNOTATION_RECORDS[k]) for k, p in paths.items()}

    def stray(kind: str, index: int, rec: Any) -> None:
        out_of_order(paths[kind], "annotations")(index, rec)

    yield from join(images, streams, stray)
