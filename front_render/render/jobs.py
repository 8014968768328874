"""One house's job, written to raw/<house>/job.json: load and check the house, give it cameras (the
camera file's, or sampled), assign stuff textures, build the Job (jobspec) with its identity."""

from __future__ import annotations

import secrets
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..core.atomic import write_json
from ..core.config import RenderConfig
from ..core.errors import InputError
from ..core.paths import Layout
from ..core.scene import Scene
from ..load.cameras import View
from ..load.front3d import load_house
from ..load.textures import TextureLibrary
from .camera_sampler import SamplerConfig, sample_views
from .jobspec import build_job


@dataclass
class CameraSampling:
    """Sampled cameras: for houses without camera-file views, or for every house when `force`."""

    config: SamplerConfig
    force: bool = False
    reports: dict[str, dict] = field(default_factory=dict)  # house -> seconds and per-room outcome
    views: dict[str, list[View]] = field(default_factory=dict)  # house -> the views it chose


@dataclass(frozen=True)
class HouseIdentity:
    """What DONE will prove about the house: the fingerprints it is rendered under and its inputs."""

    settings_fingerprint: str = ""
    fingerprint: str = ""
    inputs: dict[str, Any] = field(default_factory=dict)


@dataclass
class JobWriter:
    """What every job of a run shares; `write` adds one house."""

    front: Path
    future: Path
    model_info: dict
    cfg: RenderConfig
    ds: Layout
    texture_lib: TextureLibrary | None = None
    sampling: CameraSampling | None = None
    inputs: str = field(default_factory=lambda: f"inputs-{secrets.token_hex(4)}")  # this run's own folder

    def write(self, house: str, views: list[View], identity: HouseIdentity | None = None) -> Path:
        """raw/<house>/job.json (the folder emptied first). Raises InputError on bad input."""
        identity = identity or HouseIdentity()
        scene = load_house(self.front / f"{house}.json", self.future, self.model_info, expect_uid=house)
        if not self.cfg.allow_missing_models and (err := missing_models_error(scene, self.future)):
            raise err
        views = self._views(scene, views)
        raw = self.ds.reset_raw(house)  # a partial or outdated run: start this house from scratch
        materials = self.texture_lib.assign(scene, self.cfg.seed) if self.texture_lib is not None else None
        job = build_job(scene, views, self.cfg, raw.root, materials, self.inputs)
        job.settings_fingerprint, job.fingerprint, job.inputs = (identity.settings_fingerprint, identity.fingerprint,
                                                                 dict(identity.inputs))
        job.future_root = str(self.future.resolve())
        job.loader_warnings = scene.warnings.as_dict()
        write_json(raw.job, job.to_dict())
        return raw.job

    def _views(self, scene: Scene, views: list[View]) -> list[View]:
        s = self.sampling
        if s is not None and (s.force or not views):
            t0, rooms = time.perf_counter(), list[dict]()
            views = s.views[scene.uid] = sample_views(scene, s.config, self.cfg.width / self.cfg.height, rooms)
            s.reports[scene.uid] = {"seconds": round(time.perf_counter() - t0, 3), "rooms": rooms}
        if not views:
            why = "the camera sampler found no valid view" if s else "the camera file has no entry for it"
            raise InputError(self.front / f"{scene.uid}.json", "cameras", f"no camera views for this house: {why}")
        if self.cfg.fov is not None:  # the camera file's poses at the asked intrinsic
            views = [replace(v, fov_y=self.cfg.fov) for v in views]
        return views[: self.cfg.views_per_house] if self.cfg.views_per_house else views


def missing_models_error(scene: Scene, future: Path) -> InputError | None:
    """More than half of a house's furniture models absent: almost always a wrong --future."""
    n, miss = scene.furniture_refs, scene.missing_models
    if n and miss * 2 > n:
        return InputError(future, "--future", f"{miss} of {n} furniture models of house {scene.uid} are not "
                          "under this 3D-FUTURE root; is the path right? (--allow-missing-models renders anyway)")
    return None
