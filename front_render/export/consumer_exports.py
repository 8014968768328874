"""Consumer exports derived from the dataset: Mesh R-CNN's Pix3D-style JSON and the COCOA file of the
de-occlusion code (docs/output_contract.md, exports)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import io as sio
from scipy import ndimage

from ..core import categories, derived, masks, objio, records
from ..core.atomic import atomic_path, write_json
from ..core.errors import InputError, UsageError
from ..core.image_files import save_gray
from ..core.jsonio import read_json
from ..core.paths import SPLITS, Layout, by_image

# OpenCV camera (x right, y down, z forward) -> Mesh R-CNN / Pix3D camera (x left, y up, z forward)
CV_TO_P3D = np.diag([-1.0, -1.0, 1.0])


def normalisation(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre c (AABB centre) and scale s = 2 * max |v - c|: model.obj = (v - c) / s."""
    c = (vertices.min(0) + vertices.max(0)) / 2
    return c, float(2 * np.linalg.norm(vertices - c, axis=1).max())


MAT_HEADER = b"MATLAB 5.0 MAT-file, written by front-render".ljust(116, b"\0")  # the header's text field
VOXELS = 128  # Pix3D's own voxel.mat resolution (at 64 the voxel targets already sit less well: 0.968)


def write_model(raw: Path, folder: Path, voxels: int = VOXELS) -> None:
    """models/<jid>/model.obj (normalised) and voxel.mat in the frame Mesh R-CNN's read_voxel expects;
    kept while source.json still describes the raw model and the voxel size (an edited model, another
    3D-FUTURE root or another resolution makes them again)."""
    st = raw.stat()
    source = {"raw": str(raw.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns, "voxels": voxels}
    try:
        if all((folder / n).is_file() for n in ("model.obj", "voxel.mat")) and \
                read_json(folder / "source.json") == source:
            return
    except InputError:
        pass
    v, t = objio.read_mesh(raw)
    c, s = normalisation(v)
    vn = (v - c) / s
    with atomic_path(folder / "model.obj") as tmp:
        with open(tmp, "w") as f:
            f.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vn)
            f.writelines(f"f {a + 1} {b + 1} {cc + 1}\n" for a, b, cc in t)
    grid = voxelize(vn, t, voxels)
    with atomic_path(folder / "voxel.mat") as tmp:
        sio.savemat(tmp, {"voxel": np.rot90(grid, k=1, axes=(1, 2))})
        with open(tmp, "r+b") as f:  # scipy writes the time into the header text: the same model, other bytes
            f.write(MAT_HEADER)
    write_json(folder / "source.json", source)


def voxelize(v: np.ndarray, t: np.ndarray, voxels: int) -> np.ndarray:
    """Solid occupancy G[i, j, k] at increasing x, y, z, `voxels` cells along the longest axis (cell
    centres at min + index · pitch): the surface, sampled on a barycentric lattice finer than half a cell,
    with its enclosed holes filled. 10-30x faster than trimesh's voxelized().fill() at 128³ on the sample
    models (0.4-1.7 s against 5.6-16 s, measured on a loaded 2-core machine)."""
    lo = v.min(0)
    pitch = float((v.max(0) - lo).max()) / (voxels - 1)
    tri = v[t]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(1)
    steps = np.maximum(1, np.ceil(2 * longest / pitch)).astype(int)
    idx = [np.round((tri[:, 0] - lo) / pitch).astype(int)]
    for n in np.unique(steps):
        sel = tri[steps == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        w1, w2 = i[keep] / n, j[keep] / n
        pts = sel[:, None, 0] + w1[None, :, None] * (sel[:, None, 1] - sel[:, None, 0]) \
            + w2[None, :, None] * (sel[:, None, 2] - sel[:, None, 0])
        idx.append(np.round((pts.reshape(-1, 3) - lo) / pitch).astype(int))
    cells = np.concatenate(idx)
    grid = np.zeros(cells.max(0) + 1, bool)
    grid[tuple(cells.T)] = True
    return ndimage.binary_fill_holes(grid).astype(np.uint8)


def meshrcnn_pose(object_to_camera: np.ndarray, centre: np.ndarray, scale: float,
                  f: float) -> tuple[np.ndarray, np.ndarray]:
    """rot_mat, trans_mat mapping normalised-model vertices to the Pix3D camera: cam = R v + t.

    Mesh R-CNN's ROI targets (`box2D_to_cuboid3D`) read a box corner u as X = (W - 1 - u - W/2) Z / f in
    a +X left, +Y up camera, while our pixel corners sit at u = f X_cv / Z + W/2 (centres at integers,
    cx = (W-1)/2). Subtracting Z/f from X and Y in the Pix3D frame moves its reading by exactly one
    pixel onto ours; `rot_mat` is a general linear map there, so the fold costs nothing and its voxel
    and mesh targets land on our masks. It is exact at the exported resolution without flips (the
    adapter's config trains at that size and turns flipping off)."""
    denorm = np.eye(4)
    denorm[:3, :3] *= scale
    denorm[:3, 3] = centre
    m = object_to_camera @ denorm
    A = one_pixel(f) @ CV_TO_P3D
    return A @ m[:3, :3], A @ m[:3, 3]


def one_pixel(f: float) -> np.ndarray:
    """The Pix3D-frame shear that moves Mesh R-CNN's box reading by one pixel in x and y."""
    return np.array([[1.0, 0.0, -1.0 / f], [0.0, 1.0, -1.0 / f], [0.0, 0.0, 1.0]])


def _meshrcnn_annotation(ds: Layout, split: str, a: dict, im: dict, future: Path, masks_from: str) -> dict:
    """`a` is the amodal record (it carries the visible mask too); boxes and mask PNG follow `masks_from`."""
    stem = Path(im["file_name"]).stem
    raw = Path(future) / a["model"]
    write_model(raw, ds.models_root / a["jid"])
    c, s = normalisation(objio.read_vertices(raw))
    f = float(im["K"][0][0])
    R, t = meshrcnn_pose(np.array(a["object_to_camera"]), c, s, f)
    mask = masks.decode(a["segmentation"] if masks_from == "amodal" else a["visible_mask"])
    mask_path = ds.masks_root / split / f"{stem}_{a['id']:07d}_{masks_from}.png"
    mask_rel = mask_path.relative_to(ds.root).as_posix()
    save_gray(mask.astype(np.uint8) * 255, mask_path)
    return {"id": a["id"], "image_id": a["image_id"], "category_id": a["category_id"], "iscrowd": a["iscrowd"],
            "area": int(mask.sum()), "bbox": masks.bbox(mask), "segmentation": mask_rel,
            "model": f"models/{a['jid']}/model.obj", "voxel": f"models/{a['jid']}/voxel.mat",
            "K": [f, im["width"] / 2, im["height"] / 2], "rot_mat": R.tolist(), "trans_mat": t.tolist(),
            "instance_id": a["id"], "jid": a["jid"], "boundary": a["boundary"], "valid_3d": a["valid_3d"],
            "usable": records.usable_for_shape(a)}


MESHRCNN_MASKS = ("amodal", "modal")


def export_meshrcnn(out: Path, future: Path, masks_from: str = "amodal") -> list[Path]:
    """Per split: `meshrcnn_<split>_all.json` with every visible thing and its `usable` flag (the seed's
    indicator: what the adapter's shape losses see), `meshrcnn_<split>.json` with only the usable ones
    (for Mesh R-CNN's stock trainer), and `_eval1.json` with one image entry per usable thing, since
    Mesh R-CNN's Pix3D evaluator asserts one annotation per image. Boxes and masks are amodal by default
    (the seed trains on amodal masks, and Mesh R-CNN crops its shape targets to the box it is given)."""
    if masks_from not in MESHRCNN_MASKS:
        raise ValueError(f"masks_from must be one of {MESHRCNN_MASKS}")
    ds = Layout.pinned(out)
    with derived.writing(ds, ds.masks_root) as w:
        written = _meshrcnn_files(ds, future, masks_from)
        w.record = {"masks": masks_from}
    return written


def _meshrcnn_files(ds: Layout, future: Path, masks_from: str) -> list[Path]:
    cats = [{"id": c.id, "name": c.name} for c in categories.CATEGORIES if c.isthing]
    info = {"masks": masks_from, "camera": "Pix3D (+X left, +Y up); K = [f, W/2, H/2]; exact for "
            "box2D_to_cuboid3D at this resolution, no flips", "voxels": VOXELS}
    written = []
    for split in SPLITS:
        src = ds.load("amodal", split)
        images = {im["id"]: im for im in src["images"]}
        anns = [_meshrcnn_annotation(ds, split, a, images[a["image_id"]], future, masks_from)
                for a in src["annotations"]]
        usable = [a for a in anns if a["usable"]]
        imgs = [{"id": im["id"], "file_name": f"images/{split}/{im['file_name']}", "width": im["width"],
                 "height": im["height"], "focal": im["K"][0][0]} for im in src["images"]]
        by_id = {im["id"]: im for im in imgs}
        eval_imgs, eval_anns = [], []
        for k, a in enumerate(usable, start=1):  # new image ids, same file: one annotation each
            eval_imgs.append(by_id[a["image_id"]] | {"id": k, "source_image_id": a["image_id"]})
            eval_anns.append(a | {"image_id": k})
        for kind, (im_list, ann_list) in {"train": (imgs, usable), "all": (imgs, anns),
                                          "eval1": (eval_imgs, eval_anns)}.items():
            p = ds.meshrcnn(split, kind)
            write_json(p, {"info": info, "images": im_list, "annotations": ann_list, "categories": cats})
            written.append(p)
    return written


def run_meshrcnn(out: Path, a) -> list[Path]:
    """`export --format meshrcnn` (exporters.py)."""
    future = Layout(out).future_root(a.future)
    if future is None:
        raise UsageError(f"{out}: no 3D-FUTURE root recorded in dataset_info.json; pass --future")
    return export_meshrcnn(out, future, a.masks)


def run_cocoa(out: Path, a) -> list[Path]:
    return export_cocoa(out)


def outer_polygon(mask: np.ndarray) -> list[float]:
    """One flat polygon [x1, y1, ...] around the largest component (holes filled), at pixel corners."""
    lab, n = ndimage.label(ndimage.binary_fill_holes(mask))
    if n == 0:
        return []
    sizes = ndimage.sum(np.ones_like(lab), lab, index=range(1, n + 1))
    comp = lab == (int(np.argmax(sizes)) + 1)
    # walk the boundary between the component and the rest along pixel edges (a closed lattice path)
    p = np.pad(comp, 1)
    edges = {}
    h, w = p.shape
    for y in range(1, h - 1):
        for x in range(1, w - 1):
            if not p[y, x]:
                continue
            # directed edges with the component on the left-hand side (corners in padded coordinates)
            if not p[y - 1, x]:
                edges[(x + 1, y)] = (x, y)
            if not p[y + 1, x]:
                edges[(x, y + 1)] = (x + 1, y + 1)
            if not p[y, x - 1]:
                edges[(x, y)] = (x, y + 1)
            if not p[y, x + 1]:
                edges[(x + 1, y + 1)] = (x + 1, y)
    start = min(edges, key=lambda q: (q[1], q[0]))
    path, cur = [start], edges[start]
    while cur != start and len(path) <= len(edges):
        path.append(cur)
        cur = edges[cur]
    pts = [q for i, q in enumerate(path) if _turns(path, i)]
    return [float(c) for q in pts for c in (q[0] - 1, q[1] - 1)]


def _turns(path, i) -> bool:
    a, b, c = path[i - 1], path[i], path[(i + 1) % len(path)]
    return (b[0] - a[0], b[1] - a[1]) != (c[0] - b[0], c[1] - b[1])


def occlusion_order(regs: list[dict]) -> list[tuple[int, int]]:
    """(i, j) pairs, i occludes j, as a strict order: the de-occlusion code keeps one pairwise order
    matrix, so a mutual pair (a chair under a table that also hides the table's leg) is decided by the
    overlap each way (visible of one over invisible of the other), then by depth (nearer occludes)."""
    vis = [masks.decode(a["visible_mask"]) for a in regs]
    inv = [masks.decode(a["invisible_mask"]) for a in regs]
    out = []
    for i in range(len(regs)):
        for j in range(i + 1, len(regs)):
            ij, ji = int((vis[i] & inv[j]).sum()), int((vis[j] & inv[i]).sum())
            if ij == ji == 0:
                continue
            if ij > ji or (ij == ji and regs[i]["z_center"] <= regs[j]["z_center"]):
                out.append((i, j))
            else:
                out.append((j, i))
    return sorted(out)


def export_cocoa(out: Path) -> list[Path]:
    ds = Layout.pinned(out)
    written = []
    for split in SPLITS:
        src = ds.load("amodal", split)
        by_img = by_image(src["annotations"])
        images, anns = [], []
        for im in src["images"]:
            regs = sorted(by_img.get(im["id"], []), key=lambda a: a["z_center"])
            if not regs:
                continue
            pairs = [f"{i + 1}-{j + 1}" for i, j in occlusion_order(regs)]
            regions = []
            for k, a in enumerate(regs):
                r = {"name": categories.BY_ID[a["category_id"]].name, "order": k + 1, "isStuff": 0,
                     "area": a["area"], "occlude_rate": a["occlude_rate"],
                     "segmentation": outer_polygon(masks.decode(a["segmentation"])),
                     "visible_mask": a["visible_mask"], "instance_id": a["id"], "category_id": a["category_id"],
                     "amodal_mask": a["segmentation"]}
                if a["occlude_rate"] > 0:
                    r["invisible_mask"] = a["invisible_mask"]
                regions.append(r)
            images.append({"id": im["id"], "file_name": im["file_name"], "width": im["width"], "height": im["height"]})
            anns.append({"id": im["id"], "image_id": im["id"], "size": len(regions), "regions": regions,
                         "depth_constraint": ",".join(pairs)})
        p = ds.annotations("cocoa", split)
        write_json(p, {"images": images, "annotations": anns})
        written.append(p)
    return written
