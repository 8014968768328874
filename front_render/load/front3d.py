"""3D-FRONT house JSON + 3D-FUTURE root -> validated Scene.

Real files are messy (docs/front3d_format.md): numbers as strings, null uvs, junk normals,
dangling refs, duplicate furniture, unshipped models, Chinese labels, absurd scales. Structural
damage raises InputError naming file and JSON path; per-object problems are skipped and counted.
"""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import numpy as np

from ..core import categories, openings
from ..core.conventions import object_to_world
from ..core.errors import InputError
from ..core.jsonio import read_json
from ..core.scene import Instance, Room, Scene, StuffMesh, Warnings

log = logging.getLogger(__name__)

MAX_HOUSE_BYTES = 512 << 20  # real 3D-FRONT houses are at most tens of MB: a bigger file is not one
SAFE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
SCALE_RANGE = (1e-3, 20.0)


def safe_id(value, file, field: str) -> str:
    """An id that is used as a file or folder name: no separators, no '..', nothing hidden."""
    if not isinstance(value, str) or not SAFE_ID.match(value) or ".." in value:
        raise InputError(file, field, f"unsafe or malformed id {value!r} (must be a plain folder name)")
    return value


def load_model_info(path: Path | None) -> dict[str, str | None]:
    """model_id -> category string from 3D-FUTURE's model_info.json (a list of dicts)."""
    if path is None or not Path(path).exists():
        return {}
    data = read_json(Path(path))
    if not isinstance(data, list):
        raise InputError(path, "$", f"expected a list of models, got {type(data).__name__}")
    out = {}
    for i, m in enumerate(data):
        if not isinstance(m, dict) or not isinstance(m.get("model_id"), str):
            raise InputError(path, f"[{i}].model_id", "missing or not a string")
        out[m["model_id"]] = m.get("category")
    return out


class _Reader:
    """Typed access to one house JSON that reports the JSON path of every problem."""

    def __init__(self, file: Path):
        self.file = file

    def get(self, obj: dict, key: str, path: str, kind, default=...):
        if key not in obj:
            if default is not ...:
                return default
            raise InputError(self.file, f"{path}.{key}", "missing key")
        val = obj[key]
        if not isinstance(val, kind) or isinstance(val, bool) and kind is not bool:
            name = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
            raise InputError(self.file, f"{path}.{key}", f"expected {name}, got {type(val).__name__}")
        return val

    def numbers(self, obj: dict, key: str, path: str, n: int | None = None) -> np.ndarray:
        """A flat list of numbers (strings like "-0.70770" accepted, as real Cabinet meshes use)."""
        out = self.numbers_or_none(obj, key, path, n, allow_null=False)
        assert out is not None
        return out

    def numbers_or_none(self, obj: dict, key: str, path: str, n: int | None = None,
                        allow_null: bool = True) -> np.ndarray | None:
        """numbers(), or None when the list holds a null (real uv lists do)."""
        raw = self.get(obj, key, path, list)
        if n is not None and len(raw) != n:
            raise InputError(self.file, f"{path}.{key}", f"expected {n} numbers, got {len(raw)}")
        out = np.empty(len(raw))
        for i, v in enumerate(raw):
            if v is None and allow_null:
                return None
            if isinstance(v, bool) or not isinstance(v, (int, float, str)):
                raise InputError(self.file, f"{path}.{key}[{i}]", f"expected a number, got {type(v).__name__}")
            try:
                out[i] = float(v)
            except ValueError:
                raise InputError(self.file, f"{path}.{key}[{i}]", f"not a number: {v!r}") from None
        return out


def load_house(house_json: Path, future_root: Path, model_info: dict | None = None,
               expect_uid: str | None = None) -> Scene:
    """`expect_uid`: the id the house is rendered under (its file name); `$.uid` must equal it."""
    house_json = Path(house_json)
    data = read_json(house_json, max_bytes=MAX_HOUSE_BYTES)
    r = _Reader(house_json)
    if not isinstance(data, dict):
        raise InputError(house_json, "$", f"expected an object, got {type(data).__name__}")
    uid = safe_id(r.get(data, "uid", "$", str), house_json, "$.uid")
    if expect_uid is not None and uid != expect_uid:
        raise InputError(house_json, "$.uid", f"uid {uid!r} differs from the file name {expect_uid!r}.json; "
                         "rename the file or fix the uid (a house id must be unique and stable)")
    warnings = Warnings()
    furniture = _by_uid(r, data, "furniture", warnings)
    meshes = _by_uid(r, data, "mesh", None)
    materials = {m["uid"]: m for m in r.get(data, "material", "$", list, default=[])
                 if isinstance(m, dict) and isinstance(m.get("uid"), str)}
    walk = _RoomWalk(r, furniture, meshes, Path(future_root), model_info or {}, warnings)
    for ri, room in enumerate(r.get(r.get(data, "scene", "$", dict), "room", "$.scene", list)):
        walk.room(room, f"$.scene.room[{ri}]")
    stuff = [mesh for muid, m in meshes.items()
             if (mesh := _stuff_mesh(r, m, muid, walk.mesh_room.get(muid), materials, warnings)) is not None]
    stuff, found = openings.resolve(stuff)
    s = Scene(uid, house_json, walk.rooms, stuff, walk.things, walk.void, warnings, furniture_refs=walk.refs,
              openings=found)
    log.debug("loaded %s: %d things, %d void, %d stuff meshes", uid, len(s.things), len(s.void), len(stuff))
    return s


def _by_uid(r: _Reader, data: dict, key: str, warnings: Warnings | None) -> dict[str, dict]:
    """`$.furniture` / `$.mesh` entries by uid, first kept (with a warning for furniture, whose
    duplicates real files have), each remembering its JSON path."""
    out: dict[str, dict] = {}
    for i, f in enumerate(r.get(data, key, "$", list)):
        p = f"$.{key}[{i}]"
        if not isinstance(f, dict):
            raise InputError(r.file, p, "expected an object")
        fuid = r.get(f, "uid", p, str)
        if key == "furniture":
            r.get(f, "jid", p, str)
        if fuid in out:
            if warnings is not None:
                warnings.add("duplicate_furniture_uid", f"{p}: uid {fuid} already defined; first kept")
            continue
        out[fuid] = f | {"_path": p}
    return out


class _RoomWalk:
    """Walks rooms' children: furniture refs become instances, mesh refs give each mesh its room."""

    def __init__(self, r: _Reader, furniture: dict, meshes: dict, future_root: Path, model_info: dict,
                 warnings: Warnings):
        self.r, self.furniture, self.meshes = r, furniture, meshes
        self.future_root, self.model_info, self.warnings = future_root, model_info, warnings
        self.rooms: list[Room] = []
        self.things: list[Instance] = []
        self.void: list[Instance] = []
        self.mesh_room: dict[str, str] = {}
        self.keys: set[str] = set()
        self.refs = 0

    def room(self, room, rp: str) -> None:
        r = self.r
        if not isinstance(room, dict):
            raise InputError(r.file, rp, "expected an object")
        rid = r.get(room, "instanceid", rp, str)
        children = r.get(room, "children", rp, list)
        self.rooms.append(Room(rid, r.get(room, "type", rp, str, default=""), len(children)))
        for ci, child in enumerate(children):
            cp = f"{rp}.children[{ci}]"
            if not isinstance(child, dict):
                raise InputError(r.file, cp, "expected an object")
            ref = r.get(child, "ref", cp, str)
            if ref in self.furniture:
                self.refs += fur_is_valid(self.furniture[ref])
                inst = _instance(r, child, cp, rid, self.furniture[ref], self.future_root, self.model_info,
                                 self.warnings)
                if inst is not None:
                    self._add(inst, ci, cp)
            elif ref in self.meshes:
                self.mesh_room.setdefault(ref, rid)
            else:
                self.warnings.add("dangling_ref", f"{cp}: ref {ref!r} is in neither furniture nor mesh")

    def _add(self, inst: Instance, ci: int, cp: str) -> None:
        key, n = inst.instance_key, 1
        while inst.instance_key in self.keys:  # a new suffix each pass: always terminates
            inst.instance_key = f"{key}#{ci}" if n == 1 else f"{key}#{ci}.{n}"
            n += 1
            self.warnings.add("duplicate_instance_key", f"{cp}: key {key} reused")
        self.keys.add(inst.instance_key)
        (self.things if inst.category_id else self.void).append(inst)


def fur_is_valid(fur: dict) -> bool:
    return fur.get("valid") is not False


def _inside(path: Path, root: Path) -> bool:
    """`path` resolves (symlinks followed) to a place inside `root`."""
    try:
        return path.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError):
        return False


def _instance(r: _Reader, child, cp, rid, fur, future_root, model_info, warnings) -> Instance | None:
    fp = fur["_path"]
    jid = safe_id(fur["jid"], r.file, f"{fp}.jid")
    if fur.get("valid") is False:
        warnings.add("invalid_model", f"{fp}: jid {jid} has valid=false")
        return None
    model_dir = future_root / jid
    if not (model_dir / "raw_model.obj").is_file():
        warnings.add("missing_model", f"{fp}: no {jid}/raw_model.obj under the 3D-FUTURE root")
        return None
    if not all(_inside(p, future_root) for p in (model_dir, model_dir / "raw_model.obj", model_dir / "texture.png")):
        warnings.add("missing_model", f"{fp}: {jid} links to a place outside the 3D-FUTURE root; skipped")
        return None
    pos = r.numbers(child, "pos", cp, 3)
    rot = r.numbers(child, "rot", cp, 4)
    scale = r.numbers(child, "scale", cp, 3)
    if not all(math.isfinite(v) for v in (*pos, *rot)) or np.linalg.norm(rot) < 1e-6:
        warnings.add("bad_transform", f"{cp}: non-finite pos/rot or zero quaternion")
        return None
    if not all(math.isfinite(s) and SCALE_RANGE[0] <= abs(s) <= SCALE_RANGE[1] for s in scale):
        warnings.add("bad_scale", f"{cp}: scale {scale.tolist()} outside {SCALE_RANGE}")
        return None
    # model_info (by model id) is authoritative; the house's own string only when it has no entry.
    label = model_info.get(jid)
    label = label if isinstance(label, str) else fur.get("category")
    cid = categories.thing_id(label)
    child_id = child.get("instanceid") if isinstance(child.get("instanceid"), str) else f"child-{cp.rsplit('[', 1)[1][:-1]}"
    return Instance(
        instance_key=f"{rid}/{child_id}",
        jid=jid,
        category_id=cid,
        room=rid,
        object_to_world=object_to_world(pos, rot, scale),
        model_dir=model_dir,
        lamp=categories.lamp_kind(label),
    )


def _stuff_mesh(r: _Reader, m, muid, room, materials, warnings) -> StuffMesh | None:
    p = m["_path"]
    mtype = r.get(m, "type", p, str)
    xyz = r.numbers(m, "xyz", p)
    faces = r.numbers(m, "faces", p)
    if len(xyz) % 3 or len(faces) % 3:
        raise InputError(r.file, f"{p}.xyz/faces", f"lengths {len(xyz)}/{len(faces)} are not multiples of 3")
    if not np.all(np.isfinite(xyz)):
        raise InputError(r.file, f"{p}.xyz", "non-finite coordinate")
    n = len(xyz) // 3
    if len(faces) == 0 or n == 0:
        warnings.add("empty_mesh", f"{p}: no faces")
        return None
    if not np.all(np.isfinite(faces)):
        raise InputError(r.file, f"{p}.faces", "non-finite face index")
    if faces.min() < 0 or faces.max() >= n or np.any(faces != np.round(faces)):  # before the cast: 1e30 overflows
        raise InputError(r.file, f"{p}.faces", f"face index outside 0..{n - 1} or not an integer")
    fi = faces.astype(np.int64)
    uvs = None
    if "uv" in m and m["uv"] is not None:
        uv = r.numbers_or_none(m, "uv", p)
        if uv is None:
            warnings.add("null_uv", f"{p}: uv contains null; planar mapping used")
        elif len(uv) == 2 * n and np.all(np.isfinite(uv)):
            uvs = uv.reshape(n, 2)
        else:
            warnings.add("bad_uv", f"{p}: uv length {len(uv)} != 2*{n}")
    mat = m.get("material") if isinstance(m.get("material"), str) else ""
    color = (0.8, 0.8, 0.8)
    c = materials.get(mat, {}).get("color")
    if isinstance(c, list) and len(c) >= 3 and all(isinstance(v, (int, float)) for v in c[:3]):
        red, green, blue = (min(max(float(v) / 255.0, 0.0), 1.0) for v in c[:3])
        color = (red, green, blue)
    return StuffMesh(muid, mtype, categories.stuff_class(mtype), room, xyz.reshape(n, 3), fi.reshape(-1, 3),
                     uvs, color)


def summary(scene: Scene) -> dict:
    """What `front-render inspect --json` prints."""
    stuff_counts: dict[str, int] = {}
    for m in scene.stuff:
        name = categories.BY_ID[m.category_id].name if m.category_id else "void"
        stuff_counts[name] = stuff_counts.get(name, 0) + 1
    return {
        "uid": scene.uid,
        "rooms": [{"instanceid": r.instance_id, "type": r.room_type, "children": r.n_children} for r in scene.rooms],
        "things": [{"instance_key": t.instance_key, "jid": t.jid, "category_id": t.category_id,
                    "category": categories.BY_ID[t.category_id].name, "room": t.room,
                    "object_to_world": t.object_to_world.round(9).tolist()} for t in scene.things],
        "stuff": stuff_counts,
        "void": [{"instance_key": v.instance_key, "jid": v.jid} for v in scene.void],
        "warnings": scene.warnings.as_dict(),
    }
