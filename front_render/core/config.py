"""All render settings in one place, with the defaults and why they are what they are."""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass, field
from typing import Literal, get_args

from .categories import CLASS_SETS
from .errors import UsageError

MIN_SIDE, MAX_SIDE = 8, 8192
Lighting = Literal["camera", "natural", "mixed"]  # MODES describes each
Exposure = Literal["auto", "fixed"]
Device = Literal["cpu", "gpu"]
EXPOSURES: tuple[Exposure, ...] = get_args(Exposure)
CAMERA_SAMPLES, NATURAL_SAMPLES = 12, 16
# Settings that change how a run is executed but not one pixel or annotation of its output.
NOT_IN_FINGERPRINT = frozenset({"threads", "timeout_s", "device", "allow_missing_models"})


def output_settings(config: dict) -> dict:
    """What fingerprints cover and post compares across houses: every field that can change a byte of
    this config's output."""
    unused = NOT_IN_FINGERPRINT | unused_by_mode().get(config.get("lighting", "camera"), frozenset())
    return {k: v for k, v in config.items() if k not in unused}


@dataclass(frozen=True)
class SceneLights:
    """The lights of a beauty render as its lighting mode sets them. The worker, jobspec and post read
    these (`RenderConfig.lights()`), never the config's light settings, so which settings a mode ignores
    is derived from this one function (`unused_by_mode`), not kept by hand beside the renderer."""

    camera_light_w: float  # the point light on the camera: light_energy (camera), fill_energy (mixed), 0 (natural)
    camera_light_radius_m: float
    world_strength: float  # the world's background: ambient grey (camera) or the sky texture
    sun_strength: float  # W/m²; 0 with the camera light
    lamp_scale: float  # the house's lamps emit in natural and mixed light only: 0 with the camera light
    portals: bool
    exposure: str  # natural and mixed light is always exposed per view


@dataclass(frozen=True)
class LightingMode:
    """A lighting mode: what it adds to the scene (its SceneLights, from the settings it reads) and to the
    record (with the house's light, every image entry records the view's sun and sky; an exposed view its
    exposure). The worker, jobspec, post and validate ask the mode, never its name."""

    name: Lighting
    camera_light: str | None  # the setting that powers the point light on the camera; None: no camera light
    house_light: bool  # sun and sky through the openings, drawn per view, and the house's lamps emitting
    samples: int  # the default --samples: noisier light needs more
    help: str

    def lights(self, cfg: RenderConfig) -> SceneLights:
        day = self.house_light
        return SceneLights(
            camera_light_w=getattr(cfg, self.camera_light) if self.camera_light else 0.0,
            camera_light_radius_m=cfg.light_radius if self.camera_light else 0.0,
            world_strength=cfg.sky_strength if day else cfg.ambient, sun_strength=cfg.sun_strength if day else 0.0,
            lamp_scale=cfg.lamp_scale if day else 0.0, portals=day and cfg.portals,
            exposure="auto" if day else cfg.exposure)

    def exposed(self, exposure: str) -> bool:
        """Whether each view is exposed on its own (and its image entry records the exposure)."""
        return self.house_light or exposure == "auto"


MODES = {m.name: m for m in (
    LightingMode("camera", "light_energy", False, CAMERA_SAMPLES, "the seed's point light at the camera"),
    LightingMode("natural", None, True, NATURAL_SAMPLES, "the house's lamps plus sky and sun through its openings, "
                 "sun and sky varied per view"),
    LightingMode("mixed", "fill_energy", True, NATURAL_SAMPLES, "natural plus a weak camera fill"),
)}
LIGHTING: tuple[Lighting, ...] = get_args(Lighting)
assert set(MODES) == set(LIGHTING), "a lighting mode without its entry (or an entry without its name)"


def _perturbed(value):
    """Another valid value of a setting (None: not a setting that could be perturbed)."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value * 2 + 1
    return None


@functools.cache
def unused_by_mode() -> dict[str, frozenset[str]]:
    """Per lighting mode, the settings it never reads: a light setting (one whose change moves some
    mode's SceneLights) whose change leaves this mode's SceneLights as they were. Changing one cannot
    change a pixel of that mode, so it must not force a re-render."""
    moves: dict[str, set[str]] = {}
    for mode in LIGHTING:
        base = RenderConfig(lighting=mode)
        moves[mode] = set()
        for f in dataclasses.fields(RenderConfig):
            value = getattr(base, f.name)
            other = next((c for c in f.metadata.get("choices") or () if c != value), None) \
                if isinstance(value, str) else _perturbed(value)
            if f.name == "lighting" or other is None:
                continue
            try:
                changed = dataclasses.replace(base, **{f.name: other})
            except (UsageError, ValueError):  # out of the setting's bounds: it is no light setting anyway
                continue
            if changed.lights() != base.lights():
                moves[mode].add(f.name)
    light = set().union(*moves.values())
    return {mode: frozenset(light - moved) for mode, moved in moves.items()}


def setting(default, help: str, *, minimum=None, above=None, below=None, choices=None, option: str | None = None,
            flag: bool = False, offered: bool = True):
    """A settings field with what the CLI needs to offer it (core/setting_options.py: `front-render build
    --help` lists every one) and the bounds `check_bounds` checks (of each item, for a tuple). `flag`: an
    on/off setting whose default (None) depends on others, offered as --name / --no-name. `offered=False`:
    set from another option (the sampler's fov is --fov's), not an option of its own."""
    return field(default=default, metadata={"help": help, "minimum": minimum, "above": above, "below": below,
                                            "choices": choices, "option": option, "flag": flag, "offered": offered})


def check_bounds(obj, skip: tuple[str, ...] = ()) -> None:
    """UsageError naming the option of the first field of a settings dataclass outside its bounds."""
    for f in dataclasses.fields(obj):
        v, m = getattr(obj, f.name), f.metadata
        if v is None or f.name in skip or "help" not in m:
            continue
        for x in v if isinstance(v, tuple) else (v,):
            if m["minimum"] is not None and not x >= m["minimum"]:
                raise UsageError(f"--{option_name(f)}: must be >= {m['minimum']}, got {v}")
            if m["above"] is not None and not x > m["above"]:
                raise UsageError(f"--{option_name(f)}: must be > {m['above']}, got {v}")
            if m["below"] is not None and not x < m["below"]:
                raise UsageError(f"--{option_name(f)}: must be < {m['below']}, got {v}")
            if m["choices"] and x not in m["choices"]:
                raise UsageError(f"--{option_name(f)}: must be one of {', '.join(m['choices'])}, not {v!r}")
        if isinstance(v, tuple) and m["offered"] and not v[0] <= v[-1]:  # an offered pair is a range
            raise UsageError(f"--{option_name(f)}: need LO <= HI, got {','.join(map(str, v))}")


def option_name(f: dataclasses.Field) -> str:
    return f.metadata.get("option") or f.name.replace("_", "-")


@dataclass
class RenderConfig:
    width: int = setting(640, "image width (set with --resolution WxH)", option="resolution")
    height: int = setting(480, "image height (set with --resolution WxH)", option="resolution")
    # make quality on real-sized textured rooms against an undenoised 1024-spp, 12/8-bounce reference
    # (bench/results/quality.json): the fastest setting with >= 38 dB mean and >= 35 dB worst view is
    # 12 spp + OIDN with 8/6 bounces (38.3 / 36.8 dB, 2.80 s/view at 320x240); 8 spp falls to 37.8 dB,
    # 4/3 bounces to 34.1 dB on the worst view; 16 spp buys 0.5 dB for 14 % more time.
    # --lighting natural/mixed, the same rule on its own study against a denoised 1024-spp reference
    # (bench/results/quality_natural.json, 320x240 like the camera study): 16 spp without the light tree
    # (38.75 / 38.38 dB, 1.34x the camera default's time per view); 12 spp: 37.85 dB. At 200x150 the error
    # is the anti-aliasing of bright window and lamp edges, and 32 spp were needed (38.8 / 38.0 dB). The
    # light tree over the lamps' emitting triangles does not pay (16 spp: 36.5 dB for 1.4x the time at
    # 200x150), nor do path guiding (36.1 dB, 1.4x), 4/3 bounces (35.6 dB) or a lower indirect clamp
    # (3: 35.8 dB), nor portals (below).
    samples: int | None = setting(None, f"beauty samples per pixel (default: {CAMERA_SAMPLES} with the camera "
                                  f"light, {NATURAL_SAMPLES} with natural or mixed lighting)", minimum=1)
    adaptive_threshold: float = setting(0.0, "Cycles adaptive-sampling noise threshold, 0 = off (saves nothing "
                                        "at 12 spp)", minimum=0)
    denoise: bool = setting(True, "denoise the beauty render")
    denoiser: str = setting("OPENIMAGEDENOISE", "Cycles denoiser", choices=("OPENIMAGEDENOISE", "OPTIX"))
    denoise_prefilter: str = setting("ACCURATE", "OIDN prefilter of the albedo and normal guides",
                                     choices=("NONE", "FAST", "ACCURATE"))
    denoise_quality: str = setting("HIGH", "OIDN quality", choices=("HIGH", "BALANCED", "FAST"))
    light_tree: bool | None = setting(None, "Cycles' light tree for light sampling (default: on with the camera "
                                      "light, off with natural or mixed lighting)", flag=True)
    path_guiding: bool = setting(False, "use path guiding (CPU only)")
    clamp_indirect: float = setting(10.0, "Cycles' clamp of indirect light per sample (0 = off; 10 is Cycles' own "
                                    "default)", minimum=0)
    # Portals change nothing measurable on the benchmark houses (16 spp: 38.75 dB with and without, for 5 %
    # more time): the sun, the strongest light through a window, is a lamp Cycles samples directly.
    portals: bool = setting(False, "natural, mixed: a Cycles light portal in every window, so paths find the "
                            "sky through it instead of by chance (for houses lit mostly by a bright sky)")
    max_bounces: int = setting(8, "total light bounces", minimum=0)
    diffuse_bounces: int = setting(6, "diffuse bounces", minimum=0)
    glossy_bounces: int = setting(1, "glossy bounces", minimum=0)
    transmission_bounces: int = setting(0, "transmission bounces", minimum=0)
    # The RGB's pixel filter (Cycles' Blackman-Harris). Ground truth does not depend on it: depth and
    # object ids come from a 1-sample pass with a 0.01 px filter (rays through the pixel centres), layout
    # depth and amodal masks from rays cast through the pixel centres in post.
    filter_width: float = setting(1.5, "RGB pixel filter width in px (ground truth is always sampled at the "
                                  "pixel centres)", above=0)
    threads: int = setting(0, "threads per worker (0: cores / workers)", minimum=0)
    device: Device = setting("cpu", "cpu, or gpu (OptiX/CUDA/HIP when present, else the CPU with a warning)",
                             choices=get_args(Device))
    seed: int = setting(0, "seed of every random choice (cameras, textures)")
    # W, point light mounted on the camera. Picked over the sample houses' 21 official views with the fixed
    # tone curve (image_files.tonemap): 180 W gives mean sRGB brightness 117.5 (per image
    # 82-145) with at most 0.07 % clipped pixels; 90 W gives 90.7 (61-114).
    light_energy: float = setting(180.0, "camera point light, W", minimum=0)
    light_radius: float = setting(0.15, "camera light radius in m (soft shadows)", minimum=0)
    ambient: float = setting(0.15, "world ambient strength (a weak grey term; 0 = black)", minimum=0)
    # bench/exposure.py: on the sample houses' views at 320x240 the fixed curve gave means 104-166 and up
    # to 4.1 % clipped pixels (a wardrobe close to the light); auto gives 103-113 and none.
    exposure: Exposure = setting("auto", "camera lighting: auto exposes each view to middle grey with a highlight "
                            "roll-off, as natural lighting always does (recorded per image); fixed keeps the "
                            "seed's one tone curve for every view", choices=EXPOSURES)
    lighting: Lighting = setting("camera", "; ".join(f"{m.name}: {m.help}" for m in MODES.values()), choices=LIGHTING)
    # natural/mixed: only relative strengths matter (post exposes each view to middle grey). On the sample
    # houses' 21 views, sky 1 / sun 4 left the sky through a window at 0.6-1.3x the image's mean brightness
    # (the lamps outshone the day); sky 6 / sun 24 gives 1.2-2.0x, sunlit patches, and lamps stay brightest.
    sun_strength: float = setting(24.0, "sun irradiance in W/m² (natural, mixed)", minimum=0)
    sky_strength: float = setting(6.0, "sky texture strength (natural, mixed)", minimum=0)
    lamp_scale: float = setting(1.0, "multiplies every lamp's power of categories.LAMP_POWER (natural, mixed)",
                                minimum=0)
    fill_energy: float = setting(20.0, "camera fill light in W (mixed)", minimum=0)
    classes: str = setting("seed", "seed: 34 things + wall, floor, ceiling; extended: + door and window stuff "
                           "(ids 38, 39)", choices=CLASS_SETS)
    views_per_house: int | None = setting(None, "render only the first N views of each house", minimum=1)
    fov: float | None = setting(None, "vertical field of view in degrees of every view: sampled ones (default "
                                "60) and the camera file's, rendered at it keeping their pose (default: the "
                                "file's own)", above=0)
    timeout_s: float = setting(3600.0, "seconds per house", above=0, option="timeout")
    # Input bounds: generous for real 3D-FUTURE (its largest raw models have well under 1M faces and
    # its textures are at most 4096²), small enough that one bad file cannot take a worker's memory.
    max_model_faces: int = setting(2_000_000, "larger OBJs are skipped with a warning", minimum=1)
    max_texture_pixels: int = setting(8192 * 8192, "larger textures fall back to a plain colour with a warning",
                                      minimum=1)
    normals: bool = setting(False, "write surface normals (unit, OpenCV camera frame) from the id pass's "
                            "rays through the pixel centres: normals/<split>/<stem>.exr")
    albedo: bool = setting(False, "write the diffuse colour (sRGB) at the pixel centres, from the id pass: "
                           "albedo/<split>/<stem>.png")
    allow_missing_models: bool = setting(False, "render houses even when more than half of their furniture "
                                         "models are missing (default: that house fails)")

    def __post_init__(self):
        if not (MIN_SIDE <= self.width <= MAX_SIDE and MIN_SIDE <= self.height <= MAX_SIDE):
            raise UsageError(f"--resolution: {self.width}x{self.height} is outside {MIN_SIDE}..{MAX_SIDE} per side")
        check_bounds(self, skip=("width", "height"))
        if self.fov is not None and not self.fov < 180:
            raise UsageError(f"--fov: a vertical field of view below 180 degrees, got {self.fov}")
        if self.samples is None:  # the mode's defaults, once it is known to be one
            self.samples = self.mode.samples
        if self.light_tree is None:
            self.light_tree = not self.mode.house_light

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def mode(self) -> LightingMode:
        return MODES[self.lighting]

    def lights(self) -> SceneLights:
        """What this config's lighting mode lights the scene with (SceneLights)."""
        return self.mode.lights(self)

    def output_settings(self) -> dict:
        return output_settings(self.as_dict())


def parse_resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--resolution: must look like 640x480, not {text!r}") from None
    return w, h


# Defaults the CLI shows in its help, kept here so that building the parser imports no renderer,
# sampler or validator (numpy, Embree, pycocotools): `front-render --help` and every reader start fast.
# validate: the amodal masks are the same rays against the same triangles; only Cycles' id rays at the
# very edge (0.005 px off the centres) can add a pixel. Sample build at 320x240: min IoU 0.99986 over 123.
IOU_MIN = 0.98
SAMPLES_PER_SHARD = 1000  # export --format webdataset: about 0.7 GB per tar at 320x240 (float32 depths)


def default_workers() -> int:
    """One Blender process per 4 cores: Cycles scales well to 4 threads, and more processes overlap the
    single-threaded parts (start-up, import, writing)."""
    return max(1, (os.cpu_count() or 1) // 4)


@dataclass
class SamplerConfig:
    """The camera sampler's settings (camera_sampler.py), offered on render and build as the render settings
    are (numbers only: the CLI offers them without numpy). Without --cameras every house is sampled; with
    it, only when --views-per-room is given."""

    views_per_room: int = setting(2, "sample N cameras per room; the chosen views go to "
                                  "OUT/camera_data.json", minimum=1)
    height: tuple[float, float] = setting((1.1, 1.6), "camera height range above the floor in m", above=0,
                                          below=100, option="camera-height")
    pitch_deg: tuple[float, float] = setting((-22.0, -6.0), "camera pitch range in degrees, negative looks "
                                             "down", above=-90, below=90, option="camera-pitch")
    fov_y: float = setting(60.0, "the vertical field of view (--fov)", above=0, below=180, offered=False)
    yaw_jitter_deg: float = setting(35.0, "camera yaw in degrees, at most this far from the direction of a "
                                    "random piece of the room's furniture", minimum=0, option="camera-yaw-jitter")
    tries_per_view: int = setting(150, "candidate cameras per asked view (about 0.3 ms each)", minimum=1,
                                  option="camera-tries")
    min_things_in_room: int = setting(2, "rooms with fewer than N things get no camera", minimum=0,
                                      option="camera-min-room-things")
    min_things_seen: int = setting(2, "a camera must see at least N things", minimum=0,
                                   option="camera-min-things")
    min_coverage: float = setting(0.12, "fraction of a camera's rays that must hit furniture", minimum=0,
                                  option="camera-min-coverage")
    min_clearance: float = setting(0.35, "free space around the camera in m", minimum=0,
                                   option="camera-min-clearance")
    min_view_distance: float = setting(0.8, "no ray of a camera's test grid may hit closer, m", minimum=0,
                                       option="camera-min-distance")
    grid: tuple[int, int] = setting((20, 15), "the test grid of rays per candidate", offered=False)
    seed: int = setting(0, "the seed (--seed)", offered=False)

    def __post_init__(self):
        check_bounds(self)
