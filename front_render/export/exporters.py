"""The `front-render export --format` formats, one entry each: what it is for, where its files go (a
derived folder of Layout.derived(), removed when post publishes another set, or the set's own
annotations/ folder, which goes with it), and the function that writes them, imported when used.
A new exporter is an entry here and its module."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..core import outputs


@dataclass(frozen=True)
class Exporter:
    name: str
    help: str
    writes: str  # where, relative to OUT
    run: str  # "module:function" (out: Path, args: argparse.Namespace) -> list[Path]


EXPORTERS = (
    Exporter("meshrcnn", "Pix3D-style JSON for Mesh R-CNN", "annotations/meshrcnn_*.json, masks/, models/",
             "front_render.export.consumer_exports:run_meshrcnn"),
    Exporter("cocoa", "the de-occlusion code's COCOA file", "annotations/cocoa_*.json",
             "front_render.export.consumer_exports:run_cocoa"),
    Exporter("webdataset", "tar shards for streamed training", "webdataset/", "front_render.export.webdataset_export:run"),
    Exporter("panoptic-reconstruction", "PAN3D's files, from a --volume build", "panoptic_reconstruction/",
             "front_render.export.pan3d_export:run"),
    Exporter("instpifu", "InstPIFu / Total3D's per-image boxes, masks and per-model occupancy",
             "instpifu/, occupancy/", "front_render.export.instpifu_export:run"),
)
BY_NAME = {e.name: e for e in EXPORTERS}


def export(name: str, out: Path, args) -> list[Path]:
    """Under OUT's lock (waiting for a post that holds it): what an export reads is one version, and two
    exports never write one folder at once."""
    from ..core.lock import OutLock  # not at import: the CLI's parser reads this table

    with OutLock(out, export=True):
        return outputs.hook(BY_NAME[name].run)(out, args)
