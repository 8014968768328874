"""Command-line options made from `setting()` fields (config.py): each settings dataclass — the render
settings, the camera sampler's, an output's — is offered, typed, bounded and defaulted from its fields
alone, so no option repeats a default or a bound. Stdlib only: the CLI builds its parser from here."""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

from .config import option_name


def int_at_least(lo: int, hi: int = 2**31 - 1) -> Callable[[str], int]:
    """A count: beyond `hi` is a typo (`1e20`), never a value anything can loop or allocate over."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be between {lo} and {hi}, got {text[:40]}")
        return v
    return parse


def number(lo: float | None = None, strict: bool = False, below: float | None = None) -> Callable[[str], float]:
    """A finite number >= lo (> lo when strict) and < below."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if v != v or abs(v) == float("inf"):
            raise argparse.ArgumentTypeError(f"must be finite, got {text}")
        if lo is not None and not (v > lo if strict else v >= lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if strict else '>='} {lo}, got {text}")
        if below is not None and not v < below:
            raise argparse.ArgumentTypeError(f"must be < {below}, got {text}")
        return v
    return parse


def value_range(m: Mapping[str, Any]) -> Callable[[str], tuple[float, float]]:
    """LO,HI with LO <= HI, each within the field's bounds (`m`: its setting metadata)."""
    one = _scalar(m, whole=False)

    def parse(text: str) -> tuple[float, float]:
        parts = text.split(",")
        if len(parts) != 2:
            raise argparse.ArgumentTypeError(f"expected LO,HI, got {text!r}")
        lo, hi = (one(p) for p in parts)
        if not lo <= hi:
            raise argparse.ArgumentTypeError(f"need LO <= HI, got {text}")
        return lo, hi
    return parse


def _scalar(m: Mapping[str, Any], whole: bool) -> Callable[[str], float]:
    lo = m["minimum"] if m["minimum"] is not None else m["above"]
    if whole and lo is not None and m["below"] is None:
        return int_at_least(lo)
    return number(lo, strict=m["above"] is not None, below=m["below"])


def _shared(fields: tuple[dataclasses.Field[Any], ...]) -> dict[str, list[dataclasses.Field[Any]]]:
    """Option name -> the fields it sets: two fields sharing one option are its LO,HI."""
    out: dict[str, list[dataclasses.Field[Any]]] = {}
    for f in fields:
        if f.metadata.get("offered", True):
            out.setdefault(option_name(f), []).append(f)
    return out


def add_options(p: argparse.ArgumentParser, cls: type, given_only: bool = False,
                by_hand: frozenset[str] = frozenset()) -> None:
    """One option per `setting` field of cls (none for a field set elsewhere: `offered=False`). A tuple
    field, or two fields sharing an option, is LO,HI. `given_only`: the option's value is None unless given
    (dest: the option's name), so that a caller sees what was asked (`given`); its help still shows the
    default. `by_hand`: options the caller offers itself (--resolution WxH)."""
    hints = typing.get_type_hints(cls)
    for name, fields in _shared(dataclasses.fields(cls)).items():
        if name in by_hand:
            continue
        f, m = fields[0], fields[0].metadata
        dest = name.replace("-", "_") if given_only else f.name
        default = tuple(g.default for g in fields) if len(fields) > 1 else f.default
        if m.get("flag"):
            p.add_argument(f"--{name}", dest=dest, action=argparse.BooleanOptionalAction, default=None,
                           help=m["help"])
        elif isinstance(default, bool):  # given_only: None unless given, as every other option
            p.add_argument(f"--no-{name}" if default else f"--{name}", dest=dest,
                           action="store_false" if default else "store_true", default=None if given_only else default,
                           help=f"do not {m['help']}" if default else m["help"])
        else:
            _add_valued(p, name, dest, fields, default, given_only, _base(hints[f.name]))


def _base(tp: Any) -> Any:
    """int of `int | None`, tuple of `tuple[float, float]`: what a value of the field is."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = next(t for t in typing.get_args(tp) if t is not type(None))
    return typing.get_origin(tp) or tp


def _add_valued(p: argparse.ArgumentParser, name: str, dest: str, fields: list[dataclasses.Field[Any]],
                default: Any, given_only: bool, tp: Any) -> None:
    m = fields[0].metadata
    pair = isinstance(default, tuple)
    if default is None:
        shown = ""
    elif given_only or pair:
        shown = f" (default {','.join(map(str, default)) if pair else default})"
    else:
        shown = " (default %(default)s)"
    if pair:
        kind: Any = value_range(m)
    elif m["choices"]:
        kind = None
    elif m["minimum"] is not None or m["above"] is not None or m["below"] is not None:
        kind = _scalar(m, whole=tp is int)
    else:
        kind = tp
    if pair or not m["choices"]:
        metavar = "LO,HI" if pair else "N" if tp is int else name.split("-")[-1].upper()
    else:
        metavar = None  # argparse shows the choices
    p.add_argument(f"--{name}", dest=dest, type=kind, choices=m["choices"], default=None if given_only else default,
                   metavar=metavar, help=" / ".join(g.metadata["help"] for g in fields) + shown)


def given(a: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The fields of cls whose options (made by `add_options(..., given_only=True)`) were given: field ->
    value, a shared option's LO,HI split over its two fields."""
    out: dict[str, Any] = {}
    for name, fields in _shared(dataclasses.fields(cls)).items():
        value = getattr(a, name.replace("-", "_"), None)
        if value is None:
            continue
        if len(fields) > 1:
            out |= {f.name: v for f, v in zip(fields, value, strict=True)}
        else:
            out[fields[0].name] = value
    return out


def options_of(cls: type) -> list[str]:
    """The options `add_options` offers for cls."""
    return [f"--{name}" for name in _shared(dataclasses.fields(cls))]
