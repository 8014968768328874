"""Scene + views + config -> the JSON job a Blender worker executes.

Every decision lives here (pass indices, which objects share an amodal pass, Blender matrices), so the
bpy script only executes and this code is unit-testable without Blender.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from .cameras import View
from .categories import stuff_pass_index
from .config import RenderConfig
from .conventions import FRONT_TO_BLENDER, blender_camera_matrix, blender_object_matrix, transform_points
from .objio import bounds, box_corners, count_faces, without_mtllib
from .paths import RawHouse
from .raw_contract import InstanceSpec, Job, ModelSpec, StuffSpec, ViewSpec
from .scene import Instance, Scene
from .textures import image_problem

INPUTS = "inputs"  # raw/<house>/inputs/: sanitised model copies the worker imports, then deletes

LAMPS = (33, 34)  # Pendant Lamp, Ceiling Lamp


def view_seed(seed: int, house: str, view_index: int) -> int:
    """Deterministic per (global seed, house, view); the same for every pass of a view."""
    h = hashlib.sha256(f"{seed}/{house}/{view_index}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


def projected_box(corners_world: np.ndarray, w2c: np.ndarray, K: np.ndarray, w: int, h: int, near: float):
    """Conservative pixel box [x0, y0, x1, y1] of a world-space box, None when it is off-screen."""
    pc = transform_points(w2c, corners_world)
    if np.all(pc[:, 2] <= near):
        return None
    if np.any(pc[:, 2] <= near):
        return [0.0, 0.0, float(w), float(h)]  # straddles the near plane: assume it may cover anything
    uv = (pc @ K.T)[:, :2] / pc[:, 2:3]
    x0, y0 = uv.min(0) - 1.0
    x1, y1 = uv.max(0) + 1.0
    if x1 < 0 or y1 < 0 or x0 > w or y0 > h:
        return None
    return [max(x0, 0.0), max(y0, 0.0), min(x1, float(w)), min(y1, float(h))]


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def amodal_groups(boxes: dict[int, list[float]]) -> list[list[int]]:
    """Greedy colouring: things whose projected boxes don't overlap share one amodal pass. A ray inside
    one box cannot hit another member, so each member's silhouette is exact."""
    order = sorted(boxes, key=lambda i: -(boxes[i][2] - boxes[i][0]) * (boxes[i][3] - boxes[i][1]))
    groups: list[list[int]] = []
    for i in order:
        for g in groups:
            if not any(_overlap(boxes[i], boxes[j]) for j in g):
                g.append(i)
                break
        else:
            groups.append([i])
    return [sorted(g) for g in groups]


def model_spec(inst: Instance, cfg: RenderConfig, out_dir: Path) -> tuple[ModelSpec, str | None] | str:
    """(what the worker imports for one 3D-FUTURE model, what is wrong with its texture), or why the
    model is refused. The OBJ is imported from a copy without `mtllib` when it has one, so Blender reads
    nothing outside the model folder."""
    try:
        data = inst.raw_model.read_bytes()
    except OSError as e:
        return f"unreadable ({e})"
    faces = count_faces(data)
    if faces > cfg.max_model_faces:
        return f"has {faces} faces, more than the limit of {cfg.max_model_faces} (--max-model-faces)"
    obj = inst.raw_model
    clean = without_mtllib(data)
    if clean is not None:
        obj = out_dir / INPUTS / f"{inst.jid}.obj"
        obj.parent.mkdir(parents=True, exist_ok=True)
        obj.write_bytes(clean)
    problem = image_problem(inst.texture, cfg.max_texture_pixels)
    return ModelSpec(str(obj), "" if problem else str(inst.texture)), problem


def _stuff_specs(scene: Scene, stuff_materials: dict) -> list[StuffSpec]:
    c3 = FRONT_TO_BLENDER[:3, :3]
    out = []
    for m in scene.stuff:
        spec = StuffSpec(m.uid, m.mesh_type, m.category_id, stuff_pass_index(m.category_id), list(m.color),
                         (m.vertices @ c3.T).round(6).ravel().tolist(), m.faces.ravel().tolist())
        tex = stuff_materials.get(m.uid)
        if tex:
            spec.texture = str(tex["texture"])
            spec.loop_uvs = tex["loop_uvs"].round(5).ravel().tolist()
        elif m.uvs is not None:
            spec.loop_uvs = m.uvs[m.faces.ravel()].round(5).ravel().tolist()
        out.append(spec)
    return out


def _instance_specs(scene: Scene, cfg: RenderConfig, out_dir: Path, warnings: list[str]):
    """Models to import once each, the instances placing them, and each instance's world box corners."""
    models: dict[str, ModelSpec] = {}
    refused: dict[str, str] = {}
    instances, corners = [], {}
    for pass_index, inst in enumerate(scene.instances, start=1):
        is_thing = pass_index <= len(scene.things)
        if inst.jid not in models and inst.jid not in refused:
            spec = model_spec(inst, cfg, out_dir)
            if isinstance(spec, str):
                refused[inst.jid] = spec
            else:
                models[inst.jid], problem = spec
                if problem:
                    warnings.append(f"model {inst.jid}: texture.png {problem}; plain colour used")
        if inst.jid in refused:  # an OBJ we cannot or will not read costs its instances only
            warnings.append(f"{inst.instance_key}: model {inst.jid} {refused[inst.jid]}; skipped")
            continue
        try:
            lo, hi = bounds(inst.raw_model)
        except (OSError, ValueError, IndexError) as e:
            warnings.append(f"{inst.instance_key}: model {inst.jid} unreadable ({e}); skipped")
            continue
        if cfg.emissive_lamps and inst.category_id in LAMPS:
            models[inst.jid].emission = cfg.lamp_strength
        corners[pass_index] = transform_points(inst.object_to_world, box_corners(lo, hi))
        instances.append(InstanceSpec(
            pass_index if is_thing else 0, inst.instance_key, inst.jid, inst.category_id, is_thing,
            inst.object_to_world.tolist(), blender_object_matrix(inst.object_to_world).tolist(),
            f"{inst.jid}/raw_model.obj", str(inst.raw_model)))
    return models, instances, corners


def _view_spec(v: View, cfg: RenderConfig, house: str, things: list[InstanceSpec], corners: dict,
               raw: RawHouse) -> ViewSpec:
    K = v.K(cfg.width, cfg.height)
    boxes = {}
    for inst in things:
        b = projected_box(corners[inst.pass_index], v.world_to_camera, K, cfg.width, cfg.height, v.near)
        if b is not None:
            boxes[inst.pass_index] = b
    groups = amodal_groups(boxes)
    return ViewSpec(v.index, v.fov_y, v.near, v.far, K.tolist(), v.world_to_camera.tolist(),
                    blender_camera_matrix(v.world_to_camera).tolist(), view_seed(cfg.seed, house, v.index),
                    groups, raw.view_files(v.index, len(groups)))


def build_job(scene: Scene, views: list[View], cfg: RenderConfig, out_dir: Path,
              stuff_materials: dict | None = None) -> Job:
    """The job spec. `stuff_materials` maps a stuff mesh uid to {"texture": path, "loop_uvs": (3T, 2)}."""
    warnings: list[str] = []
    models, instances, corners = _instance_specs(scene, cfg, Path(out_dir), warnings)
    raw = RawHouse(Path(out_dir))
    things = [i for i in instances if i.thing]
    return Job(scene.uid, str(out_dir), cfg.as_dict(), _stuff_specs(scene, stuff_materials or {}), models,
               instances, [_view_spec(v, cfg, scene.uid, things, corners, raw) for v in views], warnings,
               meta_file=raw.meta.name, done_file=raw.done.name)
