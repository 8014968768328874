"""The `front-render` command. A Ctrl-C while Python is still importing the program ends it with the
same one line and exit status as one later on (cli.main handles those), instead of a traceback."""

from __future__ import annotations

import os
import signal
import sys


def _interrupted(signum, frame) -> None:
    sys.stderr.write("ERROR front_render: interrupted\n")
    os._exit(130)


def run() -> int:
    signal.signal(signal.SIGINT, _interrupted)
    from .cli import main

    signal.signal(signal.SIGINT, signal.default_int_handler)  # from here on main() handles it
    return main()
