"""Scene + views + config -> the JSON job a Blender worker executes.

Every decision lives here (pass indices, Blender matrices, seeds, file names, which model file Blender
may read), so the bpy script only executes and this code is unit-testable without Blender.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from ..core import openings
from ..core.categories import WINDOW, stuff_class, stuff_pass_index
from ..core.config import RenderConfig
from ..core.conventions import FRONT_TO_BLENDER, blender_camera_matrix, blender_object_matrix
from ..core.objio import count_faces, read_mesh, read_vertices, without_mtllib
from ..core.paths import RawHouse
from ..core.raw_contract import InstanceSpec, Job, ModelSpec, PortalSpec, StuffSpec, ViewSpec
from ..core.scene import Instance, Scene
from ..load.cameras import View
from ..load.textures import image_problem
from .lighting import LAMP_COLOR, lamp_strength, surface_area, view_lighting

INPUTS = "inputs"  # raw/<house>/inputs/: sanitised model copies the worker imports, then deletes (a
# run names its own, JobWriter.inputs, so two writers never delete each other's)


def view_seed(seed: int, house: str, view_index: int) -> int:
    """Deterministic per (global seed, house, view); the same for every pass of a view."""
    h = hashlib.sha256(f"{seed}/{house}/{view_index}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


class ModelRefused(Exception):
    """A 3D-FUTURE model the job will not import (unreadable, too large): its instances are skipped."""


def model_spec(inst: Instance, cfg: RenderConfig, inputs: Path) -> tuple[ModelSpec, str | None]:
    """(what the worker imports for one 3D-FUTURE model, what is wrong with its texture); ModelRefused
    says why a model is not imported. The OBJ is imported from a copy without `mtllib` when it has one,
    so Blender reads nothing outside the model folder."""
    try:
        data = inst.raw_model.read_bytes()
    except OSError as e:
        raise ModelRefused(f"unreadable ({e})") from None
    faces = count_faces(data)
    if faces > cfg.max_model_faces:
        raise ModelRefused(f"has {faces} faces, more than the limit of {cfg.max_model_faces} (--max-model-faces)")
    try:
        read_vertices(inst.raw_model)
    except ValueError as e:  # non-finite or absurd coordinates would be published as its 3D box
        raise ModelRefused(f"has bad geometry ({str(e).removeprefix(f'{inst.raw_model}: ')})") from None
    obj = inst.raw_model
    clean = without_mtllib(data)
    if clean is not None:
        obj = inputs / f"{inst.jid}.obj"
        obj.parent.mkdir(parents=True, exist_ok=True)
        obj.write_bytes(clean)
    problem = image_problem(inst.texture, cfg.max_texture_pixels)
    return ModelSpec(str(obj), "" if problem else str(inst.texture)), problem


def _stuff_specs(scene: Scene, stuff_materials: dict, classes: str) -> list[StuffSpec]:
    """The layout meshes, labelled in the run's class set (doors and windows are stuff only in `extended`,
    every piece of an opening as its opening: docs/openings.md)."""
    c3 = FRONT_TO_BLENDER[:3, :3]
    out = []
    for m in scene.stuff:
        cid = openings.label(m, scene.openings, classes, stuff_class(m.mesh_type, classes))
        spec = StuffSpec(m.uid, m.mesh_type, cid, stuff_pass_index(cid), list(m.color),
                         (m.vertices @ c3.T).round(6).ravel().tolist(), m.faces.ravel().tolist())
        tex = stuff_materials.get(m.uid)
        if tex:
            spec.texture = str(tex["texture"])
            spec.loop_uvs = tex["loop_uvs"].round(5).ravel().tolist()
        elif m.uvs is not None:
            spec.loop_uvs = m.uvs[m.faces.ravel()].round(5).ravel().tolist()
        out.append(spec)
    return out


def _instance_specs(scene: Scene, cfg: RenderConfig, inputs: Path, warnings: list[str]):
    """Models to import once each, and the instances placing them."""
    models: dict[str, ModelSpec] = {}
    refused: dict[str, str] = {}
    instances = []
    for pass_index, inst in enumerate(scene.instances, start=1):
        is_thing = pass_index <= len(scene.things)
        if inst.jid not in models and inst.jid not in refused:
            try:
                models[inst.jid], problem = model_spec(inst, cfg, inputs)
            except ModelRefused as e:
                refused[inst.jid] = str(e)
            else:
                if problem:
                    warnings.append(f"model {inst.jid}: texture.png {problem}; plain colour used")
        if inst.jid in refused:  # an OBJ we cannot or will not read costs its instances only
            warnings.append(f"{inst.instance_key}: model {inst.jid} {refused[inst.jid]}; skipped")
            continue
        try:
            read_vertices(inst.raw_model)
        except (OSError, ValueError, IndexError) as e:
            warnings.append(f"{inst.instance_key}: model {inst.jid} unreadable ({e}); skipped")
            continue
        if cfg.mode.house_light and inst.lamp and not models[inst.jid].emission:
            if why := _light_up(models[inst.jid], inst, cfg):
                warnings.append(why)
        instances.append(InstanceSpec(
            pass_index if is_thing else 0, inst.instance_key, inst.jid, inst.category_id, is_thing,
            inst.object_to_world.tolist(), blender_object_matrix(inst.object_to_world).tolist(),
            f"{inst.jid}/raw_model.obj", str(inst.raw_model)))
    return models, instances


def _light_up(spec: ModelSpec, inst: Instance, cfg: RenderConfig) -> str | None:
    """A lamp's model emits its class's power over its surface (model frame: instances share the model);
    or why it cannot."""
    assert inst.lamp is not None  # only lamps are lit up
    try:
        area = surface_area(*read_mesh(inst.raw_model))
    except (OSError, ValueError) as e:
        return f"{inst.instance_key}: lamp model {inst.jid} has unreadable faces ({e}); it does not emit"
    spec.emission = lamp_strength(inst.lamp, area, cfg.lights().lamp_scale)
    spec.emission_color = list(LAMP_COLOR)
    return None


def _portals(scene: Scene, cfg: RenderConfig) -> list[PortalSpec]:
    """Natural and mixed light: one portal per window that has a room on exactly one side."""
    if not cfg.lights().portals:
        return []
    floors = [m.vertices[m.faces] for m in scene.stuff if m.mesh_type == "Floor"]
    out = []
    for op in scene.openings:
        if op.category_id == WINDOW and (side := openings.room_side(op, floors)):
            m, size = openings.portal(op, side)
            out.append(PortalSpec(blender_object_matrix(m).round(9).tolist(), [round(x, 6) for x in size]))
    return out


def _view_spec(v: View, cfg: RenderConfig, house: str, raw: RawHouse) -> ViewSpec:
    K = v.K(cfg.width, cfg.height)
    seed = view_seed(cfg.seed, house, v.index)
    return ViewSpec(v.index, v.fov_y, v.near, v.far, K.tolist(), v.world_to_camera.tolist(),
                    blender_camera_matrix(v.world_to_camera).tolist(), seed, raw.view_files(v.index),
                    view_lighting(cfg, seed))


def build_job(scene: Scene, views: list[View], cfg: RenderConfig, out_dir: Path,
              stuff_materials: dict | None = None, inputs: str = INPUTS) -> Job:
    """The job spec. `stuff_materials` maps a stuff mesh uid to {"texture": path, "loop_uvs": (3T, 2)};
    `inputs` names the folder of out_dir the model copies go to."""
    warnings: list[str] = []
    models, instances = _instance_specs(scene, cfg, Path(out_dir) / inputs, warnings)
    raw = RawHouse(Path(out_dir))
    return Job(scene.uid, str(out_dir), cfg, _stuff_specs(scene, stuff_materials or {}, cfg.classes), models,
               instances, [_view_spec(v, cfg, scene.uid, raw) for v in views], raw.files(), scene.openings,
               _portals(scene, cfg), warnings)
