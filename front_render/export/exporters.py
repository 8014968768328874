"""The `front-render export --format` formats, one entry each: what it is for, where its files go (a
derived folder of Layout.derived(), removed when post publishes another set, or the set's own
annotations/ folder, which goes with it), and the function that writes them. The CLI's parser reads this
table, so an exporter's module (numpy and the rest) is imported only when it runs: `run` is a small
function here that imports it (mypy checks the call). A new exporter is its module and an entry here."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

Run = Callable[[Path, argparse.Namespace], list[Path]]  # OUT, the parsed options -> the files written


@dataclass(frozen=True)
class Exporter:
    name: str
    help: str
    writes: str  # where, relative to OUT
    run: Run


def _meshrcnn(out: Path, args: argparse.Namespace) -> list[Path]:
    from .consumer_exports import run_meshrcnn

    return run_meshrcnn(out, args)


def _cocoa(out: Path, args: argparse.Namespace) -> list[Path]:
    from .consumer_exports import run_cocoa

    return run_cocoa(out, args)


def _webdataset(out: Path, args: argparse.Namespace) -> list[Path]:
    from .webdataset_export import run

    return run(out, args)


def _pan3d(out: Path, args: argparse.Namespace) -> list[Path]:
    from .pan3d_export import run

    return run(out, args)


def _instpifu(out: Path, args: argparse.Namespace) -> list[Path]:
    from .instpifu_export import run

    return run(out, args)


EXPORTERS = (
    Exporter("meshrcnn", "Pix3D-style JSON for Mesh R-CNN", "annotations/meshrcnn_*.json, masks/, models/",
             _meshrcnn),
    Exporter("cocoa", "the de-occlusion code's COCOA file", "annotations/cocoa_*.json",
             _cocoa),
    Exporter("webdataset", "tar shards for streamed training", "webdataset/", _webdataset),
    Exporter("panoptic-reconstruction", "PAN3D's files, from a --volume build", "panoptic_reconstruction/",
             _pan3d),
    Exporter("instpifu", "InstPIFu / Total3D's per-image boxes, masks and per-model occupancy",
             "instpifu/, occupancy/", _instpifu),
)
BY_NAME = {e.name: e for e in EXPORTERS}


def export(name: str, out: Path, args: argparse.Namespace) -> list[Path]:
    """Under OUT's lock (waiting for a post that holds it): what an export reads is one version, and two
    exports never write one folder at once."""
    from ..core.lock import OutLock  # not at import: the CLI's parser reads this table

    with OutLock(out, export=True):
        return BY_NAME[name].run(out, args)
