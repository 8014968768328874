"""The per-view outputs' checks, by kind, and what a check and a preview tile are (typed: mypy checks each
registered function against its protocol). validate runs these; a check module imports checks and
image_context, never validate."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from ..core import outputs
from . import amodal_depth_check, pass_output_checks, volume_check
from .checks import Check
from .image_context import ImageContext


class OutputCheck(Protocol):
    """Checks one image's file of an optional output, recording each finding on `c`."""

    def __call__(self, ctx: ImageContext, c: Check) -> None: ...


class Tile(Protocol):
    """An optional output's preview tile: its title and an (H, W, 3) uint8 image (dmax: the sheet's depth
    range in metres)."""

    def __call__(self, ctx: ImageContext, dmax: float) -> tuple[str, np.ndarray[Any, Any]]: ...


OUTPUT_CHECKS: dict[str, OutputCheck] = {
    "normals": pass_output_checks.normals,
    "albedo": pass_output_checks.albedo,
    "volume": volume_check.check,
    "amodal_depth": amodal_depth_check.check,
}
OUTPUT_CHECKS |= {p.output.kind: p.check for p in outputs.discovered()}  # front_render/plugins/
