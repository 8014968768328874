"""The reader side on the Pythons a lab trains with: on 3.12 and 3.13 the package installs (without the
render extra, whose bpy exists for 3.11 only) and validate, stats, evaluate, the exports and the dataset
API read a dataset rendered here; `render` says which Python it needs. Each interpreter is skipped where
this machine has none. Real installs from the registry (about a minute each)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
READ = """
import sys
from pathlib import Path
from front_render.consume.dataset import FrontPanoptic3D
from front_render.evaluate.evaluate import evaluate
from front_render.core.paths import Layout

out = Path(sys.argv[1])
ds = FrontPanoptic3D(out, "test")
assert len(ds) > 0 and ds[0] is not None
preds = [{"image_id": a["image_id"], "category_id": a["category_id"], "score": 0.9, "bbox": a["bbox"],
          "segmentation": a["segmentation"], "object_to_camera": a["object_to_camera"], "model": a["model"]}
         for a in Layout(out).load("instances", "test")["annotations"]]
res = evaluate(out, preds, "test")
assert res["box_ap50"] == res["mask_ap50"] == res["mesh_ap50"] == 1.0, res
print("read ok", sys.version.split()[0])
"""


def _interpreter(version: str) -> str | None:
    """A working python<version>: on the PATH, or installed by pyenv but not selected (its shim fails)."""
    candidates = [shutil.which(f"python{version}")] + sorted(
        str(p) for p in (Path.home() / ".pyenv" / "versions").glob(f"{version}.*/bin/python{version}"))
    for c in filter(None, candidates):
        ok = subprocess.run([c, "-c", "import sys; print(sys.version_info[:2])"], capture_output=True, text=True)
        if ok.returncode == 0 and ok.stdout.strip() == str(tuple(map(int, version.split(".")))):
            return c
    return None


@pytest.mark.render
@pytest.mark.parametrize("version", ["3.12", "3.13"])
def test_readers_work_on_newer_pythons_and_render_names_the_python_it_needs(version, built_dataset, tmp_path):
    python = _interpreter(version)
    if python is None:
        pytest.skip(f"no python{version} on this machine")
    venv = tmp_path / "venv"
    subprocess.run([python, "-m", "venv", str(venv)], check=True)
    install = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "-e", f"{REPO}[render]"],
                             capture_output=True, text=True)
    assert install.returncode == 0, install.stderr[-3000:]
    out = tmp_path / "ds"
    shutil.copytree(built_dataset.root, out, symlinks=True)
    cli = str(venv / "bin" / "front-render")
    for cmd in (["validate", str(out)], ["stats", str(out)], ["export", "--format", "meshrcnn", str(out)],
                ["export", "--format", "cocoa", str(out)], ["export-3d", str(out), "--all"]):
        r = subprocess.run([cli, *cmd], capture_output=True, text=True)
        assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-2000:])
    r = subprocess.run([str(venv / "bin" / "python"), "-c", READ, str(out)], capture_output=True, text=True)
    assert r.returncode == 0 and "read ok" in r.stdout, r.stderr[-3000:]
    r = subprocess.run([cli, "render", "--front", str(tmp_path), "--future", str(tmp_path), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2 and "Python 3.11" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert sys.version_info[:2] == (3, 11)  # and the suite itself runs where rendering does
