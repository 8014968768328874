"""Zero glue for consumers: README examples, spawn DataLoader workers, Mesh R-CNN and COCOA files as their
code reads them, the panopticapi categories file, and a wheel that renders."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from front_render.consume.dataset import FrontPanoptic3D
from front_render.core import categories, masks
from front_render.export.consumer_exports import export_cocoa, export_meshrcnn
from front_render.train.integrations import panoptic_separated_metadata, thing_metadata

from . import scenes

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def moved(fake_built, tmp_path_factory):
    """The built dataset copied elsewhere, as a user who moves a dataset would have it."""
    home = tmp_path_factory.mktemp("elsewhere")
    shutil.copytree(fake_built.root, home / "out" / "dataset", ignore=shutil.ignore_patterns("raw", "shards"))
    return home


def _blocks(lang):
    text = (REPO / "README.md").read_text()
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def test_readme_examples_run_on_a_moved_dataset_from_another_directory(moved):
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ['PATH']}")
    (python,) = _blocks("python")
    r = subprocess.run([sys.executable, "-c", python], cwd=moved, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "raw_model.obj" in r.stdout  # InstanceRecord.model resolves from here
    for block in _blocks("sh"):
        for line in filter(None, block.splitlines()):
            r = subprocess.run(line, shell=True, cwd=moved, env=env, capture_output=True, text=True)
            assert r.returncode == 0, f"{line}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    ds = moved / "out" / "dataset"
    assert (ds / "annotations" / "meshrcnn_train.json").exists() and list((ds / "export3d").rglob("*.glb"))


def test_torch_view_iterates_with_spawn_workers(fake_built):
    import torch

    tv = FrontPanoptic3D(fake_built.root, "train").torch()
    loader = torch.utils.data.DataLoader(tv, batch_size=2, num_workers=2, multiprocessing_context="spawn",
                                         collate_fn=tv.collate)
    seen = [b["image_id"] for batch in loader for b in batch]
    assert sorted(seen) == sorted(r.id for r in tv.base)


@pytest.fixture(scope="module")
def exported(moved):
    ds = moved / "out" / "dataset"
    future = json.loads((ds / "dataset_info.json").read_text())["config"]["future_root"]
    assert Path(future).is_absolute()
    export_meshrcnn(ds, Path(future))
    export_cocoa(ds)
    return ds


def test_meshrcnn_training_file_holds_only_shape_usable_things(exported):
    for split in ("train", "test"):
        inst = json.loads((exported / "annotations" / f"instances_{split}.json").read_text())
        usable = {a["id"] for a in inst["annotations"] if a["valid_3d"] and not a["boundary"]}
        train = json.loads((exported / "annotations" / f"meshrcnn_{split}.json").read_text())
        every = json.loads((exported / "annotations" / f"meshrcnn_{split}_all.json").read_text())
        assert {a["id"] for a in train["annotations"]} == usable
        assert {a["id"] for a in every["annotations"]} == {a["id"] for a in inst["annotations"]}
        if split == "train":  # the sample houses share models: those must not reach shape training
            assert any(not a["valid_3d"] for a in every["annotations"])
        ev = json.loads((exported / "annotations" / f"meshrcnn_{split}_eval1.json").read_text())
        per_image = [a["image_id"] for a in ev["annotations"]]
        assert len(per_image) == len(set(per_image)) == len(usable)  # Pix3DEvaluator: one per image
        ims = {im["id"]: im for im in ev["images"]}
        for a in ev["annotations"]:
            assert ims[a["image_id"]]["source_image_id"] == next(x["image_id"] for x in every["annotations"]
                                                                 if x["id"] == a["id"])


def test_meshrcnn_metadata_maps_our_34_classes():
    meta = thing_metadata()
    assert len(meta["thing_classes"]) == 34 == len(meta["thing_dataset_id_to_contiguous_id"])
    assert sorted(meta["thing_dataset_id_to_contiguous_id"].values()) == list(range(34))
    sep = panoptic_separated_metadata()
    assert sep["stuff_classes"][0] == "things"
    for cid, k in sep["stuff_dataset_id_to_contiguous_id"].items():
        assert sep["stuff_classes"][k] == categories.BY_ID[cid].name  # the value the panoptic_stuff PNG holds


def test_cocoa_pairwise_order_is_strict(exported):
    for split in ("train", "test"):
        d = json.loads((exported / "annotations" / f"cocoa_{split}.json").read_text())
        for ann in d["annotations"]:
            pairs = {tuple(p.split("-")) for p in filter(None, ann["depth_constraint"].split(","))}
            assert not any((b, a) in pairs for a, b in pairs)
            regs = ann["regions"]
            for a, b in pairs:  # every kept pair is a real occlusion
                vis = masks.decode(regs[int(a) - 1]["visible_mask"])
                inv = masks.decode(regs[int(b) - 1].get("invisible_mask") or regs[int(b) - 1]["visible_mask"])
                assert (vis & inv).any()


def test_panoptic_categories_file_is_the_bare_list(fake_built):
    cats = json.loads((fake_built.root / "annotations" / "panoptic_categories.json").read_text())
    pan = json.loads((fake_built.root / "annotations" / "panoptic_test.json").read_text())
    assert isinstance(cats, list) and cats == pan["categories"]
    assert all({"id", "name", "isthing", "color"} <= set(c) for c in cats)


@pytest.mark.render
def test_installed_wheel_finds_its_script_and_textures_and_renders(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".venv", "data", "out", "build", "*.egg-info",
                                                             ".git", "__pycache__", ".*_cache"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                        str(tmp_path / "dist"), str(src)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target),
                        str(wheel)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    env = dict(os.environ, PYTHONPATH=str(target))
    probe = ("import front_render, front_render.render.workers as r, front_render.load.textures as t;"
             "print(front_render.__file__); print(r.WORKER.is_file(), (t.BUNDLED / 'manifest.json').is_file())")
    r = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    where, found = r.stdout.splitlines()
    assert where.startswith(str(target)) and found == "True True"
    front, future, cams = scenes.box_house(tmp_path / "in")
    r = subprocess.run([sys.executable, "-m", "front_render.cli", "build", "--front", str(front), "--future",
                        str(future), "--cameras", str(cams), "--out", str(tmp_path / "ds"), "--resolution", "32x24",
                        "--samples", "1"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    assert list((tmp_path / "ds" / "images" / "test").glob("*.jpg"))
    meta = json.loads((tmp_path / "ds" / "raw" / "box-house" / "meta.json").read_text())
    assert meta["views"] and not any("texture" in w for w in meta["warnings"])
