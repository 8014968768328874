"""Blender worker processes: a fresh one per house (the Ray executor, one task per house), or a served
one that renders house after house (the local executor).

Blender's start-up (Python, `import bpy`, factory settings: about 0.7 s) is paid per process; serving
pays it once per worker slot. Fault isolation is the same: a crash or a timeout costs the house being
rendered, and the next house gets a fresh process.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Literal, get_args

from ..core.paths import Layout
from ..core.raw_contract import PROGRESS_MARKER, RenderedHouse

WORKER = Path(str(files("front_render._blender_scripts") / "render_house.py"))
SERVE_HOUSES = 25  # a served process is replaced after this many houses (memory hygiene)


# ok | failed | skipped (complete from an earlier run) | not_a_house (a JSON of --front, ignored)
Status = Literal["ok", "failed", "skipped", "not_a_house"]
# where a failure happened: load | render | certify (it did not decode) | earlier (a failure a rerun keeps)
Stage = Literal["load", "render", "certify", "earlier"]
STATUSES: tuple[Status, ...] = get_args(Status)


@dataclass
class HouseResult:
    house: str
    status: Status
    views: int = 0
    seconds: float = 0.0
    peak_rss_mb: float = 0.0  # of the worker process: a served one reports its peak over its houses so far
    reason: str = ""
    timing: dict = field(default_factory=dict)
    stage: Stage = "render"
    warnings: list[str] = field(default_factory=list)  # the worker's: models skipped, textures refused
    sampler: dict = field(default_factory=dict)  # camera sampling of this house: seconds, views per room
    loader_warnings: dict = field(default_factory=dict)  # the loader's counted ones (missing models, ...)


def _die_with_parent() -> None:
    """Linux: the worker gets SIGKILL when its parent dies, so a killed run leaves no Blender behind."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _env(threads: int) -> dict:
    return dict(os.environ, OMP_NUM_THREADS=str(threads))


def _exit_reason(rc: int) -> str:
    return f"Blender worker failed ({f'killed by signal {-rc}' if rc < 0 else f'exit code {rc}'})"


class _House:
    """One house being rendered: progress from its log, and its result."""

    def __init__(self, house: str, ds: Layout, timeout: float):
        self.house, self.raw, self.timeout = house, ds.raw(house), timeout
        self.t0 = time.monotonic()
        self._log_pos = 0

    def new_views(self) -> int:
        """Views finished since the last call, read from where the previous call stopped in the log."""
        try:
            with open(self.raw.log, "rb") as f:
                f.seek(self._log_pos)
                chunk = f.read()
        except OSError:
            return 0
        end = chunk.rfind(b"\n") + 1  # whole lines only; a half-written marker is counted next time
        self._log_pos += end
        return chunk[:end].count(PROGRESS_MARKER.encode())

    def _result(self, reason: str, rss_mb: float) -> HouseResult:
        elapsed = time.monotonic() - self.t0
        if not reason and not self.raw.rendered.exists():
            reason = "Blender worker finished without writing RENDERED"
        if reason:
            return HouseResult(self.house, "failed", seconds=elapsed, peak_rss_mb=rss_mb, reason=reason)
        meta = RenderedHouse.load(self.raw.meta)
        return HouseResult(self.house, "ok", views=len(meta.views), seconds=elapsed, peak_rss_mb=rss_mb,
                           timing=dataclasses.asdict(meta.timing_s), warnings=meta.warnings, loader_warnings=meta.loader_warnings)

    def timed_out(self) -> bool:
        return time.monotonic() - self.t0 > self.timeout


class OneHouse(_House):
    """A Blender process of its own for one house."""

    def __init__(self, house: str, job: Path, ds: Layout, threads: int, timeout: float):
        super().__init__(house, ds, timeout)
        self.logf = open(self.raw.log, "wb")
        self.proc = subprocess.Popen([sys.executable, str(WORKER), str(job)], stdout=self.logf,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=_env(threads),
                                     preexec_fn=_die_with_parent)

    def poll(self) -> HouseResult | None:
        pid, status, usage = os.wait4(self.proc.pid, os.WNOHANG)
        if pid == 0:
            if not self.timed_out():
                return None
            self.proc.kill()
            _, status, usage = os.wait4(self.proc.pid, 0)
            self.proc.returncode = -9
            reason = f"timeout after {self.timeout:.0f}s"
        else:
            self.proc.returncode = rc = os.waitstatus_to_exitcode(status)
            reason = _exit_reason(rc) if rc else ""
        self.logf.close()
        return self._result(reason, usage.ru_maxrss / 1024.0)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()

    def wait(self, poll_s: float = 0.5) -> HouseResult:
        while (res := self.poll()) is None:
            time.sleep(poll_s)
        return res


class ServerGone(RuntimeError):
    """A served Blender process died while it held no house."""


class Server:
    """A Blender process serving houses one at a time (`render_house.py --serve FD`): a "JOB<TAB>LOG"
    line on its stdin per house, an "ok|failed <max rss kB>" line back on the pipe FD."""

    def __init__(self, threads: int):
        r, w = os.pipe()
        self.proc = subprocess.Popen([sys.executable, str(WORKER), "--serve", str(w)], stdin=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, pass_fds=(w,),
                                     env=_env(threads), preexec_fn=_die_with_parent)
        os.close(w)
        os.set_blocking(r, False)
        assert self.proc.stdin is not None
        self._stdin = self.proc.stdin
        self._status: int | None = r
        self._buf, self.served, self.alive = b"", 0, True

    @staticmethod
    def can_serve(*paths: Path) -> bool:
        return not any(c in str(p) for p in paths for c in "\t\n")

    def running(self) -> bool:
        return self.alive and self.proc.poll() is None

    def submit(self, job: Path, log: Path) -> None:
        """Raises ServerGone when the process has died (between houses, or while it started up)."""
        if not self.running():
            raise ServerGone(self._gone())
        try:
            self._stdin.write(f"{job}\t{log}\n".encode())
            self._stdin.flush()
        except OSError:  # BrokenPipeError: it died this instant
            raise ServerGone(self._gone()) from None
        self.served += 1

    def _gone(self) -> str:
        self.alive = False
        return _exit_reason(self.proc.wait())

    def status(self) -> tuple[str, float] | None:
        """(ok | failed | died, max RSS in MB or the exit code) of the house it renders; None meanwhile."""
        try:
            chunk = os.read(self._status, 4096) if self._status is not None else b""
        except BlockingIOError:
            chunk = None
        self._buf += chunk or b""
        if b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            word, _, rss = line.decode().partition(" ")
            return word, int(rss or 0) / 1024.0
        if chunk == b"" or self.proc.poll() is not None:
            self.alive = False
            return "died", self.proc.wait()
        return None

    def kill(self) -> None:
        self.alive = False
        self.proc.kill()
        self.proc.wait()
        self._close()

    def close(self) -> None:
        """No more houses: it exits when its stdin ends."""
        try:
            self._stdin.close()
            self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        self._close()

    def _close(self) -> None:
        if self._status is not None:
            os.close(self._status)
            self._status = None


class ServedHouse(_House):
    """A house handed to a Server."""

    def __init__(self, house: str, job: Path, ds: Layout, server: Server, timeout: float):
        super().__init__(house, ds, timeout)
        self.server, self.job = server, job
        self.raw.log.write_bytes(b"")  # the server truncates and writes it; progress reads it from now on
        server.submit(job, self.raw.log)

    def never_started(self) -> bool:
        """The process died before it wrote a line of this house's log: the house is not to blame."""
        try:
            return self.raw.log.stat().st_size == 0
        except OSError:
            return True

    def poll(self) -> HouseResult | None:
        st = self.server.status() if self.server.alive else ("died", self.server.proc.wait())
        if st is None:
            if not self.timed_out():
                return None
            self.server.kill()
            return self._result(f"timeout after {self.timeout:.0f}s", 0.0)
        word, value = st
        if word == "died":
            return self._result(_exit_reason(int(value)), 0.0)
        return self._result("" if word == "ok" else "Blender worker failed (an error: see its log)", value)

    def kill(self) -> None:
        self.server.kill()


class NotStarted:
    """A house no process could take: it fails by itself, on the next poll."""

    def __init__(self, house: str, reason: str):
        self.house, self.reason = house, reason

    def new_views(self) -> int:
        return 0

    def poll(self) -> HouseResult:
        return HouseResult(self.house, "failed", reason=self.reason)

    def kill(self) -> None:
        pass
