"""OUT/failures.jsonl: one line per house that failed, appended atomically line by line."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path


def record(path: Path, house: str, stage: str, reason: str, log_tail: str = "") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    line = json.dumps({"house": house, "stage": stage, "reason": reason, "log_tail": log_tail[-4000:],
                       "time": time.strftime("%Y-%m-%dT%H:%M:%S")}, ensure_ascii=False) + "\n"
    # one write() of a short line in O_APPEND mode: lines from concurrent writers never interleave
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        os.write(fd, line.encode())
    finally:
        os.close(fd)


def record_once(path: Path, house: str, stage: str, reason: str) -> None:
    if not any(f.get("house") == house and f.get("reason") == reason for f in read(path)):
        record(path, house, stage, reason)


def read(path: Path) -> list[dict]:
    if not Path(path).exists():
        return []
    out = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def forget(path: Path, houses: set[str]) -> None:
    """Drop the lines of houses that are being retried."""
    from .atomic import atomic_path

    keep = [f for f in read(path) if f["house"] not in houses]
    if not Path(path).exists():
        return
    with atomic_path(path) as tmp:
        Path(tmp).write_text("".join(json.dumps(f, ensure_ascii=False) + "\n" for f in keep), encoding="utf-8")
