"""The stuff texture library and its per-room assignment with world-space UVs.

A texture is chosen per (seed, house, room, stuff class), so walls of one room match. UVs are world
coordinates divided by the texture's physical tile size, so a 30 cm tile is 30 cm on any wall.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from . import categories
from .scene import Scene, StuffMesh

log = logging.getLogger(__name__)
BUNDLED = Path(__file__).resolve().parent.parent / "textures"
CLASS_NAMES = {categories.WALL: "wall", categories.FLOOR: "floor", categories.CEILING: "ceiling"}
DEFAULT_TILE_M = 1.0


@dataclass(frozen=True)
class Texture:
    name: str
    cls: str
    path: Path
    tile_m: float


def _readable(path: Path) -> bool:
    try:
        with Image.open(path) as im:
            im.verify()
        return True
    except (OSError, SyntaxError, ValueError):
        return False


class TextureLibrary:
    def __init__(self, root: Path = BUNDLED):
        self.root = Path(root)
        self.by_class: dict[str, list[Texture]] = {c: [] for c in CLASS_NAMES.values()}
        self.warnings: list[str] = []
        manifest = self.root / "manifest.json"
        tile = {}
        if manifest.exists():
            for t in json.loads(manifest.read_text()):
                tile[(t["class"], Path(t["file"]).name)] = float(t["tile_m"])
        for cls in self.by_class:
            folder = self.root / cls
            if not folder.is_dir():
                continue
            for p in sorted(folder.iterdir()):
                if p.suffix.lower() not in (".png", ".jpg", ".jpeg"):
                    continue
                if not _readable(p):
                    self.warnings.append(f"texture {p} is unreadable; skipped")
                    log.warning("texture %s is unreadable; skipped", p)
                    continue
                self.by_class[cls].append(Texture(p.stem, cls, p.resolve(), tile.get((cls, p.name), DEFAULT_TILE_M)))
        for cls, ts in self.by_class.items():
            if not ts:
                self.warnings.append(f"no usable {cls} textures in {self.root}; plain colours used")
                log.warning("no usable %s textures in %s; plain colours used", cls, self.root)

    def choose(self, seed: int, house: str, room: str | None, category_id: int) -> Texture | None:
        options = self.by_class.get(CLASS_NAMES.get(category_id, ""), [])
        if not options:
            return None
        h = hashlib.sha256(f"{seed}/{house}/{room}/{category_id}".encode()).digest()
        return options[int.from_bytes(h[:4], "little") % len(options)]

    def assign(self, scene: Scene, seed: int) -> dict[str, dict]:
        """mesh uid -> {"texture": path, "loop_uvs": (3T, 2) array} for every wall/floor/ceiling mesh."""
        out = {}
        for m in scene.stuff:
            tex = self.choose(seed, scene.uid, m.room, m.category_id)
            if tex is not None:
                out[m.uid] = {"texture": str(tex.path), "name": tex.name, "loop_uvs": world_uvs(m, tex.tile_m)}
        return out


def world_uvs(mesh: StuffMesh, tile_m: float) -> np.ndarray:
    """Per face-corner UVs from world coordinates: floors/ceilings use (x, z); vertical faces use
    (distance along the wall, height). Per corner, so shared vertices at wall corners don't smear."""
    tri = mesh.vertices[mesh.faces]  # (T, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.where(norm > 0, norm, 1)
    horizontal = np.abs(n[:, 1]) > 0.7
    tangent = np.stack([-n[:, 2], np.zeros(len(n)), n[:, 0]], axis=1)
    tl = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = tangent / np.where(tl > 0, tl, 1)
    u_wall = np.einsum("tkc,tc->tk", tri, tangent)
    u = np.where(horizontal[:, None], tri[:, :, 0], u_wall)
    v = np.where(horizontal[:, None], tri[:, :, 2], tri[:, :, 1])
    return (np.stack([u, v], axis=-1) / tile_m).reshape(-1, 2)
