"""The stuff texture library and its per-room assignment with world-space UVs.

A room looks like one room: one texture per (seed, house, room, surface) is applied to every mesh of
that surface in the room, whatever its type (walls, pillars, reveals and linings are all wall; the
doorway's floor patch is floor), and it is drawn from the textures the manifest says suit the room's
type (tiles in bathrooms and kitchens, wood or carpet in bedrooms, plaster on most walls). Only a
`CustomizedFeatureWall` gets a texture of its own: the data says it is a feature wall. A mesh's room is
the room it faces (the point just in front of it lies on that room's floor), else the room that lists
it, else the nearest floor: real houses list some pillars and reveals under the neighbouring room.
UVs are world coordinates divided by the texture's physical tile size, so a 30 cm tile is 30 cm on
any wall.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np
from PIL import Image

from ..core import categories
from ..core.fingerprint import file_digest
from ..core.jsonio import read_json
from ..core.openings import FLAT_M, over_floor
from ..core.scene import Scene, StuffMesh

log = logging.getLogger(__name__)
BUNDLED = Path(str(files("front_render._textures")))  # the repository's textures/, shipped in the wheel
SURFACES = ("wall", "floor", "ceiling")
DEFAULT_TILE_M = 1.0
ANY = "any"
# 3D-FRONT room types (docs/front3d_format.md) -> the groups textures/manifest.json's `rooms` name
ROOM_GROUPS: dict[str, tuple[str, ...]] = {
    "bedroom": ("Bedroom", "MasterBedroom", "SecondBedroom", "KidsRoom", "ElderlyRoom", "NannyRoom"),
    "bathroom": ("Bathroom", "MasterBathroom", "SecondBathroom", "LaundryRoom"),
    "kitchen": ("Kitchen",),
    "living": ("LivingRoom", "DiningRoom", "LivingDiningRoom", "Library", "Lounge", "Office", "HomeCinema", "Den",
               "Studio", "Auditorium"),
    "hall": ("Hallway", "Corridor", "Aisle", "EntranceHallway", "Stairwell", "CloakRoom", "StorageRoom"),
}
_GROUP_OF = {t: g for g, ts in ROOM_GROUPS.items() for t in ts}
EXTERIOR = "exterior"  # the outside of the house (WallOuter): one look per house
WALL_LOOK = {"WallInner", "WallTop", "WallBottom", "Pocket", "Hole", "Column", "Beam", "Flue", "Front", "Back",
             "SlabSide", "ExtrusionCustomizedBackgroundWall"}


def room_group(room_type: str | None) -> str:
    return _GROUP_OF.get(room_type or "", "other")


@dataclass(frozen=True)
class Texture:
    name: str
    path: Path
    tile_m: float
    rooms: tuple[str, ...] = (ANY,)  # room groups it suits; () = feature walls only
    weight: float = 1.0
    feature: bool = False  # fit for a CustomizedFeatureWall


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
        self.by_class: dict[str, list[Texture]] = {c: [] for c in SURFACES}
        self.warnings: list[str] = []
        manifest = self.root / "manifest.json"
        meta: dict = {}
        if manifest.exists():
            meta = {(t["class"], Path(t["file"]).name): t for t in read_json(manifest)}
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
                t = meta.get((cls, p.name), {})
                self.by_class[cls].append(Texture(p.stem, p.resolve(), float(t.get("tile_m", DEFAULT_TILE_M)),
                                                  tuple(t.get("rooms", (ANY,))), float(t.get("weight", 1.0)),
                                                  bool(t.get("feature", False))))
        for cls, ts in self.by_class.items():
            if not ts:
                self.warnings.append(f"no usable {cls} textures in {self.root}; plain colours used")
                log.warning("no usable %s textures in %s; plain colours used", cls, self.root)

    def fingerprint(self) -> list:
        """What identifies the library's effect on pixels: per class, each texture's name, content, tile
        and where it may go (not its folder: the same library elsewhere is the same library)."""
        return [[c, t.path.name, file_digest(t.path), t.tile_m, list(t.rooms), t.weight, t.feature]
                for c, ts in self.by_class.items() for t in ts]

    def choose(self, seed: int, house: str, room: str | None, surface: str, group: str = "other") -> Texture | None:
        """The texture of one surface ("wall", "floor", "ceiling" or "feature") of one room: weighted among
        those that suit the room's group (all of the class when none does), the same for every call."""
        cls = "wall" if surface == "feature" else surface
        every = self.by_class.get(cls, [])
        if surface == "feature":
            options = [t for t in every if t.feature]
        else:
            options = [t for t in every if ANY in t.rooms or group in t.rooms]
        options = options or every
        if not options:
            return None
        h = hashlib.sha256(f"{seed}/{house}/{room}/{surface}".encode()).digest()
        x = int.from_bytes(h[:4], "little") / 2**32 * sum(t.weight for t in options)
        for t in options:
            x -= t.weight
            if x < 0:
                return t
        return options[-1]

    def assign(self, scene: Scene, seed: int) -> dict[str, dict]:
        """mesh uid -> {"texture": path, "loop_uvs": (3T, 2) array} for every mesh with a room surface."""
        types = {r.instance_id: r.room_type for r in scene.rooms}
        rooms = RoomFinder(scene)
        out = {}
        for m in scene.stuff:
            surface = surface_of(m)
            if surface is None:
                continue
            room = EXTERIOR if m.mesh_type == "WallOuter" else rooms.room_of(m)
            tex = self.choose(seed, scene.uid, room, surface, room_group(types.get(room or "")))
            if tex is not None:
                out[m.uid] = {"texture": str(tex.path), "loop_uvs": world_uvs(m, tex.tile_m)}
        return out


def surface_of(m: StuffMesh) -> str | None:
    """Which of a room's surfaces a mesh looks like: "wall", "floor", "ceiling", "feature", or None
    (doors, windows, baseboards, cabinets keep their own colour)."""
    if m.mesh_type == "CustomizedFeatureWall":
        return "feature"
    if m.mesh_type == "Floor" or (m.mesh_type == "Hole" and np.ptp(m.vertices[:, 1]) < FLAT_M):
        return "floor"
    if categories.stuff_class(m.mesh_type) == categories.CEILING:
        return "ceiling"
    if m.mesh_type in WALL_LOOK or m.mesh_type == "WallOuter":
        return "wall"
    return None


class RoomFinder:
    """Which room a layout mesh belongs to, by the rooms' floors (x, z)."""

    STEP_M = 0.05

    def __init__(self, scene: Scene):
        floors = [(m.room, m.vertices[m.faces]) for m in scene.stuff if m.mesh_type == "Floor" and m.room]
        self.rooms = [r for r, _ in floors]
        self.tris = [t for _, t in floors]

    def _containing(self, p: np.ndarray) -> list[str]:
        return [room for room, t in zip(self.rooms, self.tris, strict=True) if over_floor(p, t)]

    def _nearest(self, p: np.ndarray) -> str | None:
        if not self.rooms:
            return None
        dist = [float(np.min(np.linalg.norm(t[:, :, [0, 2]].reshape(-1, 2) - p[[0, 2]], axis=1))) for t in self.tris]
        return self.rooms[int(np.argmin(dist))]

    def room_of(self, m: StuffMesh) -> str | None:
        if m.mesh_type == "Floor" or not self.rooms:
            return m.room
        tri = m.vertices[m.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # area-weighted
        area = np.linalg.norm(n, axis=1)
        centre = (tri.mean(1) * area[:, None]).sum(0) / max(area.sum(), 1e-12)
        nh = n.sum(0) * [1, 0, 1]
        if np.linalg.norm(nh) > 0.5 * area.sum():  # it faces one way: that side's room
            step = nh / np.linalg.norm(nh) * self.STEP_M
            for p in (centre + step, centre - step):
                if found := self._containing(p):
                    return m.room if m.room in found else found[0]
        elif found := self._containing(centre):  # floors, ceilings, pillars: where they stand
            return m.room if m.room in found else found[0]
        return m.room or self._nearest(centre)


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
