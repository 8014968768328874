"""All render settings in one place, with the defaults and why they are what they are."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

MIN_SIDE, MAX_SIDE = 8, 8192
# Settings that change how a run is executed but not one pixel or annotation of its output.
NOT_IN_FINGERPRINT = frozenset({"threads", "timeout_s", "device", "allow_missing_models"})


@dataclass
class RenderConfig:
    width: int = 640
    height: int = 480
    # Measured by bench/quality.py against a 1024-spp, 12-bounce reference (bench/results/quality.json):
    # bounces, not samples, limit the error. 16 spp + OIDN with 8/6 bounces: PSNR 42.1 dB (min 41.5),
    # 3.1 s/view at 320x240; 128 spp with 4/3 bounces: 40.1 dB (min 33.8) at 18.5 s/view.
    samples: int = 16
    adaptive_threshold: float = 0.0  # adaptive sampling saves nothing at 16 spp
    denoise: bool = True
    denoiser: str = "OPENIMAGEDENOISE"
    max_bounces: int = 8
    diffuse_bounces: int = 6
    glossy_bounces: int = 1
    transmission_bounces: int = 0
    # Pixel filter width in pixels. 0.01 puts every camera ray through the pixel centre, so depth,
    # masks and K agree exactly with a ray caster; 1.5 gives anti-aliased RGB with GT sampled up to
    # ~0.5 px off-centre.
    filter_width: float = 0.01
    threads: int = 0  # 0 = let the executor split the cores between workers
    device: str = "cpu"  # cpu | gpu (OptiX/CUDA/HIP when present, else CPU with a warning)
    seed: int = 0
    # W, point light mounted on the camera. bench/exposure.py over the sample houses' 21 official views
    # (with the tone curve of image_files.tonemap): 180 W gives mean sRGB brightness 117.5 (per image
    # 82-145) with at most 0.07 % clipped pixels; 90 W gives 90.7 (61-114).
    light_energy: float = 180.0
    light_radius: float = 0.15  # m, soft shadows
    ambient: float = 0.15  # world background strength (a weak grey ambient term); 0 = black
    emissive_lamps: bool = False  # pendant / ceiling lamps glow (off: the camera light alone exposes well)
    lamp_strength: float = 4.0
    views_per_house: int | None = None  # the first N views of each house
    timeout_s: float = 3600.0  # per house
    # Input bounds: generous for real 3D-FUTURE (its largest raw models have well under 1M faces and
    # its textures are at most 4096²), small enough that one bad file cannot take a worker's memory.
    max_model_faces: int = 2_000_000
    max_texture_pixels: int = 8192 * 8192
    allow_missing_models: bool = False  # accept houses where more than half the furniture models are absent

    def __post_init__(self):
        if not (MIN_SIDE <= self.width <= MAX_SIDE and MIN_SIDE <= self.height <= MAX_SIDE):
            raise ValueError(f"--resolution: {self.width}x{self.height} is outside {MIN_SIDE}..{MAX_SIDE} per side")
        for name, lo in (("samples", 1), ("max_bounces", 0), ("diffuse_bounces", 0), ("threads", 0),
                         ("max_model_faces", 1), ("max_texture_pixels", 1)):
            if getattr(self, name) < lo:
                raise ValueError(f"--{name.replace('_', '-')}: must be >= {lo}, got {getattr(self, name)}")
        for name in ("filter_width", "timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--{name.replace('_s', '').replace('_', '-')}: must be > 0, got {getattr(self, name)}")
        for name in ("light_energy", "ambient", "adaptive_threshold", "lamp_strength"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"--{name.replace('_', '-')}: must be >= 0, got {getattr(self, name)}")
        if self.views_per_house is not None and self.views_per_house < 1:
            raise ValueError(f"--views-per-house: must be >= 1, got {self.views_per_house}")
        if self.device not in ("cpu", "gpu"):
            raise ValueError(f"--device: must be cpu or gpu, not {self.device!r}")

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def output_settings(self) -> dict:
        """What the fingerprint covers: every field that can change the dataset's bytes."""
        return {k: v for k, v in self.as_dict().items() if k not in NOT_IN_FINGERPRINT}

    @classmethod
    def from_dict(cls, d: dict) -> RenderConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def parse_resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--resolution: must look like 640x480, not {text!r}") from None
    return w, h
