"""The annotation set is published all at once: readers see the old set or the new one, never a mix.

Post writes every file of a set (annotations/*, splits.json, dataset_info.json) into a draft folder
laid out as OUT itself is, names it by its content (`OUT/.published/v-<digest>/`), and then switches
`OUT/.published/current` to it with one rename of a symbolic link. The paths users know are fixed links
through it (`OUT/annotations -> .published/current/annotations`, and so on), so pycocotools and
detectron2 open the same paths as before. A crash or a full disk before the switch leaves the old set
whole (and a draft the next post removes); after it, the new set. Exports written later into
annotations/ belong to the set they were made from: a post that publishes the same set keeps them, one
that publishes another drops them with the old version.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Callable
from pathlib import Path

from .atomic import TMP_SUFFIX
from .lock import ensure_held
from .paths import Layout

PUBLISHED = ("annotations", "splits.json", "dataset_info.json")  # the set, as paths under OUT and a version
CURRENT = "current"


def publish(ds: Layout, write: Callable[[Layout], None]) -> Path:
    """`write(version)` writes the whole set into a version's Layout; then the set is switched to it.
    Returns the version folder."""
    store = ds.published_root
    store.mkdir(parents=True, exist_ok=True)
    draft = store / f".draft-{secrets.token_hex(4)}{TMP_SUFFIX}"
    draft.mkdir()
    try:
        write(Layout(draft))
        version = store / f"v-{_digest(draft)}"  # named by content: the same set twice is one version
        if version.is_dir():
            shutil.rmtree(draft)
        else:
            draft.rename(version)
        ensure_held(ds.root)  # nothing goes live unless OUT is still ours
        _link(store / CURRENT, version.name, store)
    except BaseException:
        shutil.rmtree(draft, ignore_errors=True)
        raise
    for name in PUBLISHED:
        _link(ds.root / name, f"{store.name}/{CURRENT}/{name}", store)
    for old in store.iterdir():  # earlier versions, and any a crash left half-written
        if old.name not in (CURRENT, version.name):
            _remove(old)
    for folder, record in ds.derived().items():
        _drop_if_of_another(folder, record, version.name)
    return version


def _drop_if_of_another(folder: Path, record: Path, version: str) -> None:
    """A derived folder (the report, the WebDataset shards) describes the version its record names; made
    from another (or unreadable), it goes: `preview` makes the report again, the export is asked for."""
    try:
        made = json.loads(record.read_text())
    except (OSError, ValueError):
        made = None
    if folder.is_dir() and not (isinstance(made, dict) and made.get("version") == version):
        _remove(folder)


def _digest(folder: Path) -> str:
    h = hashlib.blake2b(digest_size=8)
    for p in sorted(q for q in folder.rglob("*") if q.is_file()):
        h.update(str(p.relative_to(folder)).encode() + b"\0")
        with open(p, "rb") as f:  # in pieces: a full-scale set is gigabytes
            while chunk := f.read(1 << 20):
                h.update(chunk)
        h.update(b"\0")
    return h.hexdigest()


def _link(path: Path, target: str, store: Path) -> None:
    """`path` becomes a symlink to `target` in one rename. Only a real folder (an unversioned dataset of
    an older front-render, or a copy that resolved the links) is first moved aside, then removed."""
    if path.is_symlink() and os.readlink(path) == target:
        return
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(3)}.tmp")
    os.symlink(target, tmp)
    try:
        if path.is_dir() and not path.is_symlink():
            path.rename(store / f"old-{path.name}-{secrets.token_hex(3)}")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)
