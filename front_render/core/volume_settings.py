"""The settings of `--volume` (volume_grid.py holds the grid they make), apart so that the CLI offers them
without importing numpy."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from .config import setting

GRIDS = ("fit", "pan3d")
UNSEEN = ("instance", "drop")  # things in the frustum that no pixel sees: own instances, or left out


@dataclass(frozen=True)
class VolumeSettings:
    """PAN3D's values by default (lib/config/defaults.py of xheon/panoptic-reconstruction). Each field is a
    `setting`: `--volume-<option>` on post and build, offered, typed and bounded from here (the CLI writes
    no default of its own); `depth_min` and `depth_max` are one option, --volume-depth MIN,MAX."""

    size: int = setting(256, "voxels per grid side", minimum=8, option="volume-size")
    voxel_size: float = setting(0.03, "voxel size in m", minimum=0.001, option="volume-voxel")
    depth_min: float = setting(0.4, "the frustum's nearest depth in m", option="volume-depth")
    depth_max: float = setting(6.0, "the frustum's farthest depth in m", option="volume-depth")
    truncation: float = setting(12.0, "distances stored up to this many voxels (PAN3D's on disk); farther "
                                "voxels are not stored", minimum=1, option="volume-truncation")
    grid: str = setting("fit", "fit: per view, the voxel (at least --volume-voxel) whose grid holds the whole "
                        "frustum; pan3d: --volume-voxel always, a wider frustum loses its sides", choices=GRIDS,
                        option="volume-grid")
    unseen: str = setting("instance", "things in the frustum no pixel sees: instance, each its own 3D instance "
                          "(the geometry is whole); drop, left out of the grid, so 3D instances are the 2D ones "
                          "(PAN3D's loader drops frames where they differ)", choices=UNSEEN, option="volume-unseen")

    def __post_init__(self) -> None:
        if not (8 <= self.size <= 1024 and self.voxel_size > 0 and 0 < self.depth_min < self.depth_max
                and self.truncation >= 1 and self.grid in GRIDS and self.unseen in UNSEEN):
            from .errors import UsageError

            raise UsageError(f"--volume settings: size 8..1024, voxel size > 0, 0 < depth min < depth max, "
                             f"truncation >= 1 voxel, grid one of {GRIDS} and unseen one of {UNSEEN}; got {self}")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def settings_of(record: dict[str, Any]) -> VolumeSettings:
    """The settings an image's `volume` record was made with (a record without `grid` is older: PAN3D's
    grid; without `unseen`: every thing an instance)."""
    lo, hi = record["depth_range"]
    return VolumeSettings(size=record["size"], voxel_size=record["voxel_size"], depth_min=lo, depth_max=hi,
                          truncation=record["truncation"], grid=record.get("grid", "pan3d"),
                          unseen=record.get("unseen", "instance"))
