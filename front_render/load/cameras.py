"""Views: the official camera file (`camera_data.json`) -> K and world_to_camera per view."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.atomic import write_json
from ..core.conventions import intrinsics, look_at
from ..core.errors import InputError
from ..core.jsonio import read_json

_KEY = re.compile(r"^(?P<house>.+)_(?P<k>\d+)\.(jpg|png)$")


@dataclass
class View:
    index: int
    fov_y: float  # degrees, vertical
    world_to_camera: np.ndarray  # 4x4, OpenCV axes
    near: float = 0.1
    far: float = 1000.0

    def K(self, width: int, height: int) -> np.ndarray:
        return intrinsics(self.fov_y, width, height)

    def as_official(self, aspect: float) -> dict:
        """The entry in the official camera format (pos/target/up in the world frame)."""
        c2w = np.linalg.inv(self.world_to_camera)
        pos = c2w[:3, 3]
        up = [0.0, 1.0, 0.0] if abs(c2w[1, 0]) < 1e-9 else (-c2w[:3, 1]).tolist()  # no roll: the usual +Y
        return {"aspect": aspect, "far": self.far, "fov": self.fov_y, "near": self.near, "pos": pos.tolist(),
                "target": (pos + c2w[:3, 2]).tolist(), "up": up}


def _vec(file, path, v, n) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n:
        raise InputError(file, path, f"expected a list of {n} numbers")
    try:
        a = np.array([float(x) for x in v])
    except (TypeError, ValueError):
        raise InputError(file, path, "expected numbers") from None
    if not np.all(np.isfinite(a)):
        raise InputError(file, path, "non-finite value")
    return a


def _num(file, path, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(file, path, f"expected a finite number, got {v!r}")
    return float(v)


def parse_camera(file, key: str, cam: dict, index: int) -> View:
    p = f"$[{key!r}].camera"
    if not isinstance(cam, dict):
        raise InputError(file, p, "expected an object")
    pos = _vec(file, f"{p}.pos", cam.get("pos"), 3)
    target = _vec(file, f"{p}.target", cam.get("target"), 3)
    up = _vec(file, f"{p}.up", cam.get("up", [0, 1, 0]), 3)
    fov = cam.get("fov")
    if isinstance(fov, bool) or not isinstance(fov, (int, float)) or not 1.0 <= fov <= 170.0:
        raise InputError(file, f"{p}.fov", f"vertical field of view must be a number in [1, 170] degrees, got {fov!r}")
    near, far = _num(file, f"{p}.near", cam.get("near", 0.1)), _num(file, f"{p}.far", cam.get("far", 1000.0))
    if not (0 < near < far and math.isfinite(far)):
        raise InputError(file, f"{p}.near/far", f"need 0 < near < far, got {near}, {far}")
    try:
        w2c = look_at(pos, target, up)
    except ValueError as e:
        raise InputError(file, p, str(e)) from None
    return View(index, float(fov), w2c, near, far)


class CameraFile:
    """The official camera file, parsed house by house: a bad entry fails its own house only, and only
    when that house is rendered."""

    def __init__(self, path: Path):
        self.path = Path(path)
        data = read_json(self.path)
        if not isinstance(data, dict):
            raise InputError(path, "$", "expected an object keyed by '<house uid>_<k>.jpg'")
        self._entries: dict[str, list[tuple[str, int, object]]] = {}
        self.bad_keys: list[str] = []
        for key, entry in data.items():
            m = _KEY.match(key)
            if m:
                self._entries.setdefault(m["house"], []).append((key, int(m["k"]), entry))
            else:
                self.bad_keys.append(key)

    @property
    def houses(self) -> set[str]:
        return set(self._entries)

    def views(self, house: str) -> list[View]:
        """The house's views sorted by k; [] when it has none; InputError naming the entry when one is bad."""
        seen: dict[int, str] = {}
        out = []
        for key, k, entry in self._entries.get(house, []):
            if k in seen:
                raise InputError(self.path, f"$[{key!r}]", f"view index {k} of house {house} is also given by "
                                 f"{seen[k]!r}; two views would write one image")
            seen[k] = key
            if not isinstance(entry, dict):
                raise InputError(self.path, f"$[{key!r}]", "expected an object with a 'camera' entry")
            out.append(parse_camera(self.path, key, entry.get("camera", entry), k))
        if not out:
            odd = [k for k in self.bad_keys if k.startswith(house)]
            if odd:
                raise InputError(self.path, f"$[{odd[0]!r}]", "key must look like '<house uid>_<k>.jpg'")
        return sorted(out, key=lambda v: v.index)


def write_official(path: Path, views: dict[str, list[View]], aspect: float) -> None:
    """Sampled views into a camera file of the official format (OUT/camera_data.json), replacing the
    houses' earlier entries, so a run can be repeated with --cameras."""
    data = read_json(path) if path.exists() else {}
    for house, vs in views.items():
        data = {k: v for k, v in data.items() if not re.fullmatch(rf"{re.escape(house)}_\d+\.jpg", k)}
        for v in vs:
            data[f"{house}_{v.index}.jpg"] = {"scene_file": f"{house}.json", "camera": v.as_official(aspect)}
    write_json(path, dict(sorted(data.items())), indent=1)
