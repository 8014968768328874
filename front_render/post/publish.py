"""The annotation set is one immutable, checksummed version: readers see the old one or the new one, never a mix.

Post writes every file of a set (annotations/*, splits.json, dataset_info.json) into a draft folder laid out
as OUT itself is, adds `manifest.json` (every file of the set and every per-view file the set names, each with
its size and digest), names the folder by that manifest (`OUT/.published/v-<digest>/`: a re-render that
changes pixels is a new version) and then switches `OUT/.published/current` to it with one rename of a
symbolic link. The paths users know are fixed links through it (`OUT/annotations -> .published/current/
annotations`, ...), so pycocotools and detectron2 open the same paths as before.

Readers pin a version (`pin`): they resolve `current` once and hold a shared `flock` on that version's folder
while they read, so a post that publishes meanwhile leaves it in place (it retires a version only when it can
lock it exclusively; the next post retires what was still being read). A version is reused only after its
files are checked against its digests. Retiring deletes only the files a version owns (`Layout.set_names`):
anything else in it (a user's predictions file) moves into the new version, and is reported once.
"""

from __future__ import annotations

import fcntl
import filecmp
import hashlib
import json
import logging
import os
import secrets
import shutil
from collections.abc import Callable
from pathlib import Path

from ..core import derived
from ..core.atomic import TMP_SUFFIX, is_temporary, write_bytes
from ..core.derived import files_under, prune
from ..core.errors import InputError
from ..core.lock import ensure_held
from ..core.paths import Layout
from ..core.raw_contract import file_record
from ..core.versions import CURRENT, manifest_bytes

log = logging.getLogger(__name__)
PUBLISHED = ("annotations", "splits.json", "dataset_info.json", "manifest.json")  # the set, as paths under OUT and a version


class SetDamagedError(InputError):
    """A published version's files differ from its manifest and it cannot be rebuilt now."""


def publish(ds: Layout, write: Callable[[Layout], None], views: dict[str, dict]) -> Path:
    """`write(version)` writes the whole set into a version's Layout and fills `views` with the per-view files
    it names (path relative to OUT -> size and digest). Then the set is switched to it; the versions and
    per-view files it replaces go. Returns the version folder."""
    store = ds.published_root
    store.mkdir(parents=True, exist_ok=True)
    draft = store / f".draft-{secrets.token_hex(4)}{TMP_SUFFIX}"
    draft.mkdir()
    try:
        write(Layout(draft))
        data = manifest_bytes({rel: file_record(draft / rel) for rel in files_under(draft)}, views)
        write_bytes(draft / "manifest.json", data)
        version = store / f"v-{hashlib.blake2b(data, digest_size=8).hexdigest()}"
        if version.is_dir() and (why := _damage(version, data)):
            log.warning("%s: %s; the version is made again", version, why)
            if (fd := _claim(version)) is None:
                raise SetDamagedError(version, "manifest.json", f"{why}, and the version is being read by another "
                                      "process, so it cannot be made again now; rerun post when they finish")
            _retire(ds, version, draft, fd)
        if version.is_dir():
            shutil.rmtree(draft)  # the same set, intact: kept with what exports added to it
        else:
            draft.rename(version)
        ensure_held(ds.root)  # nothing goes live unless OUT is still ours
        _link(store / CURRENT, version.name, store)
    except BaseException:
        shutil.rmtree(draft, ignore_errors=True)
        raise
    for name in PUBLISHED:
        _link(ds.root / name, f"{store.name}/{CURRENT}/{name}", store)
    for folder in ds.derived():
        if derived.version_of(ds, folder) != version.name:
            derived.drop(ds, folder)
    keep = set(views)
    claimed: dict[Path, int | None] = {}
    for old in sorted(store.iterdir()):
        if old.name.startswith(".draft-"):  # a dead writer's: only what post writes
            shutil.rmtree(old, ignore_errors=True)
        elif old.name in (CURRENT, version.name):
            continue
        elif not old.name.startswith(("v-", "old-", ".gone-")):
            log.info("%s: not made by front-render; left as it is", old)
        else:
            claimed[old] = fd = _claim(old)
            if fd is None:
                keep |= set(_views(old))  # its reader still reads its per-view files: they stay with it
    # per-view files first, then the versions that named them: killed in between, nothing is left unnamed
    if others := ds.sweep_view_files(keep):
        log.warning("%d files front-render did not make were left in the per-view folders, e.g. %s", len(others),
                    others[0])
    for old, fd in claimed.items():
        _retire(ds, old, version, fd)
    return version


def _views(version: Path) -> dict[str, dict]:
    try:
        return json.loads((version / "manifest.json").read_bytes()).get("views") or {}
    except (OSError, ValueError, AttributeError):
        return {}


def _damage(version: Path, data: bytes) -> str | None:
    """Why an existing version folder is not the set its name promises, or None."""
    try:
        if (version / "manifest.json").read_bytes() != data:
            return "manifest.json differs from the set post made"
    except OSError:
        return "manifest.json is missing"
    for rel, rec in json.loads(data)["set"].items():
        try:
            if file_record(version / rel) != rec:
                return f"{rel} differs from its digest in manifest.json"
        except OSError:
            return f"{rel} is missing"
    return None


def _claim(old: Path) -> int | None:
    """An exclusive lock on `old` (a version folder; -1 for a file, which no reader pins), or None when a
    reader holds it: it stays for the next post to remove."""
    if not old.is_dir():
        return -1
    fd = os.open(old, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        log.info("%s: still being read; left for the next post to remove", old)
        return None
    except OSError:  # no locks on this file system: nothing to wait for
        pass
    return fd


def _retire(ds: Layout, old: Path, into: Path, fd: int | None) -> None:
    """Files of anyone else in `old` (a version, or a real folder or file the links replaced) move to the same
    place in `into`; then, where `fd` claims it (None: a reader holds it), what `old` owns is removed."""
    try:
        gone = old if old.name.startswith(".gone-") or fd is None else old.with_name(f".gone-{old.name}")
        if gone != old:
            old.rename(gone)  # a reader that resolves the name now finds it gone and reads `current` again
        prefix = _prefix(old.name)
        own, kept = ds.set_names(), []
        for rel in (files_under(gone) if gone.is_dir() else [""]):
            name = f"{prefix}{rel}".rstrip("/")
            src = gone / rel if rel else gone
            dst = into / name
            if name in own or is_temporary(src.name) or (dst.is_file() and filecmp.cmp(src, dst, shallow=False)):
                if fd is not None:
                    src.unlink()
            elif not dst.exists():
                dst.parent.mkdir(parents=True, exist_ok=True)
                src.rename(dst)  # a reader of `old` never reads it: it is not the set's
                kept.append(name)
            else:
                kept.append(f"{name} (left in {gone.name}: the new set has a file of that name)")
        if gone.is_dir() and fd is not None:
            prune(gone)
        if kept:
            log.warning("%d files front-render did not make were kept (moved into %s): %s", len(kept), into,
                        ", ".join(kept[:5]) + (" ..." if len(kept) > 5 else ""))
    finally:
        if fd is not None and fd >= 0:
            os.close(fd)


def _prefix(name: str) -> str:
    """Where a retired entry's files lie in a version: a version (or a copied `current`) holds the set; a
    real `annotations/` folder the links replaced holds what lies under annotations/ (old-<name>-<hex>)."""
    name = name.removeprefix(".gone-")
    if name.startswith("old-") and not name.startswith(f"old-{CURRENT}-"):
        return name[len("old-"):].rsplit("-", 1)[0] + "/"
    return ""


def _link(path: Path, target: str, store: Path) -> None:
    """`path` becomes a symlink to `target` in one rename. Only a real folder or file (an unversioned dataset
    of an older front-render, or a copy that resolved the links) is first moved aside, then retired."""
    if path.is_symlink() and os.readlink(path) == target:
        return
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(3)}.tmp")
    os.symlink(target, tmp)
    try:
        if path.exists() and not path.is_symlink():
            path.rename(store / f"old-{path.name}-{secrets.token_hex(3)}")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
