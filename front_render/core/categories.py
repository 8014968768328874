"""The one category table: 34 official 3D-FUTURE things, the stuff classes of each class set, the
mesh-type table and the lamps that emit under natural lighting.

Thing ids 1-34 follow the official 3D-FUTURE challenge order. Each class lists every source string
(old and new model_info spellings, case-insensitive) that maps to it, so a house labelled with either
release gets one id.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import UsageError

VOID = 0
WALL, FLOOR, CEILING = 35, 36, 37
DOOR, WINDOW = 38, 39  # --classes extended only
CLASS_SETS = ("seed", "extended")


@dataclass(frozen=True)
class Category:
    id: int
    name: str
    supercategory: str
    color: tuple[int, int, int]
    isthing: bool
    sources: tuple[str, ...] = ()

    def as_coco(self) -> dict:
        return {"id": self.id, "name": self.name, "supercategory": self.supercategory,
                "isthing": int(self.isthing), "color": list(self.color)}


def _t(id_: int, name: str, sup: str, color: tuple[int, int, int], *extra: str) -> Category:
    return Category(id_, name, sup, color, True, (name, *extra))


CATEGORIES: tuple[Category, ...] = (
    _t(1, "Children Cabinet", "Cabinet/Shelf/Desk", (220, 20, 60)),
    _t(2, "Nightstand", "Cabinet/Shelf/Desk", (119, 11, 32)),
    _t(3, "Bookcase / jewelry Armoire", "Cabinet/Shelf/Desk", (0, 0, 142)),
    _t(4, "Wardrobe", "Cabinet/Shelf/Desk", (0, 0, 230)),
    _t(5, "Tea Table", "Cabinet/Shelf/Desk", (106, 0, 228), "Coffee Table"),
    _t(6, "Corner/Side Table", "Cabinet/Shelf/Desk", (0, 60, 100)),
    _t(7, "Sideboard / Side Cabinet / Console", "Cabinet/Shelf/Desk", (0, 80, 100),
       "Sideboard / Side Cabinet / Console Table", "Console Table"),
    _t(8, "Wine Cooler", "Cabinet/Shelf/Desk", (0, 0, 70), "Wine Cabinet"),
    _t(9, "TV Stand", "Cabinet/Shelf/Desk", (0, 0, 192)),
    _t(10, "Drawer Chest / Corner cabinet", "Cabinet/Shelf/Desk", (250, 170, 30)),
    _t(11, "Shelf", "Cabinet/Shelf/Desk", (100, 170, 30)),
    _t(12, "Round End Table", "Cabinet/Shelf/Desk", (220, 220, 0)),
    _t(13, "Double Bed", "Bed", (175, 116, 175), "King-size Bed"),
    _t(14, "Bunk Bed", "Bed", (250, 0, 30)),
    _t(15, "Bed Frame", "Bed", (165, 42, 42)),
    _t(16, "Single bed", "Bed", (255, 77, 255)),
    _t(17, "Kids Bed", "Bed", (0, 226, 252)),
    _t(18, "Dining Chair", "Chair", (182, 182, 255)),
    _t(19, "Lounge Chair / Book-chair / Computer Chair", "Chair", (0, 82, 0),
       "Lounge Chair / Cafe Chair / Office Chair"),
    _t(20, "Dressing Chair", "Chair", (120, 166, 157)),
    _t(21, "Classic Chinese Chair", "Chair", (110, 76, 0)),
    _t(22, "Barstool", "Chair", (174, 57, 255)),
    _t(23, "Dressing Table", "Table", (199, 100, 0)),
    _t(24, "Dining Table", "Table", (72, 0, 118)),
    _t(25, "Desk", "Table", (255, 179, 240)),
    _t(26, "Three-Seat / Multi-person sofa", "Sofa", (0, 125, 92), "Three-Seat / Multi-seat Sofa"),
    _t(27, "armchair", "Sofa", (209, 0, 151)),
    _t(28, "Two-seat Sofa", "Sofa", (188, 208, 182), "Loveseat Sofa"),
    _t(29, "L-shaped Sofa", "Sofa", (0, 220, 176)),
    _t(30, "Lazy Sofa", "Sofa", (255, 99, 164)),
    _t(31, "Chaise Longue Sofa", "Sofa", (92, 0, 73)),
    _t(32, "Footstool / Sofastool / Bed End Stool / Stool", "Pier/Stool", (133, 129, 255)),
    _t(33, "Pendant Lamp", "Lighting", (78, 180, 255)),
    _t(34, "Ceiling Lamp", "Lighting", (0, 228, 0)),
    Category(WALL, "wall", "structure", (102, 102, 156), False),
    Category(FLOOR, "floor", "structure", (152, 251, 152), False),
    Category(CEILING, "ceiling", "structure", (70, 130, 180), False),
)
EXTENDED: tuple[Category, ...] = (
    Category(DOOR, "door", "opening", (200, 140, 60), False),
    Category(WINDOW, "window", "opening", (90, 200, 230), False),
)

BY_ID: dict[int, Category] = {c.id: c for c in CATEGORIES + EXTENDED}
THING_IDS: tuple[int, ...] = tuple(c.id for c in CATEGORIES if c.isthing)
LAYOUT_IDS: tuple[int, ...] = (WALL, FLOOR, CEILING)  # what layout depth shows, in every class set (= the seed's stuff)


def class_set(classes: str) -> tuple[Category, ...]:
    """Every category of a dataset built with `--classes`: the seed's 37, or those plus door and window."""
    if classes not in CLASS_SETS:
        raise UsageError(f"--classes: must be one of {', '.join(CLASS_SETS)}, not {classes!r}")
    return CATEGORIES + (EXTENDED if classes == "extended" else ())


def stuff_ids(classes: str = "seed") -> tuple[int, ...]:
    """The stuff classes of a class set (LAYOUT_IDS plus door and window in `extended`)."""
    return tuple(c.id for c in class_set(classes) if not c.isthing)


# Object pass index (= panoptic segment id) of stuff: base + category id. Things are 1..N per house, so
# the two can never collide, and a stuff segment id says its class.
STUFF_PASS_BASE = 30000


def stuff_pass_index(category_id: int) -> int:
    return STUFF_PASS_BASE + category_id if category_id else 0


def _norm(s: str) -> str:
    return " ".join(s.lower().replace(" / ", "/").replace("/", " / ").split())


_SOURCE_TO_ID: dict[str, int] = {_norm(s): c.id for c in CATEGORIES if c.isthing for s in c.sources}


def thing_id(label: str | None) -> int:
    """Category id of a model_info / house-JSON string, VOID for anything outside the 34 classes."""
    if not isinstance(label, str):
        return VOID
    return _SOURCE_TO_ID.get(_norm(label), VOID)


# Layout mesh types -> stuff class. Checked in order: exact names first, then substrings. What becomes
# of every type 3D-FRONT holds, and why, is the table in docs/front3d_format.md (a test keeps them equal).
_MESH_EXACT: dict[str, int] = {
    "Floor": FLOOR,
    "Ceiling": CEILING,
    "WallInner": WALL, "WallOuter": WALL, "WallTop": WALL, "WallBottom": WALL,
    "CustomizedFeatureWall": WALL, "ExtrusionCustomizedBackgroundWall": WALL,
    "Baseboard": WALL,  # a 10 cm strip on the wall's foot: a person calls it wall, and it hides the wall there
}
_MESH_SUBSTRING: tuple[tuple[str, int], ...] = (("ceiling", CEILING),)
# --classes extended: the opening meshes (door/window furniture is never shipped: only these exist)
_MESH_EXTENDED: dict[str, int] = {"Door": DOOR, "Window": WINDOW, "BayWindow": WINDOW}


def stuff_class(mesh_type: str, classes: str = "seed") -> int:
    """Stuff id of a layout mesh type; holes, cabinets, cornices... are VOID, and so are doors and
    windows in the seed's class set."""
    if mesh_type in _MESH_EXACT:
        return _MESH_EXACT[mesh_type]
    if classes == "extended" and mesh_type in _MESH_EXTENDED:
        return _MESH_EXTENDED[mesh_type]
    low = mesh_type.lower()
    for key, cid in _MESH_SUBSTRING:
        if key in low:
            return cid
    return VOID


def stuff_index(category_id: int) -> int:
    """1..3 for wall/floor/ceiling (4, 5 for door, window) in detectron2's separated panoptic PNG
    (0 = thing, 255 = void): the seed's values do not move when the extended set adds classes."""
    return stuff_ids("extended").index(category_id) + 1


# Lamps that emit under --lighting natural/mixed: model_info category -> power in W (Blender's radiant
# watts, spread over the lamp's surface). Pendant and ceiling lamps light a room; floor and wall lamps
# are accents. Floor and Wall Lamp are not among the 34 things: they emit but stay void.
LAMP_POWER: dict[str, float] = {"pendant lamp": 60.0, "ceiling lamp": 80.0, "floor lamp": 40.0, "wall lamp": 25.0}


def lamp_kind(label: str | None) -> str | None:
    """The LAMP_POWER key of a model_info / house-JSON category string, None for anything else."""
    if not isinstance(label, str):
        return None
    key = _norm(label)
    return key if key in LAMP_POWER else None
