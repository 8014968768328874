"""Reading a split back for training code: `FrontPanoptic3D(root, split)`.

A sequence of per-image records with paths, K, poses and instances; masks and depth are decoded on
demand. `.torch()` gives a `torch.utils.data.Dataset` view returning tensors (torch optional).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import categories, masks, outputs, records
from ..core.errors import InputError, UsageError
from ..core.paths import Layout
from ..core.volume_grid import SparseVolume
from . import coco_stream


@dataclass
class InstanceRecord:
    """A thing as training code reads it: its annotation's fields (records.Geometry3D's copied by name, so a
    3D field added there reaches the reader or fails its construction) with matrices as arrays."""

    id: int
    category_id: int
    bbox: list[float]  # modal, xywh
    amodal_bbox: list[float]
    jid: str
    model: Path | None  # raw_model.obj, when the 3D-FUTURE root is known
    object_to_camera: np.ndarray
    boundary: bool
    valid_3d: bool
    occlude_rate: float
    z_center: float
    scale: list[float]  # per model axis
    bbox3d: np.ndarray  # (8, 3): the model's box corners, camera frame
    depth_extent: float  # along camera z, m
    _rle: dict = field(repr=False, default_factory=dict)
    _amodal_rle: dict = field(repr=False, default_factory=dict)
    iscrowd: int = 0  # 1: a sliver the build's --min-visible-* filter marked to be ignored

    @property
    def category(self) -> str:
        return categories.BY_ID[self.category_id].name

    @property
    def usable_for_shape(self) -> bool:
        return records.usable_for_shape({"valid_3d": self.valid_3d, "boundary": self.boundary,
                                         "iscrowd": self.iscrowd})

    def mask(self) -> np.ndarray:
        return masks.decode(self._rle)

    def amodal_mask(self) -> np.ndarray:
        return masks.decode(self._amodal_rle)


@dataclass
class ImageRecord:
    id: int
    house_uid: str
    view_index: int
    width: int
    height: int
    image_path: Path
    depth_path: Path
    layout_depth_path: Path
    panoptic_path: Path
    K: np.ndarray
    world_to_camera: np.ndarray
    camera_to_world: np.ndarray
    instances: list[InstanceRecord]
    segments: list[dict]
    lighting: dict | None = None  # built with --lighting natural/mixed: sun, sky and the exposure used
    volume_record: dict | None = None  # built with --volume: the grid's transform, settings and things
    root: Path | None = None
    files: dict[str, Path] = field(default_factory=dict)  # every per-view file the build wrote (outputs.py)

    def read(self, kind: str):
        """A per-view file decoded as outputs.decode gives it (None: an optional one this build did not write)."""
        return outputs.decode(kind, self.files[kind]) if kind in self.files else None

    @property
    def normal_path(self) -> Path | None:  # built with --normals
        return self.files.get("normals")

    @property
    def albedo_path(self) -> Path | None:  # built with --albedo
        return self.files.get("albedo")

    def image(self) -> np.ndarray:
        return self.read("images")

    def depth(self) -> np.ndarray:
        return self.read("depth")

    def layout_depth(self) -> np.ndarray:
        return self.read("layout_depth")

    def panoptic(self) -> np.ndarray:
        """Segment id per pixel (0 = void); see `segments` for their categories."""
        return self.read("panoptic")

    def normals(self) -> np.ndarray | None:
        """(H, W, 3) unit normals in the OpenCV camera frame, 0 where there is no surface."""
        return self.read("normals")

    def albedo(self) -> np.ndarray | None:
        """(H, W, 3) uint8 sRGB diffuse colour."""
        return self.read("albedo")

    def volume(self) -> dict[str, np.ndarray] | None:
        """Built with --volume: dense (size³) grids `distance` (voxels, the truncation where nothing is
        near), `semantic`, `instance` (the annotation id of a visible thing; things no pixel sees have ids
        of their own, listed in `volume_record["things"]`) and `frustum_mask`. About 90 MB at 256³."""
        if self.volume_record is None or self.root is None:
            return None
        vol = SparseVolume.load(self.root / self.volume_record["file"], self.volume_record.get("size"))
        return vol.grids(self.volume_record, self.K, self.width, self.height)


# What the torch view can decode per sample, and what each costs on the sample build at 640x480
# (`python bench/loader_cost.py`): ask only for what a model trains on.
FIELDS = ("image", "instances", "amodal", "depth", "layout_depth", "panoptic",
          *(o.kind for o in outputs.VIEW_OUTPUTS if o.option and o.decoder), "volume")  # the optional ones where built
DEFAULT_FIELDS = tuple(f for f in FIELDS if f != "volume")  # the volume's dense grids (about 90 MB a sample at
# 256³) only when asked for


def iter_split(root: str | Path, split: str = "train", future: str | Path | None = None) -> Iterator[ImageRecord]:
    """The split's records one at a time, streamed from the annotation files (coco_stream.py): memory stays
    that of one image whatever the split's size (`FrontPanoptic3D` holds them all for random access)."""
    yield from _iter(Layout.pinned(root), split, future)


def _iter(ds: Layout, split: str, future: str | Path | None) -> Iterator[ImageRecord]:
    ds.require()
    future_root = ds.future_root(future)
    for im, got in coco_stream.split_groups(ds, split):
        yield _record(ds, split, im, got, future_root)


def _record(ds: Layout, split: str, raw: dict, got: dict[str, list[dict]], future_root) -> ImageRecord:
    im = records.from_json(records.ImageEntry, raw)
    amodal = {a["id"]: records.from_json(records.AmodalAnnotation, a) for a in got["amodal"]}
    if len(got["panoptic"]) != 1:
        raise InputError(ds.annotations("panoptic", split), "$.annotations", f"image {im.id} has "
                         f"{len(got['panoptic'])} panoptic entries, not 1")
    instances = []
    for a in (records.from_json(records.ThingAnnotation, x) for x in got["instances"]):
        if (am := amodal.get(a.id)) is None:
            raise InputError(ds.annotations("amodal", split), "$.annotations", f"annotation {a.id} of image "
                             f"{im.id} (in instances_{split}.json) is missing")
        instances.append(_instance(a, am, future_root))
    stem, root = Path(im.file_name).stem, ds.root
    return ImageRecord(
        id=im.id, house_uid=im.house_uid, view_index=im.view_index, width=im.width, height=im.height,
        image_path=ds.path("images", split, stem), depth_path=root / im.depth_file,
        layout_depth_path=root / im.layout_depth_file, panoptic_path=ds.path("panoptic", split, stem),
        K=np.array(im.K), world_to_camera=np.array(im.world_to_camera), camera_to_world=np.array(im.camera_to_world),
        instances=instances, segments=got["panoptic"][0]["segments_info"], lighting=im.lighting,
        volume_record=im.volume, root=root,
        files={k: ds.path(k, split, stem) for k in outputs.BY_KIND if im.written(k)})


GEOMETRY = tuple(f.name for f in dataclasses.fields(records.Geometry3D))
ARRAYS = ("object_to_camera", "bbox3d")  # of the geometry, the fields the reader gives as numpy arrays


def _instance(a: records.ThingAnnotation, am: records.AmodalAnnotation, future_root) -> InstanceRecord:
    geometry: dict[str, Any] = {k: np.array(getattr(a, k)) if k in ARRAYS else getattr(a, k) for k in GEOMETRY}
    geometry["model"] = Path(future_root) / a.model if future_root else None
    return InstanceRecord(**geometry, id=a.id, category_id=a.category_id, bbox=a.bbox, amodal_bbox=am.bbox,
                          occlude_rate=am.occlude_rate, _rle=a.segmentation, _amodal_rle=am.segmentation,
                          iscrowd=a.iscrowd)


class FrontPanoptic3D(Sequence):
    def __init__(self, root: str | Path, split: str = "train", future: str | Path | None = None,
                 fields: tuple[str, ...] = DEFAULT_FIELDS):
        """`future`: the 3D-FUTURE root for `InstanceRecord.model` (default: the one the build recorded);
        `fields`: what `torch()` decodes per sample (FIELDS; normals, albedo and volume where the build has
        them; by default all but the volume)."""
        if unknown := [f for f in fields if f not in FIELDS]:
            raise UsageError(f"fields: {unknown[0]!r} is not one of {', '.join(FIELDS)}")
        self.root, self.split, self.fields = Path(root), split, tuple(fields)
        self.layout = Layout.pinned(self.root)  # held while this object lives: a post keeps its version's files
        self.records = list(_iter(self.layout, split, future))

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i):
        return self.records[i]

    def torch(self) -> TorchView:
        """A map-style dataset of tensors for torch.utils.data.DataLoader (any worker start method),
        decoding only `fields`."""
        return TorchView(self)


class TorchView:
    """One dict of tensors per image. Module-level and holding only picklable state, so DataLoader
    workers started with spawn or forkserver can receive it; torch is imported only when used."""

    def __init__(self, base: FrontPanoptic3D):
        self.base = base

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i) -> dict:
        import torch

        r, want = self.base[i], self.base.fields
        out = {"image_id": r.id, "K": torch.from_numpy(r.K).float(),
               "world_to_camera": torch.from_numpy(r.world_to_camera).float()}
        if "image" in want:
            out["image"] = torch.from_numpy(r.image().copy()).permute(2, 0, 1).float() / 255.0
        for name in ("depth", "layout_depth"):
            if name in want:
                out[name] = torch.from_numpy(getattr(r, name)())[None]
        if "panoptic" in want:
            out["panoptic"] = torch.from_numpy(r.panoptic().astype(np.int64))
        if "instances" in want:
            out |= self._instances(r, torch)
        if "amodal" in want:
            out["amodal_masks"] = self._stack([x.amodal_mask() for x in r.instances], r, torch)
        for o in outputs.VIEW_OUTPUTS:
            if o.option and o.decoder and o.kind in want and (a := r.read(o.kind)) is not None:
                out[o.kind] = _tensor(o, a, torch)
        if "volume" in want and (v := r.volume()) is not None:
            out |= {f"volume_{k}": torch.from_numpy(g.astype(np.int64) if g.dtype == np.uint32 else g)
                    for k, g in v.items()}
        return out

    @staticmethod
    def _stack(ms: list[np.ndarray], r: ImageRecord, torch):
        return torch.from_numpy(np.stack(ms)) if ms else torch.zeros((0, r.height, r.width), dtype=torch.bool)

    def _instances(self, r: ImageRecord, torch) -> dict:
        n = len(r.instances)
        boxes = torch.tensor([[b[0], b[1], b[0] + b[2], b[1] + b[3]] for b in (x.bbox for x in r.instances)],
                             dtype=torch.float32).reshape(n, 4)
        return {"boxes": boxes, "labels": torch.tensor([x.category_id for x in r.instances], dtype=torch.int64),
                "masks": self._stack([x.mask() for x in r.instances], r, torch),
                "object_to_camera": torch.tensor(np.array([x.object_to_camera for x in r.instances]),
                                                 dtype=torch.float32).reshape(n, 4, 4),
                "usable_for_shape": torch.tensor([x.usable_for_shape for x in r.instances], dtype=torch.bool),
                "iscrowd": torch.tensor([bool(x.iscrowd) for x in r.instances], dtype=torch.bool)}

    @staticmethod
    def collate(batch: list[dict]) -> list[dict]:
        """Images differ in instance count: keep a list of dicts."""
        return batch


def _tensor(o: outputs.ViewOutput, a: np.ndarray, torch):
    """An optional output as a tensor: (H, W, C) images channels first, colours in [0, 1]."""
    t = torch.from_numpy(np.array(a))  # a writable copy (PIL gives read-only arrays)
    if o.decoder in ("rgb", "vectors"):
        t = t.permute(2, 0, 1)
    return t.float() / 255.0 if o.decoder == "rgb" else t
