"""The benchmark houses as every bench renders them: their official cameras, the bundled textures, no
progress bars, and every house rendered (a bench on a partial set would measure the wrong thing)."""

from __future__ import annotations

from pathlib import Path

from front_render.core.config import RenderConfig
from front_render.load.textures import TextureLibrary
from front_render.render.render import Execution, render_houses


def render(data: Path, out: Path, cfg: RenderConfig, **kw) -> list:
    """render_houses over DATA/{3D-FRONT,3D-FUTURE-model,camera_data.json}; every house must come out ok."""
    res = render_houses(data / "3D-FRONT", data / "3D-FUTURE-model", out, cfg, cameras=data / "camera_data.json",
                        execution=Execution(progress=False), texture_lib=TextureLibrary(), **kw)
    assert all(r.status == "ok" for r in res), res
    return res
