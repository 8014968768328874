"""Which house goes to which split: by count in uid order, or from a --splits file that must name
every house of OUT (or, with --splits-subset, leaves the others out)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core import outputs
from ..core.errors import InputError, UsageError
from ..core.jsonio import read_json
from ..core.paths import SPLITS


@dataclass
class SplitOptions:
    train_houses: int | None = None
    test_houses: int | None = None
    splits_file: Path | None = None
    keep_empty: bool = False
    subset: bool = False  # --splits may leave houses of OUT out; their files are removed
    workers: int = 1  # post processes (houses in parallel)
    # slivers: a thing with fewer visible pixels, or less of its amodal mask visible, is kept but marked
    # iscrowd 1 (ignored by COCO training and evaluation) and not usable for shape; 0 = the seed's: none
    min_visible_px: int = 0
    min_visible_fraction: float = 0.0
    allow_empty_split: bool = False  # a split given houses that ends with no image is a failure unless asked
    # the post outputs with settings asked for (outputs.ViewOutput.settings): kind -> its settings
    settings: dict[str, Any] = field(default_factory=dict)
    outputs: frozenset[str] = frozenset()  # the post outputs asked for by their flags (outputs.FLAGS)

    def post_outputs(self) -> dict[str, dict | None]:
        """Every post output asked for (outputs.POST), with its settings (None: one without settings)."""
        out: dict[str, dict | None] = {}
        for o in outputs.POST:
            if o.kind in self.settings:
                out[o.kind] = dataclasses.asdict(self.settings[o.kind])
            elif o.kind in self.outputs:
                out[o.kind] = None
        return out


def assign_splits(houses: list[str], opt: SplitOptions) -> dict[str, str]:
    """Houses in uid order: first N train, last M test; default last 10 % (at least one) test.
    `houses` is every house OUT was asked to hold (failed ones included), so a failure never
    reshuffles the others between splits."""
    houses = sorted(houses)
    if opt.splits_file:
        return _splits_from_file(houses, opt)
    n = len(houses)
    for name, v in (("--train-houses", opt.train_houses), ("--test-houses", opt.test_houses)):
        if v is not None and not 0 <= v <= n:
            raise UsageError(f"{name}: must be in 0..{n} (the houses in OUT), got {v}")
    if opt.train_houses is None and opt.test_houses is None:
        n_test = max(1, round(n * 0.1)) if n else 0
        n_train = n - n_test
    else:
        n_train = opt.train_houses if opt.train_houses is not None else n - (opt.test_houses or 0)
        n_test = opt.test_houses if opt.test_houses is not None else n - n_train
        if n_train + n_test > n:
            raise UsageError(f"--train-houses {n_train} + --test-houses {n_test} > the {n} houses in OUT")
    out = {h: "train" for h in houses[:n_train]}
    out.update({h: "test" for h in houses[n - n_test:] if n_test})
    return out


def _splits_from_file(houses: list[str], opt: SplitOptions) -> dict[str, str]:
    assert opt.splits_file is not None
    path = Path(opt.splits_file)
    data = read_json(path)
    if not isinstance(data, dict):
        raise InputError(path, "$", "expected an object {\"train\": [uids], \"test\": [uids]}")
    if extra := sorted(set(data) - set(SPLITS) - {"shared_models"}):
        raise InputError(path, f"$.{extra[0]}", f"unknown split (expected {', '.join(SPLITS)})")
    known = set(houses)
    out: dict[str, str] = {}
    for split in SPLITS:
        listed = data.get(split, [])
        if not isinstance(listed, list) or not all(isinstance(h, str) for h in listed):
            raise InputError(path, f"$.{split}", "expected a list of house uids")
        for i, h in enumerate(listed):
            if out.setdefault(h, split) != split:
                raise InputError(path, f"$.{split}[{i}]", f"house {h} is listed in two splits")
            if h not in known:
                raise InputError(path, f"$.{split}[{i}]", f"house {h!r} is not in OUT (never rendered "
                                 "there); check the uid")
    unlisted = sorted(known - set(out))
    if unlisted and not opt.subset:
        raise InputError(path, "$", f"{len(unlisted)} houses of OUT are in no split (e.g. "
                         f"{unlisted[0]}); list them, or pass --splits-subset to leave them out of the dataset")
    return out
