"""`front-render export-3d`: one GLB per image in the camera frame (OpenCV axes) — visible stuff as a
point cloud coloured by class, every thing's model placed by its object_to_camera."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from ..core import categories, derived, objio
from ..core.atomic import write_bytes
from ..core.conventions import transform_points
from ..core.errors import UsageError
from ..core.exrio import read_depth
from ..core.lock import OutLock
from ..core.paths import SPLITS, Layout, by_image


def backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    z = depth
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=-1)


def image_scene(ds: Layout, split: str, image: dict, anns: list[dict], future: Path) -> trimesh.Scene:
    K = np.array(image["K"])
    depth = read_depth(ds.root / image["depth_file"])
    stuff = np.array(Image.open(ds.path("panoptic_stuff", split, Path(image["file_name"]).stem)))
    scene = trimesh.Scene()
    pts = backproject(depth, K)
    stuff_ids = categories.stuff_ids("extended")  # panoptic_stuff value k is stuff_ids[k - 1] in every class set
    sel = (depth > 0) & (stuff >= 1) & (stuff <= len(stuff_ids))
    if sel.any():
        colors = np.array([categories.BY_ID[stuff_ids[s - 1]].color + (255,) for s in stuff[sel]], np.uint8)
        scene.add_geometry(trimesh.PointCloud(pts[sel], colors=colors), geom_name="stuff")
    for a in anns:
        v, t = objio.read_mesh(Path(future) / a["model"])
        mesh = trimesh.Trimesh(transform_points(np.array(a["object_to_camera"]), v), t, process=False)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=categories.BY_ID[a["category_id"]].color + (255,))
        scene.add_geometry(mesh, geom_name=f"instance_{a['id']}")
    return scene


def export_3d(out: Path, image_ids: set[int] | None = None, future: Path | None = None) -> list[Path]:
    with OutLock(out, export=True):
        ds = Layout.pinned(out)
        future = ds.future_root(future)
        if future is None:
            raise UsageError(f"{ds.dataset_info}: no 3D-FUTURE root recorded; pass --future")
        with derived.writing(ds, ds.export3d_root):
            return _scenes(ds, image_ids, future)


def _scenes(ds: Layout, image_ids: set[int] | None, future: Path) -> list[Path]:
    written = []
    for split in SPLITS:
        d = ds.load("instances", split)
        by_img = by_image(d["annotations"])
        for im in d["images"]:
            if image_ids is not None and im["id"] not in image_ids:
                continue
            p = ds.export3d_root / split / f"{Path(im['file_name']).stem}.glb"
            write_bytes(p, image_scene(ds, split, im, by_img.get(im["id"], []), future).export(file_type="glb"))
            written.append(p)
    return written
