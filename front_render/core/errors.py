"""The errors a user can fix, each naming the file, option or field and what is wrong.

Every one derives from FrontRenderError: the CLI prints those in one line (exit 2). Anything else is a
bug, and keeps its traceback. (They also derive from the builtin they replace, so code that caught
ValueError still does.)
"""

from __future__ import annotations

import os


class FrontRenderError(Exception):
    """Base of the errors a user can fix."""


class UsageError(FrontRenderError, ValueError):
    """An option value or a combination of options that cannot work (`--workers 0`)."""


class InputError(FrontRenderError, ValueError):
    def __init__(self, file: str | os.PathLike, field: str, problem: str):
        self.file, self.field, self.problem = str(file), field, problem
        super().__init__(f"{file}: {field}: {problem}")


class SettingsChangedError(InputError):
    """OUT holds houses rendered with other settings than this run's (or than each other)."""
