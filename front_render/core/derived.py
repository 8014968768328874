"""Derived folders (the report, the WebDataset shards, masks, GLB scenes, PAN3D's files): each is made from
one published version and records which, and exactly the files it made (Layout.derived() names the record).

An export rewrites its folder through `writing`: its own earlier files go first, anything else found there
(a user's notes) is left and reported once; while it runs the record lists those others, so an export
killed half-way still knows which files are its own. A post that publishes another version `drop`s the
folders made from the old one: only their own files.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .atomic import write_json
from .errors import InputError
from .jsonio import read_object
from .paths import Layout

log = logging.getLogger(__name__)


def files_under(folder: Path) -> list[str]:
    """Paths of every file under `folder`, relative to it (links not followed), sorted."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() or p.is_symlink())


def prune(folder: Path) -> None:
    """Remove the empty folders under `folder`, and `folder` when that leaves it empty."""
    for d in sorted((p for p in folder.rglob("*") if p.is_dir() and not p.is_symlink()), key=lambda p: -len(p.parts)):
        if not any(d.iterdir()):
            d.rmdir()
    if not any(folder.iterdir()):
        folder.rmdir()


def _own(present: set[str], record: Any) -> set[str]:
    """The files of `present` the folder's record says are its own (none for a record that lists nothing:
    written by an older front-render, or by hand)."""
    if isinstance(record, dict) and isinstance(record.get("files"), list):
        return present & set(map(str, record["files"]))
    if isinstance(record, dict) and isinstance(record.get("foreign"), list):  # an export stopped half-way
        return present - set(map(str, record["foreign"]))
    return set()


def _read(path: Path) -> Any:
    try:
        return read_object(path)
    except InputError:
        return None


def _state(ds: Layout, folder: Path) -> tuple[Path, set[str], set[str]]:
    """The record, and the folder's own and other files (paths relative to the folder)."""
    record = ds.derived()[folder]
    present = set(files_under(folder)) - {record.name} if folder.is_dir() else set()
    own = _own(present, _read(record))
    return record, own, present - own


def _remove(folder: Path, rels: set[str]) -> None:
    for rel in rels:
        (folder / rel).unlink(missing_ok=True)


def _report(folder: Path, others: set[str]) -> None:
    if others:
        log.warning("%s: %d files front-render did not make were left as they are: %s", folder, len(others),
                    ", ".join(sorted(others)[:5]) + (" ..." if len(others) > 5 else ""))


@dataclass
class Writing:
    """What an export adds to its folder's record besides the version and its files."""

    record: dict[str, Any] = field(default_factory=dict)


@contextmanager
def writing(ds: Layout, folder: Path) -> Iterator[Writing]:
    """Rewrite a derived folder (under OUT's lock, from the version `ds` is pinned to): on success its record
    names that version and exactly the files the export made; an export that fails (a damaged input) leaves
    nothing of its own behind."""
    record, own, others = _state(ds, folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_json(record, {"version": None, "foreign": sorted(others)})  # from here on, all else is this export's
    _remove(folder, own)
    w = Writing()
    try:
        yield w
    except BaseException:
        _remove(folder, set(files_under(folder)) - others)
        prune(folder)
        raise
    made = set(files_under(folder)) - others - {record.name}
    write_json(record, {"version": ds.published_version(), **w.record, "files": sorted(made)}, indent=1)
    _report(folder, others)


def version_of(ds: Layout, folder: Path) -> str | None:
    """The version a derived folder was made from (None: none, or half-made)."""
    made = _read(ds.derived()[folder])
    return made.get("version") if isinstance(made, dict) else None


def drop(ds: Layout, folder: Path) -> None:
    """The folder's own files and record go (it describes another version); the others stay."""
    if not folder.is_dir():
        return
    record, own, others = _state(ds, folder)
    _remove(folder, own)
    record.unlink(missing_ok=True)
    prune(folder)
    _report(folder, others)
