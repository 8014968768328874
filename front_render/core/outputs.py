"""Every per-view file of a dataset, described once: where it lives, what makes it, when it is written,
which record names it, and how readers decode, check and show it. The layout (paths.Layout), convert's
producers, merge's image entries, the cleanup of a house's files, validate (its per-output checks and
orphans), the reader (dataset.ImageRecord.read and its torch view), the WebDataset export, preview and the
layout table of docs/output_contract.md are made from this table.

An optional output is asked for by its `option`. One that needs a Blender pass (`render_pass`) is a
render setting (asking for it re-renders); any other is made in post from the raw renders and the job,
so asking for it never re-renders: its flag appears on `post` and `build`, and with settings of its own
(`settings`, a dataclass of config.setting fields) their options too, made from the fields. Convert calls
its producer per view (post.producers, which holds merge's global ids for a record that names things too),
merge names it in the image entry (`record_field`, else `files`), validate calls its check
(consume.plugins) and preview its tile (consume.preview.TILES, else the decoded image). A new ground truth
is an entry here, the modules with its producer and its check, and a line in each of those two tables; or
one module of front_render/plugins/ (`discovered`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from .errors import InputError
from .volume_settings import VolumeSettings

if TYPE_CHECKING:  # the decoders import numpy, PIL and OpenEXR when used: paths (and the CLI) need none
    import numpy as np


class DamagedError(InputError):
    """A per-view file that does not hold what its registry entry says (keys, shapes, dtypes, finite values)."""


class BadDepthError(DamagedError):
    """Depths that are NaN, infinite or negative (0 means no surface)."""


Decoder = Literal["rgb", "gray", "panoptic", "depth", "vectors", "amodal_depth", "plugin"]  # DECODERS' keys, "plugin"


@dataclass(frozen=True)
class ViewOutput:
    kind: str  # the folder: OUT/<kind>/<split>/<stem>.<ext>
    ext: str
    holds: str  # what the file holds (the docs)
    made_by: str  # the pass or stage that makes it
    option: str | None = None  # the build option that asks for it; None: every view has it
    render_pass: str | None = None  # the id-pass pass Blender must write for it (`option` is a RenderConfig field)
    settings: type | None = None  # its settings' dataclass (SplitOptions.settings, dataset_info post.<kind>)
    record_field: str | None = None  # the image entry's field that names it (its path relative to OUT, or its
    # record); an optional output without one is named in the entry's `files`
    decoder: Decoder | None = None  # how readers decode it (DECODERS; "plugin": its plug-in's `decode`)
    sample_key: str | None = None  # its member in a WebDataset sample: *.npy = decoded to float32, else the bytes

    @property
    def dest(self) -> str:
        """Its option's argparse name."""
        return (self.option or "").lstrip("-").replace("-", "_")


VIEW_OUTPUTS = (
    ViewOutput("images", "jpg", "RGB, sRGB JPEG q95", "the beauty render, exposed in post", decoder="rgb",
               sample_key="jpg"),
    ViewOutput("depth", "exr", "float32 channel Z, planar metres, 0 = no surface", "the id pass",
               record_field="depth_file", decoder="depth", sample_key="depth.npy"),
    ViewOutput("depth_mm", "png", "uint16 millimetres", "the id pass"),
    ViewOutput("layout_depth", "exr", "walls, floors, ceilings only", "ray cast in post",
               record_field="layout_depth_file", decoder="depth", sample_key="layout_depth.npy"),
    ViewOutput("panoptic", "png", "COCO panoptic ids (R + 256 G + 256² B), 0 = void", "the id pass",
               decoder="panoptic", sample_key="panoptic.png"),
    ViewOutput("panoptic_stuff", "png", "uint8: 0 = thing, 1..3 = wall/floor/ceiling, 4..5 = door/window "
               "(--classes extended), 255 = void", "the id pass", decoder="gray"),
    ViewOutput("normals", "exr", "float32 X, Y, Z unit normals, OpenCV camera frame, 0 = no surface", "the id pass",
               option="--normals", render_pass="Normal", record_field="normal_file", decoder="vectors",
               sample_key="normals.npy"),
    ViewOutput("albedo", "png", "sRGB diffuse colour", "the id pass", option="--albedo", render_pass="Diffuse Color",
               record_field="albedo_file", decoder="rgb", sample_key="albedo.png"),
    ViewOutput("volume", "npz", "PAN3D's frustum grid: truncated distance to the nearest surface, its class and "
               "thing (see \"Volume\" below)", "computed in post", option="--volume",
               settings=VolumeSettings, record_field="volume"),
    ViewOutput("amodal_depth", "npz", "per thing, in annotation order, the planar depth in metres of its own surface "
               "over its whole amodal mask, the occluded part too (0 elsewhere): `size` [H, W], `boxes` (N, 4) x, y, w, "
               "h and `values`, the boxes' float32 crops one after another", "ray cast in post",
               option="--amodal-depth", decoder="amodal_depth", sample_key="amodal_depth.npy"),
)


@functools.cache
def discovered() -> tuple[Any, ...]:
    """The plug-in outputs: every module of front_render/plugins/, its `PLUGIN` (plugins.Plugin), in name
    order, imported once (a plug-in imports ViewOutput from here, defined above by then). A module there
    without a PLUGIN is an error, not skipped."""
    import importlib
    import pkgutil

    package = importlib.import_module(f"{__package__.rpartition('.')[0]}.plugins")
    found = []
    for m in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{package.__name__}.{m.name}")
        if not hasattr(module, "PLUGIN"):
            raise TypeError(f"{module.__file__}: a plug-in module without PLUGIN = plugins.Plugin(...)")
        found.append(module.PLUGIN)
    return tuple(found)


VIEW_OUTPUTS = VIEW_OUTPUTS + tuple(p.output for p in discovered())
PLUG_INS = frozenset(p.output.kind for p in discovered())
BY_KIND = {o.kind: o for o in VIEW_OUTPUTS}
ALWAYS = tuple(o.kind for o in VIEW_OUTPUTS if o.option is None)
OPTIONAL = tuple(o.kind for o in VIEW_OUTPUTS if o.option is not None)
RENDERED = tuple(o for o in VIEW_OUTPUTS if o.render_pass)  # asked for by a render setting
POST = tuple(o for o in VIEW_OUTPUTS if o.option and not o.render_pass)  # made in post alone, asked for on post
FLAGS = tuple(o for o in POST if not o.settings)  # ... by a flag of their own (the others: their settings)


def _rgb(p: Path) -> np.ndarray[Any, Any]:
    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(p).convert("RGB"))


def _gray(p: Path) -> np.ndarray[Any, Any]:
    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(p))


def _panoptic(p: Path) -> np.ndarray[Any, Any]:
    from .image_files import rgb_to_id

    return rgb_to_id(_rgb(p))


def _vectors(p: Path) -> np.ndarray[Any, Any]:
    from .exrio import read_vectors

    return read_vectors(p)


def _depth(p: Path) -> np.ndarray[Any, Any]:
    from .exrio import read_depth

    return _finite_depth(p, "Z", read_depth(p))


def _finite_depth(p: Path, field: str, d: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    import numpy as np

    if not np.isfinite(d).all() or (d < 0).any():
        raise BadDepthError(p, field, f"{int((~np.isfinite(d)).sum())} NaN or infinite and {int((d < 0).sum())} "
                           "negative depths (0 = no surface; metres otherwise)")
    return d


MAX_PIXELS = 1 << 26  # a per-view file's image size: a damaged header must not ask for terabytes


def npz_arrays(p: Path, want: dict[str, tuple[str, int]]) -> dict[str, np.ndarray[Any, Any]]:
    """The arrays of an npz, each of the dtype kind (numpy's `i`, `u`, `f`) and number of dimensions `want`
    says: a damaged file is a DamagedError naming it and the array."""
    import zipfile

    import numpy as np

    try:
        with np.load(p, allow_pickle=False) as z:
            if missing := sorted(set(want) - set(z.files)):
                raise DamagedError(p, missing[0], f"missing (holds {', '.join(z.files) or 'nothing'})")
            arrays = {k: z[k] for k in want}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise DamagedError(p, "npz", f"unreadable ({type(e).__name__}: {e})") from None
    for k, (kinds, ndim) in want.items():
        a = arrays[k]
        if a.dtype.kind not in kinds or a.ndim != ndim:
            raise DamagedError(p, k, f"is {a.dtype} with {a.ndim} dimensions, not {kinds} with {ndim}")
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise DamagedError(p, k, f"holds {int((~np.isfinite(a)).sum())} NaN or infinite values")
    return arrays


def box_crops(p: Path, channels: int = 0, check: Callable[[np.ndarray[Any, Any]], np.ndarray[Any, Any]] | None = None
              ) -> np.ndarray[Any, Any]:
    """(N, H, W) or, with `channels`, (N, H, W, channels) float32 from an npz of per-thing box crops (`size`
    [H, W], `boxes` (N, 4) x, y, w, h, `values` the crops one after another: write_box_crops). `check`
    vets the values before the stack is made; a damaged file is a DamagedError naming the array."""
    import numpy as np

    z = npz_arrays(p, {"size": ("iu", 1), "boxes": ("iu", 2), "values": ("f", 2 if channels else 1)})
    size, boxes, values = z["size"].tolist(), z["boxes"].astype(np.int64), z["values"]
    if len(size) != 2 or not 0 < size[0] * size[1] <= MAX_PIXELS:
        raise DamagedError(p, "size", f"{size} is no image size")
    h, w = size
    if boxes.shape[1:] != (4,) or (boxes < 0).any() or (boxes[:, 0] + boxes[:, 2] > w).any() \
            or (boxes[:, 1] + boxes[:, 3] > h).any():
        raise DamagedError(p, "boxes", f"not (N, 4) boxes x, y, w, h inside the {w}x{h} image")
    if len(values) != (covered := int((boxes[:, 2] * boxes[:, 3]).sum())):
        raise DamagedError(p, "values", f"{len(values)} values, the boxes cover {covered}")
    if channels and values.shape[1] != channels:
        raise DamagedError(p, "values", f"{values.shape[1]} channels, not {channels}")
    values = check(values) if check else values  # the crops, before the (N, H, W) stack is made
    pixel = (channels,) if channels else ()
    out = np.zeros((len(boxes), h, w, *pixel), np.float32)
    start = 0
    for k, (x, y, bw, bh) in enumerate(boxes.tolist()):
        out[k, y:y + bh, x:x + bw] = values[start:start + bw * bh].reshape(bh, bw, *pixel)
        start += bw * bh
    return out


def write_box_crops(path: Path, height: int, width: int, crops: list[tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]],
                    channels: int = 0) -> None:
    """The npz box_crops reads: per thing, (its mask (H, W) bool, its image (H, W), or (H, W, channels)),
    cropped to the mask's box (0 outside the mask)."""
    import numpy as np

    from .atomic import atomic_path

    boxes, values = [], []
    for mask, image in crops:
        ys, xs = np.nonzero(mask)
        x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
        boxes.append((x0, y0, x1 - x0, y1 - y0))
        inside = mask if image.ndim == 2 else mask[..., None]
        values.append(np.where(inside, image, 0)[y0:y1, x0:x1].reshape(-1, *image.shape[2:]))
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, size=np.array([height, width], np.int32), boxes=np.array(boxes, np.int32).reshape(-1, 4),
                            values=np.concatenate(values).astype(np.float32) if values else
                            np.zeros((0, channels) if channels else 0, np.float32))


def _amodal_depth(p: Path) -> np.ndarray[Any, Any]:
    """(N, H, W) float32: the k-th thing's depth over its amodal mask."""
    return box_crops(p, check=lambda values: _finite_depth(p, "values", values))


DECODERS: dict[Decoder, Callable[[Path], Any]] = {
    "rgb": _rgb, "gray": _gray, "panoptic": _panoptic, "depth": _depth, "vectors": _vectors, "amodal_depth": _amodal_depth}


def written(image: dict[str, Any], kind: str) -> bool:
    """Whether the build wrote this per-view file for the image entry (`image`: its JSON record)."""
    o = BY_KIND[kind]
    if o.option is None:
        return True
    return bool(image.get(o.record_field)) if o.record_field else kind in (image.get("files") or {})


def named(image: dict[str, Any], kind: str) -> object:
    """The path (relative to OUT) the image entry gives its file of this kind, or None."""
    o = BY_KIND[kind]
    value = image.get(o.record_field) if o.record_field else (image.get("files") or {}).get(kind)
    return value.get("file") if isinstance(value, dict) else value


def asked(config: dict[str, Any], post: dict[str, Any]) -> frozenset[str]:
    """The optional outputs a build asked for, from dataset_info's `config` and `post` (merge writes them)."""
    flags = post.get("outputs") or []
    return frozenset(o.kind for o in RENDERED if config.get(o.dest)) | frozenset(
        o.kind for o in POST if (post.get(o.kind) if o.settings else o.kind in flags))


def recorded_settings(post: dict[str, Any]) -> dict[str, Any]:
    """The settings dataset_info's `post` records for the outputs with settings that were asked for, each
    its `settings` dataclass; typed_json.RecordError (naming the field) for a record that is not one."""
    from . import typed_json

    out: dict[str, Any] = {}
    for o in POST:
        if o.settings and isinstance(rec := post.get(o.kind), dict):
            if bad := typed_json.problems(o.settings, rec, f"post.{o.kind}"):
                raise typed_json.RecordError(bad[0])
            out[o.kind] = typed_json.build(o.settings, rec, f"post.{o.kind}")
    return out


def decode(kind: str, path: Path) -> Any:
    """A per-view file as readers see it: (H, W, 3) uint8 RGB, (H, W) float32 metres, segment ids, ..."""
    name = BY_KIND[kind].decoder
    if name is None:
        raise ValueError(f"{kind}: no decoder (its records say how to read it)")
    try:
        if name == "plugin":
            return next(p.decode for p in discovered() if p.output.kind == kind)(path)
        return DECODERS[name](path)
    except DamagedError:
        raise
    except (OSError, ValueError, EOFError, KeyError, SyntaxError) as e:  # PIL's, OpenEXR's and numpy's
        raise DamagedError(path, kind, f"cannot be decoded ({type(e).__name__}: {e})") from None


def markdown() -> str:
    """The per-view table of docs/output_contract.md (tests/test_code_map.py keeps the two equal)."""
    rows = ["| file | holds | from | written |", "|---|---|---|---|"]
    rows += [f"| `{o.kind}/<split>/<stem>.{o.ext}` | {o.holds} | {o.made_by} | "
             f"{'with `' + o.option + '`' if o.option else 'always'} |" for o in VIEW_OUTPUTS]
    return "\n".join(rows) + "\n"
