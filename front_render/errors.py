"""Errors that name the file, the JSON path and what is wrong, so a user can fix their data."""

from __future__ import annotations

import os


class InputError(ValueError):
    def __init__(self, file: str | os.PathLike, field: str, problem: str):
        self.file, self.field, self.problem = str(file), field, problem
        super().__init__(f"{file}: {field}: {problem}")


class SettingsChangedError(InputError):
    """OUT holds houses rendered with other settings than this run's (or than each other)."""
