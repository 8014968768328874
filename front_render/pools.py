"""Process pools for post and validate: spawned (no inherited threads or locks), and deaf to Ctrl-C,
which the parent alone handles (one line, exit 130) instead of every child printing a traceback."""

from __future__ import annotations

import multiprocessing
import signal


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def spawn_pool(processes: int):
    return multiprocessing.get_context("spawn").Pool(processes, initializer=_ignore_sigint)
