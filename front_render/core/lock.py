"""One writer per OUT: an exclusive lock held for a whole render / post / build.

Two builds into one OUT would delete each other's house folders mid-render, so the second writer
must fail at once, naming the first. The lock is an `flock` on OUT/.front-render.lock: the kernel
(or the NFS server) grants it to one process at a time and drops it when that process dies, so
taking over after a crash is atomic and needs no guess about whether a pid is alive. The file also
says who holds it, for humans and for the error message. A writer unlinks the file while it still
holds the lock; a contender that locked the unlinked inode notices and tries again.

A lock file someone deleted (a scratch cleaner, a habit from pid files) would let a second writer in
beside the first; so before every step that publishes (a house's DONE, the annotation set, between
houses) a writer checks that the file at the path is still the one it locked (`ensure_held`), and
stops with one line when it is not. The file is opened with O_NOFOLLOW: a symlink is refused, never
written through.
"""

from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import socket
import sys
import time
from pathlib import Path

from .atomic import sweep_temporaries
from .errors import FrontRenderError, InputError
from .jsonio import read_object

log = logging.getLogger(__name__)
LOCK_NAME = ".front-render.lock"
_HELD: dict[str, int] = {}  # lock file -> nesting depth in this process (build = render + post)


class LockedError(FrontRenderError, RuntimeError):
    """OUT is being written by another process."""


class LockLostError(FrontRenderError, RuntimeError):
    """The lock file this writer holds was removed or replaced: another writer may be in OUT."""


_FDS: dict[str, tuple[int, Path]] = {}  # lock key -> (the locked fd, the lock path) while held


def ensure_held(root: Path) -> None:
    """Raise LockLostError when this process locked OUT and the lock file at the path is no longer the
    one it locked. A no-op where this process holds no lock on OUT (library calls that took none)."""
    for fd, path in _FDS.values():
        if path.parent == Path(root) or path.parent.resolve() == Path(root).resolve():
            if not same_file(fd, path):
                raise LockLostError(f"{path}: the lock file this writer holds was removed or replaced while it "
                                    "ran, so another writer may be in this OUT; stopped before publishing "
                                    "anything more (rerun when no other front-render writes here)")
            return


def _describe(holder: dict | None) -> str:
    if not holder:
        return "holder unknown"
    pid = holder.get("pid")
    pid = pid if isinstance(pid, int) and 0 < pid < 2**31 else repr(pid)[:20]
    return f"pid {pid} on {str(holder.get('host'))[:100]} since {str(holder.get('started'))[:40]}: " \
           f"{str(holder.get('command', '?'))[:500]}"


def _read(fd: int) -> dict | None:
    """Who holds the lock, if its file says (it may be empty: being written, or never written)."""
    try:
        return read_object(Path(LOCK_NAME), os.pread(fd, 1 << 16, 0))
    except (InputError, OSError):
        return None


def _holder(fd: int) -> dict | None:
    """Who holds the lock: a holder that has just taken it may not have written its name yet."""
    for _ in range(100):
        if (holder := _read(fd)) is not None:
            return holder
        time.sleep(0.01)
    return None


def same_file(fd: int, path: Path) -> bool:
    """`fd` is open on the file now at `path` (neither unlinked nor replaced since)."""
    try:
        a, b = os.fstat(fd), os.stat(path)
    except FileNotFoundError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


class OutLock:
    """`with OutLock(out): ...` — raises LockedError when another live writer holds OUT. Leaving the
    block by an exception (Ctrl-C included) first removes the temporary files writers left in OUT."""

    def __init__(self, out: Path, export: bool = False):
        """`export`: an export, which waits for the writer holding OUT (and a writer waits for it: an export is
        short and changes no annotation), where two writers refuse each other at once."""
        self.root, self.export = Path(out), export
        self.path = self.root / LOCK_NAME
        self.fd: int | None = None
        self.key = ""

    def acquire(self) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        self.key = str(self.path.resolve())
        if self.key in _HELD:
            _HELD[self.key] += 1
            return
        for _ in range(20):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
            except OSError as e:
                if e.errno != errno.ELOOP:
                    raise
                raise LockedError(f"{self.path}: is a symbolic link; front-render never writes through one "
                                  "(remove it, then run again)") from None
            try:
                taken = self._take(fd)
            except LockedError:
                os.close(fd)
                raise
            except BaseException:  # Ctrl-C or an error half-way: leave no lock file that nobody holds
                self._drop(fd)
                raise
            if taken:
                return
            os.close(fd)
        raise LockedError(f"{self.path}: could not take the lock (other writers keep taking it)")

    def _take(self, fd: int) -> bool:
        """Lock `fd` and write who holds it; False when its file had just been unlinked (try again)."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            if self.export or (holder or {}).get("export"):
                log.warning("%s: waiting for %s that holds it (%s)", self.root,
                            "the export" if (holder or {}).get("export") else "the writer", _describe(holder))
                fcntl.flock(fd, fcntl.LOCK_EX)
                return self._take(fd)
            raise LockedError(f"{self.root}: another front-render is writing this OUT ({_describe(_read(fd))}); "
                              "wait for it or use another --out") from None
        except OSError as e:
            if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
            log.warning("%s: this filesystem does not support locks (%s); nothing stops a second writer "
                        "into this OUT", self.path, e.strerror)
            self.fd, _HELD[self.key] = fd, 1
            return True  # no flock: nothing to re-check either
        if not same_file(fd, self.path):  # locked a file its last holder had just unlinked
            return False
        if old := _read(fd):
            log.warning("%s: taking over a stale lock (%s): that writer stopped without releasing it; its "
                        "temporary files are removed", self.path, _describe(old))
            sweep_temporaries(self.root)
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
              "command": " ".join(sys.argv)[:500], "export": self.export}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        self.fd = fd
        _HELD[self.key] = 1
        _FDS[self.key] = (fd, self.path)
        return True

    def _drop(self, fd: int) -> None:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # nobody else holds it: ours to remove
            if same_file(fd, self.path):
                self.path.unlink(missing_ok=True)
        except OSError:
            pass
        os.close(fd)
        self.fd = None
        _HELD.pop(self.key, None)
        _FDS.pop(self.key, None)

    def release(self, interrupted: bool = False) -> None:
        depth = _HELD.get(self.key, 0)
        if depth > 1:
            _HELD[self.key] = depth - 1
            return
        _HELD.pop(self.key, None)
        _FDS.pop(self.key, None)
        ours = self.fd is None or same_file(self.fd, self.path)  # a lost lock: OUT may be another writer's
        if interrupted and ours:
            sweep_temporaries(self.root)
        if self.fd is not None:
            if ours:
                self.path.unlink(missing_ok=True)
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> OutLock:
        self.acquire()
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.release(interrupted=exc_type is not None)


def active_writer(out: Path) -> str | None:
    """Who is writing OUT right now (for readers: what they read may change under them), or None."""
    path = Path(out) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _describe(_read(fd))
    except OSError:
        return None
    finally:
        os.close(fd)
    return None
