"""Settings fingerprints: which settings made a house's raw output and a dataset.

A rerun with other settings must not reuse houses rendered with the old ones (train at one size,
test at another). Every setting that can change a byte of the output is hashed: the render config
(minus execution-only fields), the stuff texture library, the camera sampler, the job format. A
house's fingerprint adds its own inputs by content (house_inputs: the house JSON, its models, its views).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from .raw_contract import FORMAT, file_record


def digest(obj) -> str:
    """Short stable hash of a JSON-able object."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def file_digest(path: Path) -> str:
    """Content digest of a file: it names content, not a place (the checksum DONE records)."""
    return file_record(path)["blake2b"]


def settings_record(cfg_settings: dict, texture_lib, sampler_cfg) -> dict:
    """Everything global that shapes the output, as a readable dict (recorded in OUT/settings.json)."""
    return {"job_format": FORMAT, "render": cfg_settings,
            "textures": texture_lib.fingerprint() if texture_lib is not None else None,
            "sampler": _plain(sampler_cfg) if sampler_cfg is not None else None}


def _plain(obj):
    import dataclasses

    return json.loads(json.dumps(dataclasses.asdict(obj), default=str))


def views_digest(views) -> str:
    """The cameras of one house as rendered (index, fov, clip range, pose rounded to 1e-9)."""
    return digest([[v.index, v.fov_y, v.near, v.far, np.round(v.world_to_camera, 9).tolist()] for v in views])


def differences(old: dict, new: dict, prefix: str = "") -> list[str]:
    """'render.width: 32 -> 40' lines for every leaf that differs."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += differences(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}: {json.dumps(a, default=str)[:60]} -> {json.dumps(b, default=str)[:60]}")
    return out
