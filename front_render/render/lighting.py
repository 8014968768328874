"""Natural and mixed lighting, decided here so the worker only executes: per-view daylight drawn from the
view's seed, and each lamp's emission from its class's power and its surface.

The camera mode (the seed's) sets no light per view: its one point light rides on the camera.
"""

from __future__ import annotations

import math
import random

import numpy as np

from ..core.categories import LAMP_POWER
from ..core.config import RenderConfig
from ..core.conventions import FRONT_TO_BLENDER
from ..core.raw_contract import ViewLighting

# Warm white (about 3000 K) for every lamp: the model's texture stays its base colour.
LAMP_COLOR = (1.0, 0.82, 0.64)
SUN_ELEVATION_DEG = (8.0, 60.0)  # low sun reaches deep into rooms, high sun lights the floor by the window
TURBIDITY = (2.0, 6.0)  # clear to hazy (Hosek-Wilkie's range is 1-10)


def daylight(view_seed: int) -> dict:
    """Sun direction and sky turbidity of one view, the same for every pass of it. The direction points
    from the scene towards the sun, in the 3D-FRONT world frame (y up) and in Blender's frame."""
    rng = random.Random(view_seed)
    el, az = rng.uniform(*SUN_ELEVATION_DEG), rng.uniform(0.0, 360.0)
    turbidity = rng.uniform(*TURBIDITY)
    e, a = math.radians(el), math.radians(az)
    d = np.array([math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)])
    return {"sun_elevation_deg": round(el, 4), "sun_azimuth_deg": round(az, 4), "turbidity": round(turbidity, 4),
            "sun_direction_world": d.round(6).tolist(),
            "sun_direction_blender": (FRONT_TO_BLENDER[:3, :3] @ d).round(6).tolist()}


def view_lighting(cfg: RenderConfig, view_seed: int) -> ViewLighting | None:
    """What the worker sets for one view and what the image entry records; None with the camera light."""
    if not cfg.mode.house_light:
        return None
    lights = cfg.lights()
    return ViewLighting(mode=cfg.lighting, **daylight(view_seed), sun_strength=lights.sun_strength,
                        sky_strength=lights.world_strength, fill_energy=lights.camera_light_w)


def surface_area(vertices: np.ndarray, triangles: np.ndarray) -> float:
    tri = vertices[triangles]
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())


def lamp_strength(kind: str, area_m2: float, scale: float = 1.0) -> float:
    """Emission strength (W/m²) that gives the lamp its class's power over its model's surface, so a big
    ceiling lamp is not blinding and a small pendant not dim."""
    return round(LAMP_POWER[kind] * scale / max(area_m2, 0.05), 4)
