"""`front-render export --format panoptic-reconstruction OUT`: a `--volume` dataset in the layout and
encodings the loader of Dahnert et al.'s panoptic-reconstruction reads (`lib/data/datasets/front3d.py`,
`lib/data/io.py` of xheon/panoptic-reconstruction), under `OUT/panoptic_reconstruction/`:

    <house>/rgb_<view>.png                 the RGB
    <house>/depth_<view>.exr               planar depth, stored rotated by 180° (their loader flips it back)
    <house>/segmap_<view>.mapped.npz       (H, W, 2) uint32: class, instance (NumPy's .npy encoding: their
                                           loader np.load()s it and indexes [..., 0])
    <house>/geometry_<view>.df             sparse distance field, voxels (their binary format)
    <house>/segmentation_<view>.mapped.sem sparse class × 1000 + instance, voxels within 3 of a surface
    <house>/weighting_<view>.df            no voxels: their default weight 1 everywhere
    frustum_mask.npz                       the frustum, in the sparse format their loader reads it with
    train.txt, test.txt                    "<house>/<view>" per line, their file lists

Binary sparse files: three uint64 dimensions, a uint64 count, uint32 (x, y, z) per voxel, then one
float32 (distance) or uint32 (segmentation) value per voxel, little-endian. Instances are numbered 1..n
per image, the same in segmap and segmentation (things no pixel sees only in 3D). Classes: PAN3D's
13-label set (`--pan3d-classes pan3d`, the default; the table below) or ours.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from . import categories, derived
from .atomic import atomic_path, write_bytes
from .errors import UsageError
from .exrio import read_depth, write_depth
from .image_files import rgb_to_id
from .paths import SPLITS, Layout
from .volume_grid import SparseVolume, frustum_mask, settings_of

LABEL_BAND = 3.0  # voxels: the segmentation covers what their training calls surface (TRUNCATION 3)
# PAN3D's labels (lib/visualize/utils.py get_class_labels): '', cabinet, bed, chair, sofa, table, desk,
# dresser, lamp, other, wall, floor, ceiling. Ours by supercategory, tables by name.
PAN3D_SUPER = {"Cabinet/Shelf/Desk": 1, "Bed": 2, "Chair": 3, "Sofa": 4, "Table": 5, "Pier/Stool": 9, "Lighting": 8}
PAN3D_NAMES = {"Tea Table": 5, "Corner/Side Table": 5, "Round End Table": 5, "Desk": 6, "Dressing Table": 7}
PAN3D_STUFF = {categories.WALL: 10, categories.FLOOR: 11, categories.CEILING: 12, categories.DOOR: 9,
               categories.WINDOW: 9}


def pan3d_class(category_id: int) -> int:
    if category_id in PAN3D_STUFF:
        return PAN3D_STUFF[category_id]
    c = categories.BY_ID[category_id]
    return PAN3D_NAMES.get(c.name, PAN3D_SUPER.get(c.supercategory, 9))


def _sparse(path: Path, dims, locations: np.ndarray, values: np.ndarray, dtype: str) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(struct.pack("<3Q", *dims) + struct.pack("<Q", len(locations)))
        f.write(np.ascontiguousarray(locations, dtype="<u4").tobytes())
        f.write(np.ascontiguousarray(values, dtype=dtype).tobytes())


def _check(ds: Layout) -> list[tuple[str, dict]]:
    """Every image of the dataset with its split; one grid and one camera for all (their frustum mask is
    one file)."""
    images = [(sp, im) for sp in SPLITS
              for im in ds.load("instances", sp)["images"]]
    if not images or any(im.get("volume") is None for _, im in images):
        raise UsageError(f"{ds.root}: built without --volume (no frustum grid per view); run post or build with --volume")
    keys = {(str(im["K"]), im["width"], im["height"], str(settings_of(im["volume"]))) for _, im in images}
    if len(keys) > 1:
        raise UsageError(f"{ds.root}: images differ in K, size or grid; their loader takes one intrinsic and one "
                         "frustum mask for the whole dataset")
    return images


def export_panoptic_reconstruction(out: Path, classes: str = "pan3d", progress: bool = True) -> Path:
    ds = Layout.pinned(out)
    images = _check(ds)
    root = ds.root / "panoptic_reconstruction"
    with derived.writing(ds, root) as w:
        w.record = _write(ds, images, root, classes, progress)
    return root


def _write(ds: Layout, images: list, root: Path, classes: str, progress: bool) -> dict:
    first = images[0][1]
    s = settings_of(first["volume"])
    fm = frustum_mask(np.asarray(first["K"], float), first["width"], first["height"], s)
    _sparse(root / "frustum_mask.npz", fm.shape, np.argwhere(fm), np.ones(int(fm.sum())), "<f4")
    lists: dict[str, list[str]] = {sp: [] for sp in SPLITS}
    amap = {a["image_id"]: a for sp in SPLITS
            for a in ds.load("panoptic", sp)["annotations"]}
    for sp, im in tqdm(images, desc="panoptic-reconstruction", unit="image", disable=not progress):
        name = f"{im['house_uid']}/{im['view_index']:04d}"
        _frame(ds, sp, im, amap[im["id"]], root / im["house_uid"], f"{im['view_index']:04d}", classes)
        lists[sp].append(name)
    for sp, names in lists.items():
        write_bytes(root / f"{sp}.txt", "".join(f"{n}\n" for n in names).encode())
    return {"classes": classes, "intrinsic": first["K"], "image_size": [first["width"], first["height"]],
            "grid": s.as_dict()}


def _frame(ds: Layout, sp: str, im: dict, pan: dict, folder: Path, key: str, classes: str) -> None:
    stem = Path(im["file_name"]).stem
    rec = im["volume"]
    cls = pan3d_class if classes == "pan3d" else (lambda c: c)
    number = {t["segment_id"]: k for k, t in enumerate(rec["things"], start=1)}  # 1..n in this image
    with atomic_path(folder / f"rgb_{key}.png") as tmp:
        Image.open(ds.path("images", sp, stem)).convert("RGB").save(tmp, format="PNG")
    write_depth(folder / f"depth_{key}.exr", read_depth(ds.path("depth", sp, stem))[::-1, ::-1].copy())
    ids = rgb_to_id(np.array(Image.open(ds.path("panoptic", sp, stem)).convert("RGB")))
    seg2d = np.zeros(ids.shape + (2,), np.uint32)
    for seg in pan["segments_info"]:
        m = ids == seg["id"]
        seg2d[m, 0] = cls(seg["category_id"])
        seg2d[m, 1] = number.get(seg["id"], 0) if seg.get("instance_id") is not None else 0
    with atomic_path(folder / f"segmap_{key}.mapped.npz") as tmp, open(tmp, "wb") as f:
        np.save(f, seg2d)
    vol = SparseVolume.load(ds.root / rec["file"], rec["size"])  # a damaged file: one line, nothing exported
    dims = (rec["size"],) * 3
    _sparse(folder / f"geometry_{key}.df", dims, vol.locations, vol.distance, "<f4")
    band = vol.distance < LABEL_BAND
    lut = np.zeros(max(number, default=0) + 1, np.uint32)
    for sid, k in number.items():
        lut[sid] = k
    to_class = np.zeros(256, np.uint32)
    for c in np.unique(vol.semantic):
        to_class[c] = cls(int(c))
    sem = to_class[vol.semantic[band]]
    _sparse(folder / f"segmentation_{key}.mapped.sem", dims, vol.locations[band], sem * 1000 + lut[vol.segment[band]], "<u4")
    _sparse(folder / f"weighting_{key}.df", dims, np.zeros((0, 3)), np.zeros(0), "<f4")


def run(out: Path, a) -> list[Path]:
    """`export --format panoptic-reconstruction` (exporters.py)."""
    return [export_panoptic_reconstruction(out, a.pan3d_classes)]
