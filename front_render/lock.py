"""One writer per OUT: an exclusive lock file held for a whole render / post / build.

Two builds into one OUT would delete each other's house folders mid-render, so the second writer
must fail at once, naming the first. The lock is a file created with O_EXCL (atomic on local and
NFS v3+ filesystems) holding who owns it; a lock left by a dead process on this host is taken over
with a warning. A lock from another host cannot be checked from here: it must be removed by hand.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)
LOCK_NAME = ".front-render.lock"


class LockedError(RuntimeError):
    """OUT is being written by another process."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _describe(holder: dict) -> str:
    return (f"pid {holder.get('pid')} on {holder.get('host')} since {holder.get('started')}: "
            f"{holder.get('command', '?')}")


class OutLock:
    """`with OutLock(out): ...` — raises LockedError when another live writer holds OUT."""

    def __init__(self, out: Path):
        self.path = Path(out) / LOCK_NAME
        self.held = False

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
              "command": " ".join(sys.argv)[:500]}
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                holder = self._read()
                if holder is None:  # being written this instant, or garbage: look again
                    time.sleep(0.05)
                    holder = self._read()
                if holder is not None and holder.get("host") == me["host"] and holder["pid"] == me["pid"]:
                    return  # this process holds it already (build = render + post): nested, not owned
                if holder is not None and (holder.get("host") != me["host"] or _alive(holder["pid"])):
                    raise LockedError(f"{self.path.parent}: another front-render is writing this OUT "
                                      f"({_describe(holder)}); wait for it or use another --out. If that process "
                                      f"is gone, delete {self.path}") from None
                log.warning("%s: taking over a stale lock (%s)", self.path,
                            _describe(holder) if holder else "unreadable")
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self.held = True
            return
        raise LockedError(f"{self.path}: could not take the lock (another writer keeps recreating it)")

    def _read(self) -> dict | None:
        try:
            d = json.loads(self.path.read_text())
            return d if isinstance(d, dict) and isinstance(d.get("pid"), int) else None
        except (OSError, ValueError):
            return None

    def release(self) -> None:
        if self.held:
            holder = self._read()
            if holder is None or holder.get("pid") == os.getpid():
                self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> OutLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
