"""Process pools for post and validate: spawned (no inherited threads or locks), deaf to Ctrl-C, which
the parent alone handles (one line, exit 130) instead of every child printing a traceback, and dead
with their parent: a `kill -9` of post takes its workers with it (Linux: the kernel sends them SIGKILL),
so none writes into OUT after the lock it worked under is gone."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import threading

_PR_SET_PDEATHSIG = 1


def _child_init(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the pool's own pipes end it, a little later
        pass
    if os.getppid() != parent:  # the parent died while this child started, before the prctl
        os._exit(1)


def spawn_pool(processes: int):
    """The children start with SIGINT ignored (an ignored signal stays ignored across exec), so a
    Ctrl-C while they import cannot reach them either."""
    if threading.current_thread() is not threading.main_thread():
        return _pool(processes)
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return _pool(processes)
    finally:
        signal.signal(signal.SIGINT, old)


def _pool(processes: int):
    return multiprocessing.get_context("spawn").Pool(processes, initializer=_child_init, initargs=(os.getpid(),))
