"""The per-view outputs made in post (core.outputs' entries), each kind with its producer and, for a record
that names things, merge's global ids: the one place convert and merge find them (typed by view_context's
protocols, which mypy checks here)."""

from __future__ import annotations

from ..core import outputs
from . import amodal_depth, pass_outputs, volume
from .view_context import GlobalIds, Producer

PRODUCERS: dict[str, Producer] = {
    "normals": pass_outputs.normals,
    "albedo": pass_outputs.albedo,
    "volume": volume.produce,
    "amodal_depth": amodal_depth.produce,
}
PRODUCERS |= {p.output.kind: p.produce for p in outputs.discovered()}  # front_render/plugins/
GLOBAL_IDS: dict[str, GlobalIds] = {"volume": volume.global_ids}
