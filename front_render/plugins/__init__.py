"""Optional per-view outputs that are one module each: a module here holds its registry entry, its
producer (run by post), its check (run by validate) and, if it wants one, its decoder and preview tile,
and ends with `PLUGIN = Plugin(...)`. Nothing imports these modules by name: core.outputs finds every
module of this folder (`discovered()`), and the registry, post's producers, validate's checks and the
preview's tiles take their parts from there. A module here imports numpy and the layers below only
inside its functions: the CLI reads the entries at start."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.outputs import ViewOutput

if TYPE_CHECKING:
    from ..consume.plugins import OutputCheck, Tile
    from ..post.view_context import Producer


@dataclass(frozen=True)
class Plugin:
    output: ViewOutput  # its option, file, record and decoder, as core.outputs' own entries
    produce: Producer
    check: OutputCheck
    tile: Tile | None = None  # None: the decoded image, as preview shows any other
    decode: Callable[[Path], Any] | None = None  # the reader's decoder when no core decoder fits (ViewOutput.decoder "plugin")
