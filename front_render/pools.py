"""Process pools for post and validate: spawned (no inherited threads or locks), and deaf to Ctrl-C,
which the parent alone handles (one line, exit 130) instead of every child printing a traceback."""

from __future__ import annotations

import multiprocessing
import signal
import threading


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def spawn_pool(processes: int):
    """The children start with SIGINT ignored (an ignored signal stays ignored across exec), so a
    Ctrl-C while they import cannot reach them either."""
    if threading.current_thread() is not threading.main_thread():
        return multiprocessing.get_context("spawn").Pool(processes, initializer=_ignore_sigint)
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return multiprocessing.get_context("spawn").Pool(processes, initializer=_ignore_sigint)
    finally:
        signal.signal(signal.SIGINT, old)
