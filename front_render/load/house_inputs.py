"""What a house is made of, by content: its file, and the 3D-FUTURE models and labels it uses.

A house's fingerprint must change when any byte that shapes its output changes (an edited model, a
replaced texture, a relabelled model_info entry) and must not change when the same files are moved to
another place. So every input is named by a content digest, never by its path. Hashing a real house
(tens of models, a few hundred MB) costs about a second, so digests are cached in OUT by path, size,
modification time and inode change time: a rerun over thousands of houses hashes only what changed.
The change time matters: `cp -p`, `touch -r` or an archive re-extracted over the files keep size and
mtime, but no user call can set a ctime, which moves on every write, rename or chmod.
"""

from __future__ import annotations

import logging
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from ..core.atomic import write_json
from ..core.errors import InputError
from ..core.fingerprint import file_digest
from ..core.jsonio import read_json
from ..core.raw_contract import bytes_digest
from .front3d import MAX_HOUSE_BYTES, SAFE_ID, safe_id

log = logging.getLogger(__name__)
CACHE_VERSION = 2  # 2: entries carry the inode change time
MODEL_FILES = ("raw_model.obj", "texture.png")  # what the loader and the worker read of a model
HOUSE_KEYS = ("uid", "mesh", "furniture", "scene")  # a JSON object with all of them is a house (maybe a bad one)


class NotAHouse(Exception):
    """A JSON file in --front that is not a 3D-FRONT house (notes, a config): skipped, never a house."""


@dataclass(frozen=True)
class HouseFile:
    uid: str
    digest: str
    jids: tuple[str, ...]  # every furniture model it names (valid ones with a safe jid)


class InputDigests:
    """Content digests of input files, cached in one JSON file (OUT/.input_digests.json)."""

    def __init__(self, cache: Path | None = None):
        self.cache_path = cache
        self.entries: dict[str, dict] = {}
        self.hashed_bytes = 0  # what this run had to read (the rest came from the cache)
        if cache is not None and cache.is_file():
            try:
                d = read_json(cache)
                if isinstance(d, dict) and d.get("version") == CACHE_VERSION and isinstance(d.get("files"), dict):
                    self.entries = d["files"]
            except InputError:
                log.warning("%s: unreadable digest cache; every input is hashed again", cache)

    def _entry(self, path: Path) -> tuple[dict | None, os.stat_result | None]:
        try:
            st = os.stat(path)
        except OSError:
            return None, None
        e = self.entries.get(str(path))
        if e is not None and e.get("stat") == _stamp(st):
            return e, st
        return None, st

    def file(self, path: Path) -> str:
        """The file's digest; "absent" when it is not a regular file."""
        path = Path(path)
        e, st = self._entry(path)
        if e is not None:
            return e["digest"]
        if st is None or not path.is_file():
            return "absent"
        d = file_digest(path)
        self.hashed_bytes += st.st_size
        self.entries[str(path)] = {"stat": _stamp(st), "digest": d}
        return d

    def house(self, path: Path) -> HouseFile:
        """The house file's digest and models. InputError: unreadable, or its $.uid is not its name;
        NotAHouse: valid JSON that is no house."""
        path = Path(path)
        e, st = self._entry(path)
        if st is None and path.is_symlink():
            raise NotAHouse(f"{path}: a symbolic link to nothing; skipped")
        if st is not None and not stat.S_ISREG(st.st_mode):
            raise NotAHouse(f"{path}: not a regular file (a folder?); skipped")
        if st is not None and st.st_size == 0:
            raise NotAHouse(f"{path}: an empty file; skipped")
        if e is None or "house" not in e:
            if st is None:
                raise InputError(path, "$", "file not found")
            if st.st_size > MAX_HOUSE_BYTES:
                raise InputError(path, "$", f"{st.st_size} bytes, more than a house file may have ({MAX_HOUSE_BYTES})")
            raw = path.read_bytes()
            self.hashed_bytes += len(raw)
            e = {"stat": _stamp(st), "digest": bytes_digest(raw),
                 "house": _house_summary(read_json(path, raw))}
            self.entries[str(path)] = e
        summary = e["house"]
        if "not_a_house" in summary:
            raise NotAHouse(f"{path}: not a 3D-FRONT house ({summary['not_a_house']}); skipped")
        uid = safe_id(summary["uid"], path, "$.uid")
        if uid != path.stem:
            raise InputError(path, "$.uid", f"uid {uid!r} differs from the file name {path.stem!r}.json; rename "
                             "the file or fix the uid (a house id must be unique and stable)")
        return HouseFile(uid, e["digest"], tuple(summary["jids"]))

    def models(self, future: Path, jids, model_info: dict) -> dict[str, list]:
        """jid -> [digest of each of MODEL_FILES, model_info label]: all that shapes a model's pixels."""
        return {j: [self.file(Path(future) / j / name) for name in MODEL_FILES] + [model_info.get(j)]
                for j in sorted(set(jids))}

    def save(self) -> None:
        if self.cache_path is not None:
            write_json(self.cache_path, {"version": CACHE_VERSION, "files": self.entries})


def _stamp(st: os.stat_result) -> list[int]:
    return [st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


def _house_summary(data) -> dict:
    if not isinstance(data, dict):
        return {"not_a_house": f"top level is {type(data).__name__}, not an object"}
    if missing := [k for k in HOUSE_KEYS if k not in data]:
        return {"not_a_house": f"no {', '.join('$.' + k for k in missing)}"}
    furniture = data["furniture"] if isinstance(data["furniture"], list) else []  # the loader names what is wrong
    jids = [f.get("jid") for f in furniture if isinstance(f, dict) and f.get("valid") is not False]
    return {"uid": data["uid"], "jids": sorted({j for j in jids if isinstance(j, str) and SAFE_ID.match(j)
                                                and ".." not in j})}


def changed_inputs(old: dict, new: dict) -> list[str]:
    """What differs between two houses' input records (DONE's `inputs`), naming files and models."""
    out = []
    if old.get("house") != new.get("house"):
        out.append("the house file changed")
    om, nm = old.get("models", {}), new.get("models", {})
    for j in sorted(set(om) | set(nm)):
        a, b = om.get(j), nm.get(j)
        if a == b:
            continue
        if a is None or b is None:
            out.append(f"model {j} {'added' if a is None else 'no longer used'}")
            continue
        what = [name for name, x, y in zip((*MODEL_FILES, "model_info label"), a, b, strict=False) if x != y]
        out.append(f"model {j}: {', '.join(what)} changed")
    if old.get("views") != new.get("views"):
        out.append("its cameras changed")
    return out


def list_houses(front: Path, houses: list[str] | None) -> tuple[list[str], dict[str, str]]:
    """(house ids to render, {bad file name: why}). A file's stem is its house id, so it gets the check
    a uid gets: a file named `..json` must never become the folder name `raw/..`."""
    if houses:
        return sorted(dict.fromkeys(safe_id(h, "--houses", "house uid") for h in houses)), {}
    if not Path(front).is_dir():
        raise InputError(front, "--front", "not a directory")
    good, bad = [], {}
    for p in sorted(Path(front).glob("*.json")):
        try:
            good.append(safe_id(p.stem, p, "file name"))
        except InputError as e:
            bad[p.name] = str(e)
    if not good and not bad:
        raise InputError(front, "--front", "no house files (*.json) in this folder")
    return good, bad
