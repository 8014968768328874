"""A house is done only when the writer that holds OUT's lock has read back what its worker wrote.

The Blender worker ends by writing RENDERED (what it wrote, with sizes and checksums). A disk that
filled mid-render can leave an EXR of 0 or 4096 bytes whose checksum is still "right", so checksums
prove nothing about decoding: the parent opens every EXR, checks its passes and size against the job,
checks that it still holds the lock, and only then renames RENDERED to DONE. Anything else leaves no
DONE, and the next run renders the house again.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core import outputs
from ..core.exrio import read_passes
from ..core.lock import ensure_held
from ..core.paths import RawHouse
from ..core.raw_contract import ContractError, RenderedHouse


def expected_passes(meta: RenderedHouse) -> tuple[set[str], set[str]]:
    """(beauty passes, id-pass passes) post reads for this config."""
    asked = {o.render_pass or "" for o in outputs.RENDERED if getattr(meta.config, o.dest)}
    return {"Combined"}, {"IndexOB", "Depth", *asked}


def decode_problem(raw: RawHouse) -> str | None:
    """Why the worker's files would not convert (unreadable EXR, a pass missing, another size), or None."""
    try:
        meta = RenderedHouse.load(raw.meta)
    except ContractError as e:
        return str(e)
    size = (meta.config.height, meta.config.width)
    for view in meta.views:
        for name, want in zip(view.files, expected_passes(meta), strict=True):
            try:
                passes = read_passes(raw.root / name)
            except Exception as e:  # OpenEXR raises several kinds for a damaged file
                return f"{name} does not decode ({type(e).__name__}: {str(e)[:200]})"
            if missing := sorted(want - set(passes)):
                return f"{name} has no {', '.join(missing)} pass"
            if bad := [p for p in want if np.shape(passes[p])[:2] != size]:
                return f"{name}: pass {bad[0]} is {np.shape(passes[bad[0]])[:2]}, not {size} (height, width)"
    return None


def certify(raw: RawHouse, out: Path) -> str | None:
    """RENDERED -> DONE when every file decodes and OUT's lock is still ours; else why not (no DONE).
    LockLostError propagates: the run must stop."""
    if not raw.rendered.is_file():
        return "Blender worker finished without writing RENDERED"
    if why := decode_problem(raw):
        raw.rendered.unlink(missing_ok=True)
        return f"its raw output does not decode: {why}"
    ensure_held(out)
    os.replace(raw.rendered, raw.done)
    return None
