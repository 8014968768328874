"""JSON files streamed with their nesting depth and string lengths bounded.

ijson's prefixes grow with the nesting depth, so a 400 KB `[[[[...]]]]` costs it tens of gigabytes before
any record is built. Every streamed read of front-render goes through `bounded_open`, which checks the
bytes on their way to the parser at C speed (strings cut out by one regex, brackets summed by numpy).
"""

from __future__ import annotations

import io
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import InputError

MAX_DEPTH = 64  # lists and objects in lists and objects: a COCO record needs 6; deeper is damage
MAX_STRING = 1 << 28  # bytes of one JSON string (an RLE of a 16k x 16k mask is a few MB)
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')  # unrolled: one C loop per run of plain bytes
_STEPS = np.zeros(256, np.int8)  # per byte: +1 opens a list or object, -1 closes one
_STEPS[list(b"[{")], _STEPS[list(b"]}")] = 1, -1


class _Bounded(io.RawIOBase):
    """The file as the parser reads it, its nesting depth and string lengths checked on the way."""

    def __init__(self, path: Path, f):
        self.path, self.f, self.depth, self.carry = path, f, 0, b""

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        data = self.f.read(len(b))
        self._scan(data)
        b[:len(data)] = data
        return len(data)

    def _scan(self, data: bytes) -> None:
        buf = self.carry + data
        text = _STRING.sub(b"", buf)
        cut = text.find(b'"')  # a string the chunk ends inside: scanned again with the next chunk
        self.carry = buf[len(buf) - (len(text) - cut):] if cut >= 0 else b""
        if len(self.carry) > MAX_STRING:
            raise InputError(self.path, "$", f"a string longer than {MAX_STRING} bytes (a damaged file)")
        steps = _STEPS[np.frombuffer(text[:cut] if cut >= 0 else text, np.uint8)]
        if steps.size:
            depth = self.depth + np.cumsum(steps, dtype=np.int64)
            if depth.max() > MAX_DEPTH:
                raise InputError(self.path, "$", f"nested deeper than {MAX_DEPTH} levels of lists or objects (a "
                                 "COCO record needs 6): a damaged file")
            self.depth = int(depth[-1])


@contextmanager
def bounded_open(path: Path) -> Iterator[io.BufferedReader]:
    """`path` opened for a streaming parser (ijson): deeper nesting or a longer string is an InputError."""
    with open(path, "rb") as f:
        yield io.BufferedReader(_Bounded(path, f), 1 << 20)
