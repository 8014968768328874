"""The output layout (DESIGN.md §4): every path a writer writes or a reader reads comes from here."""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

SPLITS = ("train", "test")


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
    def job(self) -> Path:
        return self.root / "job.json"

    @property
    def log(self) -> Path:
        return self.root / "blender.log"

    def beauty(self, view: int) -> Path:
        return self.root / f"beauty_{view}.exr"

    def layout(self, view: int) -> Path:
        return self.root / f"layout_{view}.exr"

    def amodal(self, view: int, group: int) -> Path:
        return self.root / f"amodal_{view}_{group}.exr"


@dataclass(frozen=True)
class Dataset:
    root: Path

    def raw(self, house: str) -> RawHouse:
        return RawHouse(self.root / "raw" / house)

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
        return self.root / "dataset_info.json"

    @property
    def splits(self) -> Path:
        return self.root / "splits.json"

    @property
    def cameras(self) -> Path:
        return self.root / "camera_data.json"

    def shard(self, house: str) -> Path:
        return self.root / "shards" / f"{house}.json"

    def annotations(self, kind: str, split: str) -> Path:
        """kind: instances | amodal | panoptic"""
        return self.root / "annotations" / f"{kind}_{split}.json"

    def load(self, kind: str, split: str) -> dict:
        return json.loads(self.annotations(kind, split).read_text())

    # per-view files; `rel` gives the path relative to the dataset root as stored in the JSON
    def rel(self, kind: str, split: str, s: str) -> str:
        ext = {"images": "jpg", "depth": "exr", "depth_mm": "png", "layout_depth": "exr", "panoptic": "png",
               "panoptic_stuff": "png"}[kind]
        return f"{kind}/{split}/{s}.{ext}"

    def path(self, kind: str, split: str, s: str) -> Path:
        return self.root / self.rel(kind, split, s)

    VIEW_KINDS = ("images", "depth", "depth_mm", "layout_depth", "panoptic", "panoptic_stuff")


def by_image(annotations: list[dict]) -> dict[int, list[dict]]:
    """image_id -> its annotations, in file order."""
    out: dict[int, list[dict]] = defaultdict(list)
    for a in annotations:
        out[a["image_id"]].append(a)
    return out
