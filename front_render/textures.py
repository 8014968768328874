"""The stuff texture library and its per-room assignment with world-space UVs.

A texture is chosen per (seed, house, room, stuff class), so walls of one room match. UVs are world
coordinates divided by the texture's physical tile size, so a 30 cm tile is 30 cm on any wall.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np
from PIL import Image

from . import categories
from .fingerprint import file_digest
from .jsonio import read_json
from .scene import Scene, StuffMesh

log = logging.getLogger(__name__)
BUNDLED = Path(str(files("front_render._textures")))  # the repository's textures/, shipped in the wheel
CLASS_NAMES = {categories.WALL: "wall", categories.FLOOR: "floor", categories.CEILING: "ceiling"}
DEFAULT_TILE_M = 1.0


@dataclass(frozen=True)
class Texture:
    name: str
    path: Path
    tile_m: float


DEFAULT_MAX_PIXELS = 8192 * 8192


def image_problem(path: Path, max_pixels: int = DEFAULT_MAX_PIXELS) -> str | None:
    """None when the file decodes fully as an image of at most `max_pixels`, else what is wrong.
    Decoded here, in the parent, because Blender loads images lazily and renders a broken one magenta
    without raising."""
    try:
        with Image.open(path) as im:
            w, h = im.size
            if w * h > max_pixels:
                return f"{w}x{h} pixels is more than the limit of {max_pixels} (--max-texture-pixels)"
            im.load()
    except FileNotFoundError:
        return "file not found"
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as e:
        return f"not a readable image ({type(e).__name__}: {str(e)[:120]})"
    return None


class TextureLibrary:
    def __init__(self, root: Path = BUNDLED, max_pixels: int = DEFAULT_MAX_PIXELS):
        self.root = Path(root)
        self.by_class: dict[str, list[Texture]] = {c: [] for c in CLASS_NAMES.values()}
        self.warnings: list[str] = []
        manifest = self.root / "manifest.json"
        tile = {}
        if manifest.exists():
            for t in read_json(manifest):
                tile[(t["class"], Path(t["file"]).name)] = float(t["tile_m"])
        for cls in self.by_class:
            folder = self.root / cls
            if not folder.is_dir():
                continue
            for p in sorted(folder.iterdir()):
                if p.suffix.lower() not in (".png", ".jpg", ".jpeg"):
                    continue
                if problem := image_problem(p, max_pixels):
                    self.warnings.append(f"texture {p}: {problem}; skipped")
                    log.warning("texture %s: %s; skipped", p, problem)
                    continue
                self.by_class[cls].append(Texture(p.stem, p.resolve(), tile.get((cls, p.name), DEFAULT_TILE_M)))
        for cls, ts in self.by_class.items():
            if not ts:
                self.warnings.append(f"no usable {cls} textures in {self.root}; plain colours used")
                log.warning("no usable %s textures in %s; plain colours used", cls, self.root)

    def fingerprint(self) -> list:
        """What identifies the library's effect on pixels: per class, each texture's name, content and tile
        (not its folder: the same library elsewhere is the same library)."""
        return [[c, t.path.name, file_digest(t.path), t.tile_m] for c, ts in self.by_class.items() for t in ts]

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
                out[m.uid] = {"texture": str(tex.path), "loop_uvs": world_uvs(m, tex.tile_m)}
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
