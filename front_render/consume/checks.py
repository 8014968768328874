"""What validate's checks and the per-output checks share: the check, the report, the seam rule. A check
module imports this and image_context, never validate."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core import outputs
from ..core.config import Exposure, Lighting

CHECKS = ("files", "structure", "json_fields", "categories", "id_links", "rle", "panoptic", "thing_segments",
          "modal_in_amodal", "image_sizes", "depth", "layout_vs_depth", "splits", "orphans", "pose_reprojection",
          "manifest", "shard_3d",
          *outputs.OPTIONAL)  # + one per optional output (plugins.OUTPUT_CHECKS)



@dataclass
class Check:
    checked: int = 0
    failures: list[str] = field(default_factory=list)

    def __call__(self, ok: bool, what: Callable[..., str] | str) -> bool:
        """`what` is a message, or a function making it (so that passing checks cost no formatting)."""
        self.checked += 1
        if not ok:
            self.failures.append(what if isinstance(what, str) else what())
        return ok


@dataclass
class Report:
    checks: dict[str, Check] = field(default_factory=lambda: {c: Check() for c in CHECKS})
    classes: str = "seed"  # the dataset's class set (dataset_info.json's config)
    unseen_ids: list[int] = field(default_factory=list)  # ids merge gave things no pixel sees (global_ids)
    lighting: Lighting = "camera"
    exposure: Exposure = "fixed"  # datasets from before per-view exposure in camera mode have no setting
    notes: list[str] = field(default_factory=list)  # what a rule allowed (seam pixels), for the curious
    sliver: tuple[int, float] = (0, 0.0)  # the build's --min-visible-px and --min-visible-fraction
    asked: frozenset[str] | None = None  # the optional outputs the build asked for (None: dataset_info unusable)
    settings: dict[str, Any] = field(default_factory=dict)  # the asked outputs' settings (outputs.recorded_settings)

    @property
    def ok(self) -> bool:
        return not any(c.failures for c in self.checks.values())

    def as_dict(self) -> dict[str, Any]:
        return {k: {"checked": c.checked, "failed": len(c.failures), "examples": c.failures[:5]}
                for k, c in self.checks.items()}


# Real layout meshes are layered and not watertight (a CustomizedCeiling under the Ceiling, tiles with
# cracks and T-junctions): where a pixel centre's ray grazes a crack, Cycles' id ray (0.005 px off the
# centre) and post's exact ray can hit different layers. Measured on tests/scenes.seam_house (0.02-2 mm
# cracks, 600 views at 320x240, bench/seams.py): at most 1 such pixel per view, 0.02 per view on average,
# never two adjacent. Allowed: isolated pixels (no 8-neighbour also disagrees), at most SEAM_FRACTION of
# the pixels (8 at 320x240, about 8x the worst seen); any cluster, or more, is a failure.
SEAM_FRACTION = 1e-4
SEAM_MIN = 2


def seams_only(bad: np.ndarray[Any, Any], pixels: int) -> bool:
    """The disagreeing pixels `bad` are what seams of real meshes may cause: few and isolated."""
    n = int(bad.sum())
    if n == 0:
        return True
    if n > max(SEAM_MIN, SEAM_FRACTION * pixels):
        return False
    p = np.pad(bad, 1).astype(np.int32)
    neighbours = np.zeros_like(p)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                neighbours += np.roll(np.roll(p, dy, 0), dx, 1)
    neighbours = neighbours[1:-1, 1:-1]
    return not (bad & (neighbours > 0)).any()
