"""validate's `volume` check: an image's frustum grid agrees with its own file, its record, its
annotations and its 2D labels.

The 2D -> 3D rule is the one PAN3D dropped a third of its frames over: every labelled pixel whose point
lies between the depth limits and in a voxel of the frustum lies on a stored surface (its voxel within 1.5 voxels of one: the voxel's centre
is at most 0.87 voxel from the point, the stored distance at most volume.DISTANCE_BOUND, 0.49, off the true one), and
every visible thing with a pixel whose depth lies between the limits has voxels under its own id, in the
grid or not: a grid that cuts the frustum (`--volume-grid pan3d` on a wide camera) fails it, with the share
of the frustum left out.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core import categories, records
from ..core.errors import InputError
from ..core.volume_grid import SparseVolume, frustum_outside, in_frustum, settings_of

if TYPE_CHECKING:
    from .image_context import ImageContext

ON_SURFACE = 1.5  # voxels
RECORD_KEYS = ("file", "grid_to_camera", "voxel_size", "size", "truncation", "depth_range", "voxels", "things")


def check(ctx: ImageContext, c) -> None:
    """The hook validate calls (outputs.py): the depth and panoptic files it compares with are those the
    files check read (unreadable ones are that check's finding)."""
    assert ctx.report is not None
    depth: np.ndarray | None
    ids: np.ndarray | None
    try:
        depth, ids = ctx.read("depth"), ctx.read("panoptic")
    except (OSError, ValueError):
        depth = ids = None
    for pa in ctx.got["panoptic"]:
        check_volume(ctx.ds.root, ctx.image, ctx.things, depth, ids, pa.segments_info, c,
                     ctx.report.classes, ctx.report.unseen_ids)


def check_volume(root: Path, im: records.ImageEntry, anns: list[records.ThingAnnotation], depth: np.ndarray | None,
                 pan_ids: np.ndarray | None, segments: list[records.Segment], c, classes: str,
                 unseen_ids: list[int]) -> None:
    """`c(ok, message)` records one finding; `unseen_ids` collects the ids of things no pixel sees (merge
    gave them ids that must not be any annotation's: validate compares at the end)."""
    rec = im.volume
    if rec is None:
        return
    where = f"image {im.id} volume"
    if not c(isinstance(rec, dict) and all(k in rec for k in RECORD_KEYS), f"{where}: record lacks one of {RECORD_KEYS}"):
        return
    try:
        vol = SparseVolume.load(root / rec["file"], rec["size"])
    except InputError as e:
        c(False, str(e))
        return
    trunc = rec["truncation"]
    c(not len(vol.locations) or int(vol.locations.max()) < rec["size"], f"{rec['file']}: voxels outside the "
      f"{rec['size']}³ grid of the record")
    c(len(vol.distance) == rec["voxels"], f"{rec['file']}: {len(vol.distance)} voxels, the record says {rec['voxels']}")
    c(not len(vol.distance) or float(vol.distance.max()) <= trunc + 0.1,
      f"{rec['file']}: distances beyond the truncation ({trunc} voxels)")
    things = {t["segment_id"]: t for t in rec["things"]}
    held = set(np.unique(vol.segment).tolist()) - {0}
    c(held == set(things), f"{rec['file']}: segments {sorted(held ^ set(things))[:5]} are in the file or the record only")
    for sid, t in things.items():
        wrong = int((vol.semantic[vol.segment == sid] != t["category_id"]).sum())
        c(wrong == 0, f"{rec['file']}: {wrong} voxels of thing {t['id']} do not carry its class {t['category_id']}")
    stuff = set(categories.stuff_ids(classes))
    odd = set(np.unique(vol.semantic[vol.segment == 0]).tolist()) - stuff
    c(not odd, f"{rec['file']}: stuff voxels of classes {sorted(odd)} outside the class set")
    _ids(rec, things, {a.id: a for a in anns}, where, c, unseen_ids)
    if depth is not None and pan_ids is not None:
        _pixels_on_surfaces(im, rec, vol, anns, depth, pan_ids, segments, things, c)


def _ids(rec: dict, things: dict, by_id: dict[int, records.ThingAnnotation], where: str, c,
         unseen_ids: list[int]) -> None:
    for t in things.values():
        if not t["visible"]:
            unseen_ids.append(t["id"])
            continue
        a = by_id.get(t["id"])
        c(a is not None and a.category_id == t["category_id"] and a.jid == t["jid"],
          f"{where}: thing {t['id']} (segment {t['segment_id']}) is not an annotation of the image with its class "
          "and model")
    shown = {t["id"] for t in things.values() if t["visible"]}
    c(len(shown) == sum(t["visible"] for t in things.values()), f"{where}: two things share an id")
    c(rec.get("unseen") != "drop" or len(shown) == len(things),
      f"{where}: built with --volume-unseen drop, yet things no pixel sees have voxels")


def _pixels_on_surfaces(im: records.ImageEntry, rec: dict, vol: SparseVolume, anns: list[records.ThingAnnotation],
                        depth, pan_ids, segments: list[records.Segment], things: dict, c) -> None:
    g2c, size, v = np.asarray(rec["grid_to_camera"], float), rec["size"], rec["voxel_size"]
    window = {s.id for s in segments if s.category_id == categories.WINDOW}  # seen through: not its surface
    labelled = (depth > 0) & (pan_ids != 0) & ~np.isin(pan_ids, list(window))
    rows, cols = np.nonzero(labelled)
    z = depth[rows, cols].astype(np.float64)
    pts = np.column_stack([cols * z, rows * z, z]) @ np.linalg.inv(np.asarray(im.K, float)).T
    ijk = np.floor((pts - g2c[:3, 3]) / v + 0.5).astype(np.int64)
    lo, hi = rec["depth_range"]
    inside = np.all((ijk >= 0) & (ijk < size), 1) & (z >= lo) & (z <= hi)  # only geometry in the frustum counts
    # and the voxel's centre in the frustum: only those are stored
    inside &= in_frustum(ijk * v + g2c[:3, 3], np.asarray(im.K, float), im.width, im.height, settings_of(rec))
    flat = np.ravel_multi_index(tuple(ijk[inside].T), (size,) * 3)
    stored = np.ravel_multi_index(tuple(vol.locations.T), (size,) * 3)  # ascending (C order)
    pos = np.clip(np.searchsorted(stored, flat), 0, max(len(stored) - 1, 0))
    found = (stored[pos] == flat) if len(stored) else np.zeros(len(flat), bool)
    far = int((~found | (vol.distance[pos] > ON_SURFACE)).sum()) if len(stored) else len(flat)
    c(far == 0, f"{rec['file']}: {far} of {len(flat)} labelled pixels inside the grid are not within {ON_SURFACE} "
      "voxels of a stored surface")
    by_segment = {s.instance_id: s.id for s in segments if s.instance_id is not None}
    seen = {t["id"] for t in things.values() if t["visible"]}
    in_depth = (z >= lo + v) & (z <= hi - v)  # a voxel inside the limits: its centre is in the frustum too
    shown = set(np.unique(pan_ids[rows[in_depth], cols[in_depth]]).tolist())
    missing = [a.id for a in anns if by_segment.get(a.id) in shown and a.id not in seen]
    out = frustum_outside(im.K, im.width, im.height, settings_of(rec))
    c(not missing, f"{rec['file']}: visible things {missing[:5]} have pixels between the depth limits but no "
      f"voxels (the grid leaves {out:.0%} of the frustum out; --volume-grid fit holds it all)")
    c(abs(rec.get("frustum_outside", out) - out) < 1e-3,
      f"{rec['file']}: the record says {rec.get('frustum_outside')} of the frustum is outside the grid, it is {out:.4f}")
