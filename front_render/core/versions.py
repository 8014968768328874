"""Versions of the annotation set, as readers see them: pinning one, and its manifest.

A version (`OUT/.published/v-<digest>/`, made by publish.py) is named by its `manifest.json`, which lists
every file of the set and every per-view file the set names with its size and digest. A reader pins the
version `current` names: it resolves the link once and holds a shared `flock` on that version's folder for
as long as it reads, and post retires a version only when it can lock it exclusively. So every file a
reader opens belongs to the one version it resolved, however many posts publish beside it.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

import ijson

from .bounded_json import bounded_open
from .errors import InputError
from .lock import same_file

CURRENT = "current"
MANIFEST_FORMAT = 1
VERSION_NAME = re.compile(r"v-[0-9a-f]{16}")
_PIN_TRIES = 40  # a reader re-reads `current` while a post replaces the version it names


@dataclass
class Pin:
    """A version held for reading: the shared lock lives as long as this object (and its fd)."""

    version: str
    fd: int = -1

    def __del__(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __reduce__(self):  # a worker process reads the version its parent holds
        return Pin, (self.version,)


def pin(root: Path) -> Pin | None:
    """The version `current` names, share-locked; None where `current` is no link (an unversioned OUT)."""
    store = Path(root) / ".published"
    for _ in range(_PIN_TRIES):
        try:
            name = os.readlink(store / CURRENT)
        except OSError:
            return None
        if not VERSION_NAME.fullmatch(name):
            raise InputError(store / CURRENT, "link", f"names {name[:80]!r}, not a version folder v-<digest>")
        try:
            fd = os.open(store / name, os.O_RDONLY | os.O_DIRECTORY)
        except FileNotFoundError:
            time.sleep(0.05)  # switched and retired between the two calls, or being replaced: read again
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_SH)  # waits only while a post retires this very version
        except OSError as e:
            if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
        if same_file(fd, store / name):
            return Pin(name, fd)
        os.close(fd)
    raise InputError(store / CURRENT, "link", "names a version folder that is missing (deleted by hand, or "
                     "replaced over and over); run `front-render post OUT` to publish the set again")


def manifest_bytes(set_files: dict[str, dict], views: dict[str, dict]) -> bytes:
    return json.dumps({"format": MANIFEST_FORMAT, "set": set_files, "views": views}, sort_keys=True,
                      separators=(",", ":")).encode()


def check_set(set_root: Path) -> None:
    """Every file of the set its manifest lists is there (a stat each; the parsers find what is wrong inside
    a file, validate compares digests): a deleted file is one line naming it, never a reader's empty result.
    A set without a manifest (an older front-render's) is not checked."""
    manifest = set_root / "manifest.json"
    if not manifest.is_file():
        return
    try:
        with bounded_open(manifest) as f:
            for prefix, event, rel in ijson.parse(f):
                if prefix == "set" and event == "map_key" and not (set_root / rel).is_file():
                    raise InputError(set_root / rel, "$", "file not found (manifest.json lists it: the published "
                                     "set is damaged; `front-render post OUT` publishes it again)")
                if prefix == "set" and event == "end_map":
                    return  # "set" sorts before "views": the large part is never read
    except ijson.JSONError as e:
        raise InputError(manifest, "$", f"malformed JSON: {e}") from None
