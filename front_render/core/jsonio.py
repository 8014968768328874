"""The one JSON reader: every file front-render reads (inputs, its own contracts and outputs) fails the
same way, with an InputError naming the file and what is wrong with it. (Writing: atomic.write_json.)"""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError


@contextmanager
def reading(path: Path):
    """The file system's errors while reading `path` as the InputError every reader raises (the JSON
    parser's own errors are the caller's: json here, ijson in coco_stream)."""
    try:
        yield
    except FileNotFoundError:
        raise InputError(path, "$", "file not found") from None
    except (UnicodeDecodeError, OSError) as e:
        raise InputError(path, "$", f"cannot read: {e}") from None


def read_json(path: Path, data: bytes | None = None, max_bytes: int | None = None):
    """The parsed file (or `data`, its bytes already read); a file over `max_bytes` is refused unread.
    Nesting deeper than the parser's recursion limit (about 1000) is an error, never a RecursionError."""
    with reading(path):
        try:
            if data is None:
                if max_bytes is not None and (size := Path(path).stat().st_size) > max_bytes:
                    raise InputError(path, "$", f"{size} bytes, more than the {max_bytes} a file of this kind may have")
                data = Path(path).read_bytes()
            return json.loads(data)
        except RecursionError:
            raise InputError(path, "$", "nested too deeply (more than about 1000 levels of lists or objects)") from None
        except json.JSONDecodeError as e:
            raise InputError(path, "$", f"malformed JSON at line {e.lineno} column {e.colno}: {e.msg}") from None


def read_object(path: Path, data: bytes | None = None, max_bytes: int | None = None) -> dict:
    """read_json of a file whose top level must be an object."""
    d = read_json(path, data, max_bytes)
    if not isinstance(d, dict):
        raise InputError(path, "$", f"expected an object, got {type(d).__name__}")
    return d
