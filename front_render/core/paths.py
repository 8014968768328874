"""The output layout (docs/output_contract.md): every path a writer writes or a reader reads comes from here."""

from __future__ import annotations

import os
import re
import shutil
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import outputs
from .atomic import is_temporary
from .errors import FrontRenderError, InputError
from .jsonio import read_object
from .raw_contract import DONE_FORMAT, ContractError, RawFiles, RenderedHouse, file_record

SPLITS = ("train", "test")
MESHRCNN_FILES = {"train": "meshrcnn_{split}.json", "all": "meshrcnn_{split}_all.json",
                  "eval1": "meshrcnn_{split}_eval1.json"}


class NotADatasetError(FrontRenderError, ValueError):
    """A reader command was pointed at a folder that holds no dataset."""


def stem(house: str, view_index: int) -> str:
    return f"{house}_{view_index}"


@dataclass(frozen=True)
class RawHouse:
    """OUT/raw/<house>/: the render stage's output for one house."""

    root: Path

    @property
    def meta(self) -> Path:
        return self.root / "meta.json"

    @property
    def done(self) -> Path:
        return self.root / "DONE"

    @property
    def rendered(self) -> Path:
        """What the worker wrote, by its own account (certify.py turns it into DONE)."""
        return self.root / "RENDERED"

    @property
    def job(self) -> Path:
        return self.root / "job.json"

    @property
    def log(self) -> Path:
        return self.root / "blender.log"

    def beauty(self, view: int) -> Path:
        return self.root / f"beauty_{view}.exr"

    def id_pass(self, view: int) -> Path:
        return self.root / f"ids_{view}.exr"

    def files(self) -> RawFiles:
        """The house-level names, for the job (the worker writes exactly these)."""
        return RawFiles(meta=self.meta.name, done=self.rendered.name, job=self.job.name)

    def view_files(self, k: int) -> list[str]:
        """Names of the raw files one view produces: the beauty render (RGB) and the id pass (depth and
        object index). The job carries them to the Blender script, which writes exactly these."""
        return [self.beauty(k).name, self.id_pass(k).name]

    def read_done(self) -> dict | None:
        try:
            return read_object(self.done)
        except InputError:
            return None

    def verify(self) -> str | None:
        """None when DONE proves a complete, intact render, else why not: every file it lists is there
        with its size and its checksum (same-size damage, a bad copy, bit rot). Whether it was made with
        the current settings is the caller's question: DONE carries the fingerprints."""
        if not self.done.exists():
            return "not rendered"
        d = self.read_done()
        if d is None or d.get("format") != DONE_FORMAT or not isinstance(d.get("files"), dict):
            return "DONE does not list the house's files (written by an older or foreign run)"
        for name, rec in d["files"].items():
            p = self.root / name
            if not isinstance(rec, dict) or not p.is_file() or p.stat().st_size != rec.get("size"):
                return f"{name} is missing or has another size than DONE records"
        for name, rec in d["files"].items():  # sizes first: a missing file is found without reading any
            if file_record(self.root / name) != rec:
                return f"{name} is damaged (its content differs from the checksum DONE records)"
        try:
            meta = RenderedHouse.load(self.meta)
        except ContractError as e:
            return str(e)
        expected = {n for v in meta.views for n in v.files} | {self.meta.name, self.job.name}
        if missing := sorted(expected - set(d["files"])):
            return f"DONE does not cover {len(missing)} files, e.g. {missing[0]}"
        return None


@dataclass(frozen=True)
class Layout:
    """Where every file of one OUT lives (raw renders, shards, the dataset); readers and writers alike.

    `version` pins the annotation set (publish.py): its files are read from that version's folder, not
    through `.published/current`, so a post that publishes meanwhile cannot mix two sets under a reader.
    `Layout.pinned(out)` makes one and holds the version for the reader's lifetime (`_pin`)."""

    root: Path
    version: str | None = None
    _pin: Any = field(default=None, compare=False, repr=False)

    @classmethod
    def pinned(cls, out: str | Path, check: bool = True) -> Layout:
        """OUT, its published version resolved once and held (readers, exports); an unversioned OUT (an
        older front-render's, or a copy that resolved the links) reads its real folders. `check`: every file
        the set's manifest lists is there (validate, which reports rather than stops, checks it itself)."""
        from .versions import check_set, pin

        root = Path(out)
        held = pin(root)
        ds = cls(root, held.version, held) if held else cls(root)
        if check:
            check_set(ds.set_root)
        return ds

    @property
    def set_root(self) -> Path:
        """Where the annotation set's files are read from: the pinned version's folder, else OUT."""
        return self.published_root / self.version if self.version else self.root

    def raw(self, house: str) -> RawHouse:
        _check_name(house)
        return RawHouse(self.root / "raw" / house)

    def reset_raw(self, house: str, keep: tuple[str, ...] = ()) -> RawHouse:
        """Empty OUT/raw/<house> (all but `keep`). The only place that deletes a folder: it refuses
        anything that is not a real directory strictly inside OUT/raw."""
        raw = self.raw(house)
        if raw.root.is_symlink() or (raw.root.exists() and raw.root.resolve().parent != self.raw_root.resolve()):
            raise InputError(raw.root, "raw/", f"not a plain folder inside {self.raw_root}; refusing to delete it")
        if raw.root.is_dir():
            for p in raw.root.iterdir():
                if p.name in keep:
                    continue
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()
        raw.root.mkdir(parents=True, exist_ok=True)
        return raw

    @property
    def settings(self) -> Path:
        return self.root / "settings.json"

    def built_with(self, key: str, default=None):
        """One setting the build recorded in dataset_info.json's config (default when unreadable)."""
        try:
            config = read_object(self.dataset_info).get("config")
        except InputError:
            return default
        return config.get(key, default) if isinstance(config, dict) else default

    def future_root(self, override: str | Path | None = None) -> Path | None:
        """The 3D-FUTURE root the `model` paths are relative to: `override`, else the absolute path the
        build recorded in dataset_info.json (so a moved or copied dataset still finds its models)."""
        if override is not None:
            return Path(override)
        root = self.built_with("future_root")
        return Path(root) if isinstance(root, str) else None

    def require(self, what: str = "dataset_info.json") -> None:
        """Readers: fail clearly (instead of writing an empty skeleton) when OUT holds no dataset."""
        if not (self.root / what).is_file():
            raise NotADatasetError(f"{self.root}: not a front-render dataset (no {what}); check the path, or "
                                   "build one with `front-render build`")

    @property
    def raw_root(self) -> Path:
        return self.root / "raw"

    @property
    def failures(self) -> Path:
        return self.root / "failures.jsonl"

    @property
    def run_report(self) -> Path:
        return self.root / "run_report.json"

    @property
    def dataset_info(self) -> Path:
        return self.set_root / "dataset_info.json"

    @property
    def splits(self) -> Path:
        return self.set_root / "splits.json"

    @property
    def manifest(self) -> Path:
        """The version's own list (publish.py): every file of the set and every per-view file it names,
        with size and digest."""
        return self.set_root / "manifest.json"

    @property
    def cameras(self) -> Path:
        return self.root / "camera_data.json"

    @property
    def published_root(self) -> Path:
        """Versions of the annotation set (publish.py); annotations/, splits.json and dataset_info.json
        are links into its current one."""
        return self.root / ".published"

    def published_version(self) -> str | None:
        """The version this Layout is pinned to, else the one `.published/current` names now (publish.py)."""
        if self.version:
            return self.version
        try:
            return os.readlink(self.published_root / "current")
        except OSError:
            return None

    @property
    def report_root(self) -> Path:
        """`front-render report`: index.html and its plots, of the published version report.json records."""
        return self.root / "report"

    @property
    def webdataset_root(self) -> Path:
        """`export --format webdataset`: tar shards, and manifest.json naming the version they were made from."""
        return self.root / "webdataset"

    @property
    def webdataset_manifest(self) -> Path:
        return self.webdataset_root / "manifest.json"

    @property
    def masks_root(self) -> Path:
        """`export --format meshrcnn`: one mask PNG per thing (its JSON lies in annotations/, the version's)."""
        return self.root / "masks"

    @property
    def export3d_root(self) -> Path:
        """`export-3d`: one GLB scene per image."""
        return self.root / "export3d"

    @property
    def models_root(self) -> Path:
        """`export --format meshrcnn`: normalised models and voxels per jid, each made from the raw model
        its source.json records (size, mtime): an edited 3D-FUTURE model is made again."""
        return self.root / "models"

    @property
    def occupancy_root(self) -> Path:
        """`export --format instpifu`: per jid a watertight solid and inside / outside samples, each made
        from the raw model content its source.json records (occupancy.py), kept across versions."""
        return self.root / "occupancy"

    @property
    def experiment_root(self) -> Path:
        """`front-render experiment`: the seed's table (experiment.json, index.html) of the version trained on."""
        return self.root / "experiment"

    def derived(self) -> dict[Path, Path]:
        """Folders made from one published version, each with the file recording which ("version"): a post
        that publishes another removes them (publish.py)."""
        pan3d, instpifu = self.root / "panoptic_reconstruction", self.root / "instpifu"
        return {self.report_root: self.report_root / "report.json", self.webdataset_root: self.webdataset_manifest,
                pan3d: pan3d / "front-render.json", instpifu: instpifu / "front-render.json", self.masks_root: self.masks_root / "front-render.json",
                self.export3d_root: self.export3d_root / "front-render.json",
                self.experiment_root: self.experiment_root / "front-render.json"}

    @property
    def shards_root(self) -> Path:
        return self.root / "shards"

    def shard(self, house: str) -> Path:
        return self.shards_root / f"{house}.json"

    @property
    def annotations_root(self) -> Path:
        return self.set_root / "annotations"

    def set_names(self) -> set[str]:
        """Every path, relative to a version folder, that post or an export may write into a set: the files a
        version owns (publish.py removes exactly these of an old one; anything else there is a user's)."""
        names = {"splits.json", "dataset_info.json", "manifest.json", "annotations/panoptic_categories.json"}
        for sp in SPLITS:
            names |= {f"annotations/{k}_{sp}.json" for k in ("instances", "amodal", "panoptic", "cocoa")}
            names |= {f"annotations/{f.format(split=sp)}" for f in MESHRCNN_FILES.values()}
        return names

    def annotations(self, kind: str, split: str) -> Path:
        """kind: instances | amodal | panoptic, and the exports' beside them: cocoa (consumer_exports.py)"""
        return self.annotations_root / f"{kind}_{split}.json"

    def meshrcnn(self, split: str, kind: str = "train") -> Path:
        """`export --format meshrcnn`'s files: train (the usable things), all, eval1 (one thing per image)."""
        return self.annotations_root / MESHRCNN_FILES[kind].format(split=split)

    @property
    def panoptic_categories(self) -> Path:
        """The bare category list panopticapi's converters read (`--categories_json_file`)."""
        return self.annotations_root / "panoptic_categories.json"

    def load(self, kind: str, split: str) -> dict:
        """An annotation file, its records checked (records.check_document): every reader's way in."""
        from .records import check_document  # not at import: the CLI's parser needs paths, not numpy

        path = self.annotations(kind, split)
        return check_document(path, read_object(path), kind)

    # per-view files; `rel` gives the path relative to the dataset root as stored in the JSON
    def rel(self, kind: str, split: str, s: str) -> str:
        return f"{kind}/{split}/{s}.{outputs.BY_KIND[kind].ext}"

    def path(self, kind: str, split: str, s: str) -> Path:
        return self.root / self.rel(kind, split, s)

    def folder(self, kind: str, split: str) -> Path:
        """One split's files of a per-view kind (an image root for detectron2)."""
        return self.root / kind / split

    def remove_house(self, house: str) -> None:
        """The house is gone from OUT: its raw folder and its shard (its per-view files go when post publishes
        a set without it: until then the published set still shows them)."""
        raw = self.reset_raw(house)
        raw.root.rmdir()
        self.shard(house).unlink(missing_ok=True)

    def sweep_view_files(self, keep: set[str]) -> list[str]:
        """Remove every per-view file of front-render's naming (`<house>_<view>.<ext>` in a kind's split
        folder) that `keep` (paths relative to OUT) does not name, and the temporaries a dead writer left
        there. Returns the other files found there (a user's), which stay."""
        others = []
        for kind in self.VIEW_KINDS + self.OPTIONAL_KINDS:
            ext = f".{outputs.BY_KIND[kind].ext}"
            for split in SPLITS:
                folder = self.folder(kind, split)
                for name in sorted(os.listdir(folder)) if folder.is_dir() else ():
                    rel = f"{kind}/{split}/{name}"
                    if rel in keep:
                        continue
                    if is_temporary(name) or (name.endswith(ext) and _VIEW_STEM.fullmatch(name[:-len(ext)])):
                        (folder / name).unlink(missing_ok=True)
                    else:
                        others.append(rel)
        return others

    @property
    def input_digests(self) -> Path:
        """The content-digest cache of input files (house_inputs.InputDigests)."""
        return self.root / ".input_digests.json"

    VIEW_KINDS = outputs.ALWAYS  # the per-view files (outputs.py)
    OPTIONAL_KINDS = outputs.OPTIONAL  # those written only when asked for


_VIEW_STEM = re.compile(r".+_\d+")  # paths.stem's


def _check_name(house: str) -> None:
    """House ids become folder names: the loader checks them; this is the last line of defence."""
    if not house or "/" in house or "\\" in house or house.startswith(".") or house != Path(house).name:
        raise ValueError(f"unsafe house id {house!r}")


def by_image(annotations: list[dict]) -> dict[int, list[dict]]:
    """image_id -> its annotations, in file order."""
    out: dict[int, list[dict]] = defaultdict(list)
    for a in annotations:
        out[a["image_id"]].append(a)
    return out
