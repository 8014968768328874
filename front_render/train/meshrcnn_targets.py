"""Where Mesh R-CNN's own target code puts our things: its voxel and mesh ROI targets against our masks.

For every usable thing of an exported split, Mesh R-CNN's mapper and its `batch_crop_*_within_box`
functions make the targets its losses train on, from the exported box, `K`, `rot_mat` and `trans_mat`.
Each is compared with our amodal mask where Mesh R-CNN's code places it:

- `mesh`: the mesh target in the ROI's [-1, 1]² (x right, y down), at our pixel centres in the box;
- `voxel`: the voxel target's cells as its `verts2voxel` defines them (cell index floor((x'+1)(V-1)/2)
  of the unflipped coordinate, then flipped; a cell holds when any voxel point falls in it) against the
  cells our mask touches; `voxel_vs_mesh`: the same cells against the cells the mesh target touches
  (with the same truncation), which isolates placement from the grid's coarseness;
- `mesh_vs_mask_target`, `voxel_vs_mask_target`: against Mesh R-CNN's own mask target of that size (a
  cruder crop: the box truncated to integers, resized bilinearly, any coverage counts).

Needs detectron2, pytorch3d and Mesh R-CNN (`meshrcnn_adapter.available()`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.paths import Layout
from . import meshrcnn_adapter

V, M, SUB = 24, 28, 32  # Mesh R-CNN's Pix3D voxel side and mask side; samples per cell side (8 misses thin legs)


def target_ious(root: Path, split: str = "train", prefix: str = "targets") -> dict[str, list[float]]:
    out: dict[str, list[float]] = {k: [] for k in ("mesh", "voxel", "voxel_vs_mesh", "mesh_vs_mask_target",
                                                   "voxel_vs_mask_target")}
    for t in targets(Path(root), split, prefix):
        x1, y1, x2, y2 = t["box"]
        us = np.arange(int(np.floor(x1)), int(np.ceil(x2))) + 0.5
        vs = np.arange(int(np.floor(y1)), int(np.ceil(y2))) + 0.5
        ux, uy = np.meshgrid(2 * (us - x1) / (x2 - x1) - 1, 2 * (vs - y1) / (y2 - y1) - 1)
        ours = t["full"][np.ix_(np.floor(vs).astype(int), np.floor(us).astype(int))]
        out["mesh"].append(iou(covered(t["verts"], t["faces"], ux, uy), ours))
        # SUB×SUB samples a voxel cell; flipped column c spans x' in [2(V-1-c)/(V-1) - 1, 2(V-c)/(V-1) - 1)
        xp = 2 * (V - (np.arange(V * SUB) + 0.5) / SUB) / (V - 1) - 1
        unit = -xp  # the ROI coordinate, image axes
        vox = t["voxel"].any(0)
        mask_cells = _cells(_sample(t["full"], x1 + (unit + 1) / 2 * (x2 - x1), y1 + (unit + 1) / 2 * (y2 - y1)))
        # verts2voxel truncates toward zero: what lies up to one cell beyond the box's right (bottom)
        # edge lands in the last column (row), so the mesh is sampled there too
        wide = -(2 * (V - (np.arange((V + 1) * SUB) + 0.5) / SUB) / (V - 1) - 1)
        gx, gy = np.meshgrid(wide, wide)
        fine = covered(t["verts"], t["faces"], gx, gy)
        fine[:, (V - 1) * SUB:V * SUB] |= fine[:, V * SUB:]
        fine[(V - 1) * SUB:V * SUB] |= fine[V * SUB:]
        mesh_cells = _cells(fine[:V * SUB, :V * SUB])
        out["voxel"].append(iou(vox, mask_cells))
        out["voxel_vs_mesh"].append(iou(vox, mesh_cells))
        c = (np.arange(M) + 0.5) / M * 2 - 1
        bx, by = np.meshgrid(c, c)
        out["mesh_vs_mask_target"].append(iou(covered(t["verts"], t["faces"], bx, by), t["mask28"]))
        out["voxel_vs_mask_target"].append(iou(vox, t["mask24"]))
    return out


def targets(root: Path, split: str, prefix: str) -> list[dict]:
    """Per usable thing: Mesh R-CNN's mask targets (M and V), voxel target (V), mesh target, our mask."""
    from meshrcnn.structures.mask import batch_crop_masks_within_box
    from meshrcnn.structures.mesh import MeshInstances, batch_crop_meshes_within_box
    from meshrcnn.structures.voxel import VoxelInstances, batch_crop_voxels_within_box

    meshrcnn_adapter.register(root, prefix=prefix)
    records = meshrcnn_adapter.load(Layout(root).meshrcnn(split, "all"), root)
    name = f"{prefix}_{split}"
    cfg = meshrcnn_adapter.config(name, size=(records[0]["width"], records[0]["height"]))
    mapper = meshrcnn_adapter.mapper(cfg, True, (name,))
    out = []
    for rec in records:
        inst = mapper(dict(rec))["instances"]
        for k in np.flatnonzero(inst.gt_usable.numpy()):
            box, K, m = inst.gt_boxes.tensor[k:k + 1], inst.gt_K[k:k + 1], inst.gt_masks[k:k + 1]
            mesh = batch_crop_meshes_within_box(MeshInstances([inst.gt_meshes.data[k]]), box, K)
            voxel = batch_crop_voxels_within_box(VoxelInstances([inst.gt_voxels.data[k]]), box, K, V)
            out.append({"mask28": batch_crop_masks_within_box(m, box, M)[0].numpy() > 0.5,
                        "mask24": batch_crop_masks_within_box(m, box, V)[0].numpy() > 0.5,
                        "voxel": voxel[0].numpy() > 0, "verts": mesh.verts_list()[0].numpy(),
                        "faces": mesh.faces_list()[0].numpy(), "full": m[0].numpy() > 0.5, "box": box[0].tolist()})
    return out


def covered(verts: np.ndarray, faces: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Which points of the grid (xs, ys: a meshgrid of two axes) a triangle of the ROI-normalised mesh covers
    (its x, y: image axes). Each triangle tests only the grid points inside its bounding box: a real
    3D-FUTURE model (tens of thousands of faces) costs seconds, where testing every point took minutes."""
    xa, ya = xs[0], ys[:, 0]
    ox, oy = np.argsort(xa, kind="stable"), np.argsort(ya, kind="stable")
    sx, sy = xa[ox], ya[oy]
    t = verts[:, :2][faces]  # (F, 3, 2)
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    d = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    x0, x1 = np.searchsorted(sx, t[..., 0].min(1), "left"), np.searchsorted(sx, t[..., 0].max(1), "right")
    y0, y1 = np.searchsorted(sy, t[..., 1].min(1), "left"), np.searchsorted(sy, t[..., 1].max(1), "right")
    out = np.zeros(xs.shape, bool)
    for f in np.flatnonzero((np.abs(d) >= 1e-12) & (x1 > x0) & (y1 > y0)):
        cols, rows = ox[x0[f]:x1[f]], oy[y0[f]:y1[f]]
        px, py = xa[cols][None, :] - t[f, 0, 0], ya[rows][:, None] - t[f, 0, 1]
        w1 = (px * e2[f, 1] - e2[f, 0] * py) / d[f]
        w2 = (e1[f, 0] * py - px * e1[f, 1]) / d[f]
        out[np.ix_(rows, cols)] |= (w1 >= 0) & (w2 >= 0) & (w1 + w2 <= 1)
    return out


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def _sample(full: np.ndarray, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Our mask at continuous image points (pixel i covers [i, i + 1]); outside the image: empty."""
    h, w = full.shape
    out = np.zeros((len(vs), len(us)), bool)
    okc, okr = (us >= 0) & (us < w), (vs >= 0) & (vs < h)
    out[np.ix_(okr, okc)] = full[np.ix_(np.floor(vs[okr]).astype(int), np.floor(us[okc]).astype(int))]
    return out


def _cells(fine: np.ndarray) -> np.ndarray:
    return fine.reshape(V, SUB, V, SUB).any(axis=(1, 3))
