"""`--preset NAME`: one option for the settings that make a build comparable with a published dataset.

A preset fills the options a user left unset and refuses the ones set otherwise (a comparable build is
all of it or nothing). `pan3d` is Dahnert et al.'s Panoptic 3D Scene Reconstruction data (their README and
lib/config/defaults.py, xheon/panoptic-reconstruction): 320x240 images at one fixed intrinsic (fx = fy =
277.1281435, principal point at the centre: a 46.83° vertical fov), cameras 0.75 m above the floor looking
forward (their sampler is not public; "forward-looking, similar to the original frames" reads as the
official cameras' pitch, -3.1° on average, so -6..0°), the frustum grid of their model (256³, 3 cm,
0.4-6 m) and 3D instances only for things some pixel shows (their loader drops frames whose 2D and 3D
instance counts differ). Official cameras keep their pose and are rendered at PAN3D's intrinsic. Their
classes are the export's (`export --format panoptic-reconstruction`, pan3d_export.pan3d_class).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import UsageError

PAN3D_SIZE = (320, 240)
PAN3D_FOCAL = 277.1281435
PAN3D_FOV_Y = math.degrees(2 * math.atan(PAN3D_SIZE[1] / 2 / PAN3D_FOCAL))  # 46.83°
PAN3D_K = ((PAN3D_FOCAL, 0.0, (PAN3D_SIZE[0] - 1) / 2), (0.0, PAN3D_FOCAL, (PAN3D_SIZE[1] - 1) / 2), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class Preset:
    name: str
    values: dict  # argparse dest -> value, for the commands that have that option

    def apply(self, a) -> None:
        """Fill `a` (parsed options): an unset option takes the preset's value, one set otherwise is a
        UsageError naming both."""
        for dest, value in self.values.items():
            if not hasattr(a, dest):
                continue
            given = getattr(a, dest)
            if given is None or given is False:
                setattr(a, dest, value)
            elif given != value and not (isinstance(value, float) and math.isclose(given, value)):
                raise UsageError(f"--preset {self.name} sets --{dest.replace('_', '-')} to {_show(value)}; "
                                 f"got {_show(given)} (drop one of the two)")


def _show(v) -> str:
    if isinstance(v, tuple):
        return ("x" if isinstance(v[0], int) else ",").join(str(x) for x in v)
    return str(v)


PRESETS = {p.name: p for p in (
    Preset("pan3d", {"resolution": PAN3D_SIZE, "fov": PAN3D_FOV_Y, "camera_height": (0.75, 0.75),
                     "camera_pitch": (-6.0, 0.0), "volume": True, "volume_grid": "pan3d", "volume_unseen": "drop"}),
)}


def is_pan3d_camera(K, width: int, height: int) -> bool:
    """The image was rendered at PAN3D's one intrinsic."""
    import numpy as np

    return (width, height) == PAN3D_SIZE and np.allclose(np.asarray(K, float), np.asarray(PAN3D_K), atol=1e-3)
