"""A render worker without Blender, for the pure tier: it serves houses like `render_house.py --serve FD`
(a "JOB<TAB>LOG" line per house on stdin, "ok|failed <rss>" back on FD) and writes exactly the raw files of
the worker contract (docs/raw_contract.md): per view a beauty EXR (`Combined`) and an id pass (`Depth`,
`Object Index`, and `Normal` / `Diffuse Color` when the config asks), then meta.json and RENDERED.

The id pass is an Embree ray cast through the pixel centres of every triangle the job holds (the stuff
meshes and the placed models, clipped at `near` like Blender's camera), each labelled with the pass
index the job gives it; the beauty render is a flat shading of the same hits. So post, merge, validate
and evaluate run on raw files they cannot tell from Blender's, with nothing rendered.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import traceback
from pathlib import Path

import numpy as np
import OpenEXR

from front_render.core.conventions import FRONT_TO_BLENDER
from front_render.core.objio import read_mesh
from front_render.core.raw_contract import Job, RenderedHouse, Timing, done_record, file_record
from front_render.core.raycast import RayScene, pixel_rays

MISS_DEPTH = 1e10  # what Blender's Z pass holds where a ray hits nothing


def _triangles(job: Job) -> tuple[np.ndarray, np.ndarray]:
    """Every triangle of the house in the world frame, and the pass index of each."""
    c3 = FRONT_TO_BLENDER[:3, :3]
    tris, labels = [], []
    for m in job.stuff:
        v = np.asarray(m.vertices, dtype=np.float64).reshape(-1, 3) @ c3  # Blender -> world
        t = v[np.asarray(m.faces, dtype=np.int64).reshape(-1, 3)]
        tris.append(t)
        labels.append(np.full(len(t), m.pass_index))
    for inst in job.instances:
        v, f = read_mesh(Path(job.future_root) / inst.model)
        o2w = np.asarray(inst.object_to_world)
        w = v @ o2w[:3, :3].T + o2w[:3, 3]
        tris.append(w[f])
        labels.append(np.full(len(f), inst.pass_index))
    return np.concatenate(tris), np.concatenate(labels)


def _write_exr(path: Path, channels: dict[str, np.ndarray]) -> None:
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(hdr, {f"ViewLayer.{k}": np.ascontiguousarray(a) for k, a in channels.items()}) as f:
        f.write(str(path))


def _view(scene: RayScene, tris: np.ndarray, labels: np.ndarray, v, W: int, H: int, normals: bool = False,
          albedo: bool = False) -> tuple[dict, dict]:
    o, d = pixel_rays(np.array(v.K), np.array(v.world_to_camera), W, H)  # a hit at t: planar depth t
    t, tri = scene.first_hits(o + v.near * d, d)
    z = v.near + t
    hit = (tri >= 0) & (z < v.far)
    index = np.where(hit, labels[np.maximum(tri, 0)], 0).astype(np.float32)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    cos = np.abs(np.einsum("ij,ij->i", n[np.maximum(tri, 0)], d / np.linalg.norm(d, axis=1, keepdims=True)))
    tint = ((index[:, None] * np.array([0.37, 0.61, 0.83])) % 1.0) * 0.6 + 0.2
    rgb = np.where(hit[:, None], tint * (0.25 + 0.75 * cos[:, None]), 0.05).astype(np.float32)
    beauty = {f"Combined.{c}": rgb[:, i].reshape(H, W) for i, c in enumerate("RGB")}
    beauty["Combined.A"] = np.ones((H, W), np.float32)
    ids = {"Depth.Z": np.where(hit, z, MISS_DEPTH).astype(np.float32).reshape(H, W),
           "Object Index.X": index.reshape(H, W)}
    if normals:  # Cycles' Normal pass: world (Blender frame) normals turned to face the ray, 0 on a miss
        facing = n[np.maximum(tri, 0)] * -np.sign(np.einsum("ij,ij->i", n[np.maximum(tri, 0)], d))[:, None]
        world = np.where(hit[:, None], facing @ FRONT_TO_BLENDER[:3, :3].T, 0.0).astype(np.float32)
        ids |= {f"Normal.{c}": world[:, i].reshape(H, W) for i, c in enumerate("XYZ")}
    if albedo:  # the Diffuse Color pass: the flat tint, linear, 0 on a miss
        ids |= {f"Diffuse Color.{c}": np.where(hit, tint[:, i], 0.0).astype(np.float32).reshape(H, W)
                for i, c in enumerate("RGB")}
    return beauty, ids


def render(job_path: Path) -> None:
    job = Job.load(job_path)
    out, cfg = Path(job.out_dir), job.config
    tris, labels = _triangles(job)
    scene = RayScene(tris)
    for v in job.views:
        beauty, ids = _view(scene, tris, labels, v, cfg.width, cfg.height, cfg.normals, cfg.albedo)
        _write_exr(out / v.files[0], beauty)
        _write_exr(out / v.files[1], ids)
    meta = RenderedHouse(job.house, cfg, "fake worker (tests/fake_worker.py)", job.future_root, job.views,
                         job.instances, Timing(), list(job.warnings), job.loader_warnings)
    (out / job.files.meta).write_text(json.dumps(meta.to_dict()))
    names = [job.files.meta, job.files.job] + [n for v in job.views for n in v.files]
    (out / job.files.done).write_text(json.dumps(done_record(job, {n: file_record(out / n) for n in names})))


def serve(status_fd: int) -> None:
    status = os.fdopen(status_fd, "w", buffering=1)
    for line in sys.stdin:
        job_path, log_path = line.rstrip("\n").split("\t")
        with open(log_path, "w") as log:
            try:
                render(Path(job_path))
                ok = "ok"
            except Exception:
                log.write(traceback.format_exc())
                ok = "failed"
        status.write(f"{ok} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}\n")


if __name__ == "__main__":
    serve(int(sys.argv[-1]))
