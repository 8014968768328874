"""One image of a written dataset as a per-image check or preview tile sees it (consume.plugins' checks,
preview's tiles): its entry and its records in the three annotation files, typed (records.py, parsed
once), and its per-view files, each decoded once however many hooks read it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core import outputs, records
from ..core.paths import Layout

if TYPE_CHECKING:
    from .checks import Report


@dataclass
class ImageContext:
    ds: Layout
    split: str
    image: records.ImageEntry
    got: dict[str, list[Any]]  # instances, amodal, panoptic: their records (records.ANNOTATION_RECORDS)
    things: list[records.ThingAnnotation] = field(default_factory=list)  # validate: those that passed its checks
    report: Report | None = None  # validate's: the build's class set, what is compared across images
    settings: dict[str, Any] = field(default_factory=dict)  # the build's (outputs.recorded_settings)
    _decoded: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def stem(self) -> str:
        return Path(self.image.file_name).stem

    def path(self, kind: str) -> Path:
        return self.ds.path(kind, self.split, self.stem)

    def settings_of(self, kind: str) -> Any:
        """The settings the build made this output with (a dataset from before they existed: the defaults)."""
        cls = outputs.BY_KIND[kind].settings
        assert cls is not None, kind
        return self.settings.get(kind) or cls()

    def read(self, kind: str) -> Any:
        """outputs.decode of the image's file of that kind (its errors propagate, and are not cached)."""
        if kind not in self._decoded:
            self._decoded[kind] = outputs.decode(kind, self.path(kind))
        return self._decoded[kind]
