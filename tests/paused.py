"""The real CLI with one function paused at a barrier, for tests of what happens beside a run or when it is
killed at a given instant: the Nth call of MODULE:NAME touches PAUSED, then waits until RESUME exists.

    python tests/paused.py front_render.post.merge:publish 1 PAUSED RESUME post OUT ...
"""

import importlib
import sys
import time
from pathlib import Path

if __name__ == "__main__":
    spec, nth, paused, resume, *command = sys.argv[1:]
    module, name = spec.split(":")
    owner = importlib.import_module(module)
    *path, name = name.split(".")  # Class.method too
    for part in path:
        owner = getattr(owner, part)
    original, calls = getattr(owner, name), [0]

    def barrier(*args, **kwargs):
        calls[0] += 1
        if calls[0] == int(nth):
            Path(paused).touch()
            while not Path(resume).exists():  # a file barrier: the test decides when (or whether) this goes on
                time.sleep(0.01)
        return original(*args, **kwargs)

    setattr(owner, name, barrier)
    from front_render.cli import main

    sys.exit(main(command))
