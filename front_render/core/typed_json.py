"""Parsed JSON <-> typed dataclasses, read from their type hints: one walker for both kinds of record.

The worker contract (raw_contract.py) is strict: every field present, no unknown key, every value checked
all the way down, because a half-upgraded install must fail before Blender starts. The output records
(records.py, shard.py) are lenient: an optional field (default None) may be left out and unknown keys are
ignored (readers accept newer files), and values are checked one record deep (lists of records too), not
inside plain lists, because a reader checks millions of them. Both build the same way, and values are
kept as they are (an int stays an int in a float field), so a round trip is byte-exact.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import types
import typing
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


class RecordError(ValueError):
    """A record's own constructor refused its values (a setting out of bounds), with where it was."""


def problems(cls: type, d: object, where: str = "", strict: bool = False) -> list[str]:
    """What makes `d` not a `cls` record, each naming the field (`where.field[i]...`); [] when it is one."""
    if _check(cls, strict)(d):  # the compiled yes/no first: a reader checks millions of good records
        return []
    out: list[str] = []
    _record(cls, d, where, strict, out)
    return out


def build(cls: type[T], d: dict[str, Any], where: str = "") -> T:
    """The record of a dict that has no problems (nested records built too)."""
    kw: dict[str, Any] = {}
    for name, optional, _tp, conv in _plan(typing.cast(Any, cls)):  # (mypy: a type[T] is not Hashable)
        if name in d:
            v = d[name]
            kw[name] = conv(v, _at(where, name)) if conv is not None and v is not None else v
        elif optional:
            kw[name] = None
    try:
        return cls(**kw)
    except RecordError:
        raise
    except ValueError as e:  # its __post_init__'s bounds
        raise RecordError(f"{where}: {e}" if where else str(e)) from None


def _at(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def to_json(record: Any) -> dict[str, Any]:
    """The record as written: keys in field order, optional Nones left out, nested records as dicts."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(record):
        v = getattr(record, f.name)
        if v is None and f.default is None:
            continue
        out[f.name] = [to_json(x) if dataclasses.is_dataclass(x) else x for x in v] if isinstance(v, list) else v
    return out


def _record(cls, d, where: str, strict: bool, out: list[str]) -> None:
    if not isinstance(d, dict):
        out.append(f"{where or '$'}: expected an object, got {type(d).__name__}")
        return
    if strict and (unknown := sorted(set(d) - {f.name for f in dataclasses.fields(cls)})):
        out.append(f"{_at(where, unknown[0])}: unknown field")
    for name, optional, tp, _ in _plan(cls):
        if name not in d:
            if strict or not optional:
                out.append(f"{_at(where, name)}: missing")
        else:
            _value(tp, d[name], _at(where, name), strict, out)


def _value(tp, v, where: str, strict: bool, out: list[str]) -> None:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return
        options = [a for a in args if a is not type(None)]
        for a in options[:-1]:  # the first option it fits
            if not _fits(a, v, strict):
                continue
            _value(a, v, where, strict, out)
            return
        _value(options[-1], v, where, strict, out)
    elif origin is typing.Literal:
        if not _check(tp, strict)(v):
            out.append(f"{where}: expected one of {', '.join(map(json.dumps, args))}, got {json.dumps(v)[:40]}")
    elif dataclasses.is_dataclass(tp):
        _record(tp, v, where, strict, out)
    elif origin in (list, dict):
        if not isinstance(v, origin):
            out.append(f"{where}: expected {'a list' if origin is list else 'an object'}, got {type(v).__name__}")
            return
        item = args[-1] if args else Any
        if strict or dataclasses.is_dataclass(item):  # lenient: a record's list of records, not its plain lists
            pairs = enumerate(v) if origin is list else v.items()
            for k, x in pairs:
                _value(item, x, f"{where}[{k}]" if origin is list else _at(where, str(k)), strict, out)
    elif tp is not Any:
        ok = _LEAF.get(tp)
        if ok is None:
            raise TypeError(f"{where}: no JSON rule for {tp}")
        if not isinstance(v, ok) or (tp is not bool and isinstance(v, bool)):
            out.append(f"{where}: expected {tp.__name__}, got {type(v).__name__} {json.dumps(v)[:40]}")


def _fits(tp, v, strict: bool) -> bool:
    return _check(tp, strict)(v)


_LEAF = {float: (int, float), int: (int,), str: (str,), bool: (bool,)}


@functools.cache
def _check(tp, strict: bool) -> Callable[[Any], bool]:
    """Whether a value fits `tp` under the rules, as one closure per type (the walker above says why not)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        nullable = type(None) in args
        options = [_check(a, strict) for a in args if a is not type(None)]
        return lambda v: (nullable and v is None) or any(ok(v) for ok in options)
    if origin is typing.Literal:
        return lambda v: any(v == a and type(v) is type(a) for a in args)
    if dataclasses.is_dataclass(tp):
        return _record_check(tp, strict)
    if origin in (list, dict):
        item = args[-1] if args else Any
        if not (strict or dataclasses.is_dataclass(item)):
            return lambda v: isinstance(v, origin)
        ok = _check(item, strict)
        if origin is list:
            return lambda v: isinstance(v, list) and all(ok(x) for x in v)
        return lambda v: isinstance(v, dict) and all(ok(x) for x in v.values())
    if tp is Any:
        return lambda v: True
    kinds = _LEAF[tp]
    return lambda v: isinstance(v, kinds) and (tp is bool or not isinstance(v, bool))


def _record_check(cls, strict: bool) -> Callable[[Any], bool]:
    plan = [(name, optional, tp) for name, optional, tp, _ in _plan(cls)]
    names = frozenset(name for name, _, _ in plan)
    fields: list[tuple[str, bool, Callable[[Any], bool]]] = []

    def ok(d) -> bool:
        if not fields:  # resolved on first use: a record may hold records of its own class
            fields.extend((name, optional and not strict, _check(tp, strict)) for name, optional, tp in plan)
        if not isinstance(d, dict) or (strict and not names.issuperset(d)):
            return False
        for name, may_lack, fits in fields:
            if name in d:
                if not fits(d[name]):
                    return False
            elif not may_lack:
                return False
        return True

    return ok


@functools.cache
def _plan(cls) -> list[tuple[str, bool, Any, Callable | None]]:
    """(name, optional, type hint, builder of its nested records or None) per field, once per class: a
    reader's index of a full-scale split builds millions of records."""
    hints = typing.get_type_hints(cls)
    return [(f.name, f.default is None, hints[f.name], _builder(hints[f.name])) for f in dataclasses.fields(cls)]


def _builder(tp) -> Callable | None:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        convs = [(a, _builder(a)) for a in options]
        if all(c is None for _, c in convs):
            return None
        if len(convs) == 1:  # X | None: a value that is not None is an X (build skips None)
            return convs[0][1]
        return lambda v, where: next((c(v, where) for a, c in convs if c is not None and _fits(a, v, False)), v)
    if dataclasses.is_dataclass(tp):
        return lambda v, where: build(typing.cast(type, tp), v, where)
    if origin in (list, dict) and args and (item := _builder(args[-1])) is not None:
        return _each(item, origin is list)
    return None


def _each(item: Callable, is_list: bool) -> Callable:
    if is_list:
        return lambda v, where: [item(x, f"{where}[{i}]") for i, x in enumerate(v)]
    return lambda v, where: {k: item(x, _at(where, k)) for k, x in v.items()}
