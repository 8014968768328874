"""validate's checks of what post derived against what is on disk: every file of the version against its
manifest (size and digest: same-size damage, a hand edit), and each annotation's 3D fields against the shard
post made them from (a hand edit that someone also wrote into the manifest)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import ijson

from ..core import records, shard
from ..core.bounded_json import bounded_open
from ..core.errors import InputError
from ..core.paths import Layout
from ..core.raw_contract import file_record

SHARD_FIELDS = ("category_id", "jid", "model", "object_to_camera", "scale", "bbox3d", "z_center", "depth_extent",
                "boundary", "bbox", "area")  # what post derived of a thing and the annotation repeats
Check = Callable[..., bool]


def manifest_files(ds: Layout, c: Check) -> set[str] | None:
    """Every file the manifest lists matches its size and digest; returns the per-view files it names (None
    when there is no readable manifest: a finding)."""
    path = ds.manifest
    views: set[str] = set()
    try:
        for key in ("set", "views"):
            root = ds.set_root if key == "set" else ds.root
            with bounded_open(path) as f:
                for rel, rec in ijson.kvitems(f, key, use_float=True):
                    _one(root, str(rel), rec, c)
                    if key == "views":
                        views.add(str(rel))
    except FileNotFoundError:
        c(False, f"{path}: missing (a set published by an older front-render); `front-render post OUT` publishes "
          "it with its manifest")
        return None
    except (OSError, InputError, ijson.JSONError) as e:
        c(False, f"{path}: unreadable: {e}")
        return None
    return views


def older_views(ds: Layout) -> set[str]:
    """The per-view files the other versions still in `.published` name (a reader held them when post
    published, or a post was killed before it removed them)."""
    out: set[str] = set()
    for v in sorted(ds.published_root.glob("v-*")) if ds.version else ():
        if v.name != ds.version:
            try:
                with bounded_open(v / "manifest.json") as f:
                    out |= {str(k) for k, _ in ijson.kvitems(f, "views")}
            except (OSError, InputError, ijson.JSONError):
                continue
    return out


def _one(root: Path, rel: str, rec, c: Check) -> None:
    p = root / rel
    try:
        got = file_record(p)
    except OSError as e:
        c(False, f"{p}: listed in manifest.json but unreadable ({e.strerror or e})")
        return
    c(got == rec, lambda: f"{p}: differs from manifest.json ({_how(got, rec)}); a plain rerun of post heals it")


def _how(got: dict, want) -> str:
    if not isinstance(want, dict):
        return "no record"
    if got["size"] != want.get("size"):
        return f"{got['size']} bytes, {want.get('size')} recorded"
    return "same size, other content"


class Shards:
    """The shards post made the annotations from, read one house at a time (images come house by house)."""

    def __init__(self, ds: Layout):
        self.ds = ds
        self.house: str | None = None
        self.views: dict[str, shard.View] = {}

    def view(self, house: str, stem: str) -> shard.View | None:
        if house != self.house:
            self.house, self.views = house, {}
            try:
                self.views = {v.stem: v for v in shard.Shard.read(self.ds.shard(house)).images}
            except (InputError, TypeError, ValueError):
                pass  # no shard (a copy without shards/, or another layout's): the manifest still holds
        return self.views.get(stem)


def compare(view: shard.View | None, things: list[records.ThingAnnotation], where: str, c: Check) -> None:
    """Each annotation equals, field by field, the shard's thing of the same position."""
    if view is None:
        return
    if not c(len(view.instances) == len(things), lambda: f"{where}: {len(things)} things, the shard post made them "
             f"from has {len(view.instances)}"):
        return
    for t, a in zip(view.instances, things, strict=True):
        off = [k for k in SHARD_FIELDS if getattr(t, k) != getattr(a, k)]
        c(not off, lambda a=a, off=off: f"{where} annotation {a.id}: {', '.join(off)} differ from what post "
          "derived (raw/ and shards/); edited by hand? `front-render post OUT` writes them again")
