"""Write-to-temp-then-rename, so no reader ever sees a half-written file.

Temporary files are created by `mkstemp` (mode 0600); the rename would publish them unreadable to
anyone else, so each gets the mode a plain `open()` would give it under the process's umask.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

TMP_SUFFIX = ".tmp"  # every temporary name is hidden and holds it (the Blender worker's too), for the sweep


def _file_mode() -> int:
    mask = os.umask(0)  # the only way to read the umask; set straight back
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_path(path: Path):
    """Yields a temporary path in the same folder; renamed onto `path` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix + TMP_SUFFIX, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data, indent: int | None = None) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=indent, ensure_ascii=False)


def write_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def is_temporary(name: str) -> bool:
    """A temporary name of `atomic_path` (or of the Blender worker, which uses the same suffix)."""
    return name.startswith(".") and TMP_SUFFIX in name


def sweep_temporaries(root: Path) -> int:
    """Remove the temporary files an interrupted writer left under `root` (only while holding OUT's
    lock: then no live writer owns one). Returns how many."""
    n = 0
    for p in Path(root).rglob(f".*{TMP_SUFFIX}*"):
        if p.is_file() and not p.is_symlink():
            p.unlink(missing_ok=True)
            n += 1
    return n
