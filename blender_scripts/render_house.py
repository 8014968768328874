"""Runs under bpy: executes job specs written by front_render.render.jobspec.

Thin on purpose: every decision (pass indices, matrices, seeds, lights) is in the job.
Writes raw/<house>/beauty_<k>.exr and ids_<k>.exr (the id pass), meta.json, then RENDERED last (the parent
checks them and certifies the house as DONE).
Usage: python render_house.py JOB.json        one house
       python render_house.py --list-gpus     the GPUs Cycles would use (GPUS:name,name)
       python render_house.py --serve FD      house after house: "JOB<TAB>LOG" lines on stdin, one
                                              status line per house on file descriptor FD
"""

import json
import math
import os
import resource
import sys
import time
import traceback
from pathlib import Path

import bpy
from mathutils import Matrix, Vector

from front_render.core.config import RenderConfig
from front_render.core.raw_contract import (
    PROGRESS_MARKER,
    Job,
    RenderedHouse,
    Timing,
    ViewSpec,
    done_record,
    file_record,
)


def say(msg):
    sys.stdout.write(f"front-render: {msg}\n")
    sys.stdout.flush()


def gpu_devices():
    """(backend, its devices) of the first of OptiX, CUDA, HIP that Cycles finds, with only those in use;
    ("", []) on a machine without one. `render_house.py --list-gpus` prints them (tests ask it)."""
    prefs = bpy.context.preferences.addons["cycles"].preferences
    for backend in ("OPTIX", "CUDA", "HIP"):
        try:
            prefs.compute_device_type = backend
            prefs.get_devices()
            devs = [d for d in prefs.devices if d.type == backend]
        except (TypeError, ValueError):
            devs = []
        if devs:
            for d in prefs.devices:
                d.use = False
            return backend, devs
    return "", []


def setup_scene(cfg: RenderConfig, warnings: list[str]):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    cy = sc.cycles
    cy.device = "CPU"
    if cfg.device == "gpu":
        backend, devices = gpu_devices()
        if devices:
            for d in devices:
                d.use = True
            cy.device = "GPU"
            say(f"device {backend}")
        else:
            warnings.append("gpu requested but no OptiX/CUDA/HIP device found; rendering on the CPU")
    cy.sampling_pattern = "TABULATED_SOBOL"  # filter width, samples and passes: set per pass (Passes)
    cy.max_bounces = cfg.max_bounces
    cy.diffuse_bounces = cfg.diffuse_bounces
    cy.glossy_bounces = cfg.glossy_bounces
    cy.transmission_bounces = cfg.transmission_bounces
    cy.transparent_max_bounces = 4
    cy.volume_bounces = 0
    cy.caustics_reflective = cy.caustics_refractive = False
    cy.denoiser = cfg.denoiser
    cy.denoising_prefilter = cfg.denoise_prefilter
    cy.denoising_quality = cfg.denoise_quality
    cy.use_light_tree = cfg.light_tree
    cy.use_guiding = cfg.path_guiding
    cy.sample_clamp_indirect = cfg.clamp_indirect
    sc.render.use_persistent_data = True
    sc.render.resolution_x, sc.render.resolution_y = cfg.width, cfg.height
    sc.render.resolution_percentage = 100
    if cfg.threads:
        sc.render.threads_mode = "FIXED"
        sc.render.threads = cfg.threads
    sc.view_settings.view_transform = "Standard"
    sc.view_settings.look = "None"
    st = sc.render.image_settings
    st.media_type = "MULTI_LAYER_IMAGE"
    st.color_depth = "16"  # half-float RGB; Blender keeps Depth and Object Index float32 regardless
    st.exr_codec = "ZIP"  # per pass (Passes)
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (1, 1, 1, 1)
    sc.world = world
    return sc


def principled(name, color=(0.8, 0.8, 0.8), texture=None, warnings=None, emission=0.0, emission_color=None):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.7
    if emission:
        bsdf.inputs["Emission Color"].default_value = (*(emission_color or color), 1.0)
        bsdf.inputs["Emission Strength"].default_value = emission
    if texture:
        try:
            img = bpy.data.images.load(texture, check_existing=True)
            if img.size[0] == 0:  # Blender loads lazily and would render an undecodable file magenta
                raise RuntimeError("Blender cannot decode it")
            tex = nt.nodes.new("ShaderNodeTexImage")
            tex.image = img
            nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
            if emission and not emission_color:
                nt.links.new(tex.outputs["Color"], bsdf.inputs["Emission Color"])
        except RuntimeError as e:
            if warnings is not None:
                warnings.append(f"texture {texture} unreadable ({e}); plain colour used")
    return mat


def flat_material():
    """Emission-only override for the 1-sample id passes: no light sampling, no bounces. Not a light
    source either: Cycles would otherwise build a light tree over every triangle of the house."""
    mat = bpy.data.materials.new("flat")
    mat.cycles.emission_sampling = "NONE"
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    em = nt.nodes.new("ShaderNodeEmission")
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def add_stuff(sc, job: Job, warnings: list[str]):
    objs = []
    mats: dict = {}
    for m in job.stuff:
        verts = [tuple(m.vertices[i:i + 3]) for i in range(0, len(m.vertices), 3)]
        faces = [tuple(m.faces[i:i + 3]) for i in range(0, len(m.faces), 3)]
        me = bpy.data.meshes.new(m.uid)
        me.from_pydata(verts, [], faces)
        if m.loop_uvs is not None:
            me.uv_layers.new(name="UVMap").data.foreach_set("uv", m.loop_uvs)
        me.validate()
        key = (m.texture, tuple(m.color))
        if key not in mats:
            mats[key] = principled(f"stuff{len(mats)}", tuple(m.color), m.texture, warnings)
        me.materials.append(mats[key])
        ob = bpy.data.objects.new(f"{m.type}:{m.uid}", me)
        ob.pass_index = m.pass_index
        sc.collection.objects.link(ob)
        objs.append((ob, m.category_id))
    return objs


def import_model(jid, spec, warnings):
    before = set(bpy.data.objects)
    try:
        bpy.ops.wm.obj_import(filepath=spec.obj, forward_axis="Y", up_axis="Z",
                              use_split_objects=False, use_split_groups=False, validate_meshes=True)
    except RuntimeError as e:
        warnings.append(f"model {jid}: Blender cannot import {spec.obj}: {e}")
        return None
    new = [o for o in bpy.data.objects if o not in before and o.type == "MESH"]
    if not new:
        warnings.append(f"model {jid}: {spec.obj} has no geometry")
        return None
    ob = new[0]
    if len(new) > 1:
        with bpy.context.temp_override(active_object=ob, selected_editable_objects=new):
            bpy.ops.object.join()
    ob.matrix_world = Matrix.Identity(4)
    tex = spec.texture or None  # checked in the parent; "" = refused there, with a warning
    ob.data.materials.clear()
    ob.data.materials.append(principled(f"m:{jid}", texture=tex, warnings=warnings, emission=spec.emission,
                                        emission_color=spec.emission_color))
    for poly in ob.data.polygons:
        poly.material_index = 0
    return ob


def add_instances(sc, job: Job, warnings: list[str]):
    base = {}
    for jid, spec in job.models.items():
        ob = import_model(jid, spec, warnings)
        if ob is not None:
            for coll in list(ob.users_collection):  # linked again below, once per instance
                coll.objects.unlink(ob)
            base[jid] = ob
    used = set()
    objs = []
    for inst in job.instances:
        src = base.get(inst.jid)
        if src is None:
            continue
        ob = src if inst.jid not in used else src.copy()  # linked duplicate: shares the mesh
        used.add(inst.jid)
        ob.name = inst.instance_key
        ob.matrix_world = Matrix(inst.matrix_world)
        ob.pass_index = inst.pass_index
        sc.collection.objects.link(ob)
        objs.append((ob, inst))
    return objs


def add_camera_and_light(sc, cfg: RenderConfig):
    cam_data = bpy.data.cameras.new("camera")
    cam_data.sensor_fit = "VERTICAL"
    cam = bpy.data.objects.new("camera", cam_data)
    sc.collection.objects.link(cam)
    sc.camera = cam
    light_data = bpy.data.lights.new("camera_light", "POINT")
    light_data.energy = cfg.lights().camera_light_w
    light_data.shadow_soft_size = cfg.lights().camera_light_radius_m
    light = bpy.data.objects.new("camera_light", light_data)
    light.parent = cam
    sc.collection.objects.link(light)
    return cam, light


GROUND_RADIUS_M = 500.0  # the horizon is within 0.2 degrees of eye level
GROUND_BELOW_M = 0.05  # under the floors: never seen from inside
GROUND_COLOR = (0.16, 0.2, 0.12)  # grass and paths, about 18 % albedo


class Daylight:
    """Natural and mixed lighting: a Hosek-Wilkie sky as the world and a sun lamp along the same
    direction (the sky's own sun disc is too small for the world's importance sampling to find through
    a window), both set per view from the job; the ground outside and the windows' portals."""

    def __init__(self, sc, cfg: RenderConfig, job: Job):
        nt = sc.world.node_tree
        self.sky = nt.nodes.new("ShaderNodeTexSky")
        self.sky.sky_type = "HOSEK_WILKIE"
        self.sky.ground_albedo = 0.3
        nt.links.new(self.sky.outputs["Color"], nt.nodes["Background"].inputs["Color"])
        sun_data = bpy.data.lights.new("sun", "SUN")
        sun_data.angle = math.radians(0.53)
        sun_data.energy = cfg.lights().sun_strength
        self.sun = bpy.data.objects.new("sun", sun_data)
        self.sun.rotation_mode = "QUATERNION"
        sc.collection.objects.link(self.sun)
        self.ground = self._outdoors(sc, job)

    @staticmethod
    def _outdoors(sc, job: Job):
        """Light portals in the windows (the job places them) and a ground to the horizon outside, so a
        window shows an outdoors; the ground is hidden in the id pass: ground truth sees no surface there."""
        for k, p in enumerate(job.portals):
            data = bpy.data.lights.new(f"portal{k}", "AREA")
            data.shape = "RECTANGLE"
            data.size, data.size_y = p.size
            data.cycles.is_portal = True
            ob = bpy.data.objects.new(f"portal{k}", data)
            ob.matrix_world = Matrix(p.matrix_world)
            sc.collection.objects.link(ob)
        me = bpy.data.meshes.new("ground")
        r, z = GROUND_RADIUS_M, GROUND_BELOW_M
        me.from_pydata([(-r, -r, -z), (r, -r, -z), (r, r, -z), (-r, r, -z)], [], [(0, 1, 2, 3)])
        me.materials.append(principled("ground", GROUND_COLOR))
        ground = bpy.data.objects.new("ground", me)
        sc.collection.objects.link(ground)
        return ground

    def set(self, lighting):
        d = Vector(lighting.sun_direction_blender)
        self.sky.sun_direction = d
        self.sky.turbidity = lighting.turbidity
        self.sun.rotation_quaternion = d.to_track_quat("Z", "Y")  # a sun shines along its local -Z


def render_to(sc, path):
    tmp = str(path.with_name(f".{path.name}.tmp.exr"))  # a hidden temporary name: post's sweep knows it
    sc.render.filepath = tmp
    t = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    os.replace(tmp, path)
    return time.perf_counter() - t


class Passes:
    """The two renders of a view: beauty (RGB at full quality, anti-aliased) and the id pass (depth and
    object index from 1 sample through the pixel centres, flat emission, no light). Every beauty render
    of the house comes first, then every id pass: switching materials and lights makes Cycles re-sync
    the scene, so it happens once per house, not twice per view. Layout depth and amodal masks are ray
    cast in post."""

    def __init__(self, sc, cfg: RenderConfig, light, gt_filter_width: float, daylight=None):
        self.sc, self.cfg, self.light, self.gt_filter_width = sc, cfg, light, gt_filter_width
        self.daylight = daylight
        self.flat = flat_material()
        self.background = sc.world.node_tree.nodes["Background"].inputs["Strength"]
        self.layer = sc.view_layers[0]
        self.exr = sc.render.image_settings

    def beauty(self):
        cfg, cy = self.cfg, self.sc.cycles
        self.layer.material_override = None
        self.layer.use_pass_z = self.layer.use_pass_object_index = self.layer.use_pass_normal = False
        self.layer.use_pass_diffuse_color = False  # albedo comes from the id pass (see id_pass)
        # noisy radiance does not compress (ZIP: 2.4 of 2.5 MB at 640x480) but costs ~35 ms to try
        self.exr.exr_codec = "NONE"
        lights = cfg.lights()  # never the config's light settings: the fingerprint knows what a mode ignores
        self.light.data.energy = lights.camera_light_w
        self.light.hide_render = cfg.mode.camera_light is None
        self.background.default_value = lights.world_strength
        if self.daylight:
            self.daylight.sun.hide_render = self.daylight.ground.hide_render = False
        cy.filter_width = cfg.filter_width
        cy.samples = cfg.samples
        cy.use_adaptive_sampling = cfg.adaptive_threshold > 0
        cy.adaptive_threshold = max(cfg.adaptive_threshold, 0.0)
        cy.use_denoising = cfg.denoise
        cy.max_bounces, cy.diffuse_bounces = cfg.max_bounces, cfg.diffuse_bounces

    def id_pass(self):
        """With --albedo the materials stay (their diffuse colour at the pixel centres, 0 bounces): a
        Diffuse Color pass in the beauty render would switch Cycles to its light-pass kernels there
        (+7.5 % beauty time on real-sized rooms); here it costs one sample."""
        cy, albedo = self.sc.cycles, self.cfg.albedo
        self.layer.material_override = None if albedo else self.flat
        self.layer.use_pass_z = self.layer.use_pass_object_index = True
        self.layer.use_pass_normal = self.cfg.normals
        self.layer.use_pass_diffuse_color = albedo
        cy.max_bounces = cy.diffuse_bounces = 0
        self.exr.exr_codec = "ZIP"  # flat ids and depth: 0.75 MB instead of 4.9
        self.light.hide_render = True
        if self.daylight:
            self.daylight.sun.hide_render = self.daylight.ground.hide_render = True
        self.background.default_value = 0.0
        cy.filter_width = self.gt_filter_width
        cy.samples = 1
        cy.use_adaptive_sampling = False
        cy.use_denoising = False


def set_view(sc, cam, v: ViewSpec, daylight=None):
    if daylight and v.lighting:
        daylight.set(v.lighting)
    cam.matrix_world = Matrix(v.camera_matrix_world)
    cam.data.angle_y = math.radians(v.fov_y)
    cam.data.clip_start, cam.data.clip_end = v.near, v.far
    sc.cycles.seed = v.seed


def render_views(sc, job: Job, cam, passes, out: Path, timing: Timing):
    """Every beauty render, then every id pass: one scene re-sync per house."""
    passes.beauty()
    for v in job.views:
        set_view(sc, cam, v, passes.daylight)
        timing.beauty += render_to(sc, out / v.files[0])
        sys.stdout.write(f"{PROGRESS_MARKER} {v.index}\n")
        sys.stdout.flush()
    passes.id_pass()
    for v in job.views:
        set_view(sc, cam, v)
        timing.id_pass += render_to(sc, out / v.files[1])


def write_atomic(path, text):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def build_scene(job: Job, warnings: list[str]):
    """The house in Blender, lit and ready for its views: (scene, camera, passes, instances, seconds)."""
    t0 = time.perf_counter()
    cfg = job.config
    sc = setup_scene(cfg, warnings)
    stuff = add_stuff(sc, job, warnings)
    things = add_instances(sc, job, warnings)
    cam, light = add_camera_and_light(sc, cfg)
    daylight = Daylight(sc, cfg, job) if cfg.mode.house_light else None
    passes = Passes(sc, cfg, light, job.gt_filter_width, daylight)
    seconds = time.perf_counter() - t0
    say(f"scene built in {seconds:.2f}s by process {os.getpid()}: {len(stuff)} stuff, {len(things)} instances")
    return sc, cam, passes, [i for _, i in things], seconds


def main(job_path):
    job = Job.load(Path(job_path))
    out = Path(job.out_dir)
    warnings = list(job.warnings)
    sc, cam, passes, instances, build_s = build_scene(job, warnings)
    timing = Timing(build=build_s)
    render_views(sc, job, cam, passes, out, timing)
    meta = RenderedHouse(job.house, job.config, bpy.app.version_string, job.future_root, job.views, instances, timing,
                warnings, job.loader_warnings)
    write_atomic(out / job.files.meta, json.dumps(meta.to_dict()))
    names = [job.files.meta, job.files.job] + [n for v in job.views for n in v.files]
    done = done_record(job, {n: file_record(out / n) for n in names})
    write_atomic(out / job.files.done, json.dumps(done))  # last
    say("house done")


def _log_to(path):
    """This process's stdout and stderr (Blender's own output included) go to one house's log."""
    sys.stdout.flush()
    sys.stderr.flush()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def serve(status_fd):
    """Many houses in one process: Blender's start-up is paid once. Each house starts from factory
    settings, so nothing of the one before survives; a crash ends the process and the parent starts
    another for the next house."""
    status = os.fdopen(status_fd, "w", buffering=1)
    for line in sys.stdin:
        job_path, log_path = line.rstrip("\n").split("\t")
        _log_to(log_path)
        try:
            main(job_path)
            ok = "ok"
        except Exception:  # the house failed (its log says why); the process serves the next one
            traceback.print_exc()
            ok = "failed"
        _log_to(os.devnull)
        status.write(f"{ok} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}\n")


if __name__ == "__main__":
    if "--serve" in sys.argv:
        serve(int(sys.argv[-1]))
    elif "--list-gpus" in sys.argv:
        print("GPUS:" + ",".join(d.name for d in gpu_devices()[1]))
    else:
        main(sys.argv[-1])
