"""`front-render export --format panoptic-reconstruction OUT`: a `--volume` dataset in the files of Dahnert
et al.'s panoptic-reconstruction, under `OUT/panoptic_reconstruction/`. Their model reads one fixed camera
(320x240, f 277.13) and builds its grid from it, so only a build at that camera is exported (`--preset
pan3d`); anything else is a one-line refusal naming the preset.

`--pan3d-files released` (the default) writes what their released data holds and their current loader reads
(README "Structure", lib/data/datasets/front3d.py), every array under `np.load(...)["data"]`:

    <house>/rgb_<view>.png                   the RGB
    <house>/depth_<view>.exr                 planar depth, stored rotated by 180° (their loader flips it back)
    <house>/segmap_<view>.mapped.npz         (H, W, 2): class, instance
    <house>/geometry_<view>.npz              (256, 256, 256) float32 unsigned distance in voxels, 12 = far
    <house>/segmentation_<view>.mapped.npz   (2, 256, 256, 256): class, instance, voxels within 3 of a surface
    <house>/weighting_<view>.npz             (256, 256, 256) float32, 1 everywhere (their default weight)
    frustum_mask.npz                         ["mask"]: (256, 256, 256) bool
    train.txt, test.txt                      "<house>/<view>" per line, their file lists

The 3D arrays are stored with x and y reversed (their loader flips axes 0, 1 of geometry and weighting and
1, 2 of the segmentation back); once flipped, voxel (i, j, k) is the voxel their model's grid puts there
(volume_grid: their camera2frustum plus padding), which is our grid at their camera.
`--pan3d-files first` writes the layout of their first loader (commit 125b06d, lib/data/io.py): sparse
binary `geometry_<view>.df`, `segmentation_<view>.mapped.sem`, `weighting_<view>.df` and frustum mask
(three uint64 dimensions, a uint64 count, uint32 (x, y, z) per voxel, then one float32 or uint32 value per
voxel, little-endian) and `segmap` as a bare .npy.

Instances are numbered 1..n per image over the things with voxels, the same in 2D and 3D (a thing seen
only beyond the depth limits keeps its class in segmap and instance 0: it has no voxels, so their count
rule holds in the files; `stats` counts such frames). Classes: PAN3D's 13-label set
(`--pan3d-classes pan3d`, the default; the table below) or ours.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from ..core import categories, derived
from ..core.atomic import atomic_path, write_bytes
from ..core.errors import UsageError
from ..core.exrio import read_depth, write_depth
from ..core.image_files import rgb_to_id
from ..core.paths import SPLITS, Layout
from ..core.presets import PAN3D_K, PAN3D_SIZE, is_pan3d_camera
from ..core.volume_grid import SparseVolume, VolumeSettings, frustum_mask, grid_to_camera

PAN3D_GRID = VolumeSettings(grid="pan3d")  # 256³ of 3 cm between 0.4 and 6 m: their model's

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
    """Every image of the dataset with its split, each at PAN3D's camera and in their model's grid."""
    images = [(sp, im) for sp in SPLITS
              for im in ds.load("instances", sp)["images"]]
    if not images or any(im.get("volume") is None for _, im in images):
        raise UsageError(f"{ds.root}: built without --volume (no frustum grid per view); build with --preset pan3d")
    theirs = grid_to_camera(PAN3D_K, *PAN3D_SIZE, PAN3D_GRID)
    odd = [im for _, im in images if not is_pan3d_camera(im["K"], im["width"], im["height"])
           or not np.allclose(im["volume"]["grid_to_camera"], theirs, atol=1e-6)]
    if odd:
        im = odd[0]
        fy = float(np.asarray(im["K"])[1][1])
        raise UsageError(f"{ds.root}: {len(odd)} of {len(images)} images are not at PAN3D's camera and grid (image "
                         f"{im['id']}: {im['width']}x{im['height']}, fy {fy:.2f}, voxel {im['volume']['voxel_size']:.4f} m; "
                         f"theirs: {PAN3D_SIZE[0]}x{PAN3D_SIZE[1]}, fy {PAN3D_K[1][1]:.2f}, 0.03 m); their model reads "
                         "one fixed camera: build with --preset pan3d")
    return images


def export_panoptic_reconstruction(out: Path, classes: str = "pan3d", files: str = "released",
                                   progress: bool = True) -> Path:
    ds = Layout.pinned(out)
    images = _check(ds)
    root = ds.root / "panoptic_reconstruction"
    with derived.writing(ds, root) as w:
        w.record = _write(ds, images, root, classes, files, progress)
    return root


def _write(ds: Layout, images: list, root: Path, classes: str, files: str, progress: bool) -> dict:
    fm = frustum_mask(PAN3D_K, *PAN3D_SIZE, PAN3D_GRID)
    if files == "released":
        _npz(root / "frustum_mask.npz", mask=fm)
    else:
        _sparse(root / "frustum_mask.npz", fm.shape, np.argwhere(fm), np.ones(int(fm.sum())), "<f4")
    lists: dict[str, list[str]] = {sp: [] for sp in SPLITS}
    amap = {a["image_id"]: a for sp in SPLITS
            for a in ds.load("panoptic", sp)["annotations"]}
    for sp, im in tqdm(images, desc="panoptic-reconstruction", unit="image", disable=not progress):
        name = f"{im['house_uid']}/{im['view_index']:04d}"
        _frame(ds, sp, im, amap[im["id"]], root / im["house_uid"], f"{im['view_index']:04d}", classes, files)
        lists[sp].append(name)
    for sp, names in lists.items():
        write_bytes(root / f"{sp}.txt", "".join(f"{n}\n" for n in names).encode())
    return {"classes": classes, "files": files, "intrinsic": [list(r) for r in PAN3D_K], "image_size": list(PAN3D_SIZE),
            "grid": PAN3D_GRID.as_dict()}


def _npz(path: Path, **arrays: np.ndarray) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


def _frame(ds: Layout, sp: str, im: dict, pan: dict, folder: Path, key: str, classes: str, files: str) -> None:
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
    vol = SparseVolume.load(ds.root / rec["file"], rec["size"])  # a damaged file: one line, nothing exported
    band = vol.distance < LABEL_BAND
    lut = np.zeros(max(number, default=0) + 1, np.uint32)
    for sid, k in number.items():
        lut[sid] = k
    to_class = np.zeros(256, np.uint32)
    for c in np.unique(vol.semantic):
        to_class[c] = cls(int(c))
    sem, inst = to_class[vol.semantic[band]], lut[vol.segment[band]]
    if files == "released":
        _released(folder, key, seg2d, vol, band, sem, inst, rec["size"], rec["truncation"])
        return
    with atomic_path(folder / f"segmap_{key}.mapped.npz") as tmp, open(tmp, "wb") as f:
        np.save(f, seg2d)
    dims = (rec["size"],) * 3
    _sparse(folder / f"geometry_{key}.df", dims, vol.locations, vol.distance, "<f4")
    _sparse(folder / f"segmentation_{key}.mapped.sem", dims, vol.locations[band], sem * 1000 + inst, "<u4")
    _sparse(folder / f"weighting_{key}.df", dims, np.zeros((0, 3)), np.zeros(0), "<f4")


def _released(folder: Path, key: str, seg2d: np.ndarray, vol: SparseVolume, band: np.ndarray, sem: np.ndarray,
              inst: np.ndarray, size: int, truncation: float) -> None:
    """Dense arrays under "data", x and y reversed as their files hold them (module docstring)."""
    i, j, k = vol.locations.T
    geometry = np.full((size,) * 3, truncation, np.float32)
    geometry[i, j, k] = vol.distance
    seg3d = np.zeros((2,) + (size,) * 3, np.uint16)
    seg3d[0][i[band], j[band], k[band]] = sem
    seg3d[1][i[band], j[band], k[band]] = inst
    _npz(folder / f"segmap_{key}.mapped.npz", data=seg2d)
    _npz(folder / f"geometry_{key}.npz", data=np.ascontiguousarray(np.flip(geometry, (0, 1))))
    _npz(folder / f"segmentation_{key}.mapped.npz", data=np.ascontiguousarray(np.flip(seg3d, (1, 2))))
    _npz(folder / f"weighting_{key}.npz", data=np.ones((size,) * 3, np.float32))


def run(out: Path, a) -> list[Path]:
    """`export --format panoptic-reconstruction` (exporters.py)."""
    return [export_panoptic_reconstruction(out, a.pan3d_classes, a.pan3d_files)]
