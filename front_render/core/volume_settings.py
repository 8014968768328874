"""The settings of `--volume` (volume_grid.py holds the grid they make), apart so that the CLI offers them
without importing numpy."""

from __future__ import annotations

from dataclasses import asdict, dataclass

GRIDS = ("fit", "pan3d")
UNSEEN = ("instance", "drop")  # things in the frustum that no pixel sees: own instances, or left out


@dataclass(frozen=True)
class VolumeSettings:
    """PAN3D's values by default (lib/config/defaults.py of xheon/panoptic-reconstruction)."""

    size: int = 256
    voxel_size: float = 0.03  # m
    depth_min: float = 0.4  # m
    depth_max: float = 6.0  # m
    truncation: float = 12.0  # voxels: the distance stored; farther voxels are not stored
    grid: str = "fit"  # fit: per view, the voxel that holds the frustum; pan3d: voxel_size always
    # instance: a thing in the frustum no pixel sees is an instance of its own (the geometry is whole);
    # drop: it is left out of the grid, so 3D instances are the 2D ones, as PAN3D's count rule expects
    unseen: str = "instance"

    def __post_init__(self):
        if not (8 <= self.size <= 1024 and self.voxel_size > 0 and 0 < self.depth_min < self.depth_max
                and self.truncation >= 1 and self.grid in GRIDS and self.unseen in UNSEEN):
            from .errors import UsageError

            raise UsageError(f"--volume settings: size 8..1024, voxel size > 0, 0 < depth min < depth max, "
                             f"truncation >= 1 voxel, grid one of {GRIDS} and unseen one of {UNSEEN}; got {self}")

    def as_dict(self) -> dict:
        return asdict(self)


def settings_of(record: dict) -> VolumeSettings:
    """The settings an image's `volume` record was made with (a record without `grid` is older: PAN3D's
    grid; without `unseen`: every thing an instance)."""
    lo, hi = record["depth_range"]
    return VolumeSettings(size=record["size"], voxel_size=record["voxel_size"], depth_min=lo, depth_max=hi,
                          truncation=record["truncation"], grid=record.get("grid", "pan3d"),
                          unseen=record.get("unseen", "instance"))
