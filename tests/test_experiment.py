"""`front-render experiment` without the Mesh R-CNN stack: what each model trains on (counted from the
amodal records), the table as a page and as markdown, its derived folder, and the refusal that names the
install. The trainings themselves run in tests/test_meshrcnn.py, where the stack is installed."""

import json
import subprocess
import sys

import pytest

from front_render.core.paths import Layout
from front_render.export.consumer_exports import export_meshrcnn
from front_render.train import experiment


@pytest.fixture(scope="module")
def exported(fake_built, sample_data):
    export_meshrcnn(fake_built.root, sample_data / "3D-FUTURE-model")
    return fake_built.root


def test_head_counts_are_the_things_each_model_trains_on(exported):
    amodal = json.loads((exported / "annotations" / "amodal_train.json").read_text())
    visible = [a for a in amodal["annotations"] if not a["iscrowd"]]
    usable = [a for a in visible if a["valid_3d"] and not a["boundary"]]
    assert 0 < len(usable) < len(visible)  # the two models differ
    c = experiment.head_counts(Layout.pinned(exported))
    assert c["baseline"] == experiment.HeadCounts(len(amodal["images"]), len(usable), len(usable), len(usable))
    assert c["partial"] == experiment.HeadCounts(len(amodal["images"]), len(visible), len(usable), len(usable))


def _table(counts):
    model = {"iterations": 3, "batch": 2, "train_seconds": 90.0}
    return {"version": "v-test", "schedule": {"iterations": 3, "batch": 2, "lr": 0.005, "depth": 18, "device": "cpu",
                                              "detections": 5}, "seed": 1, "test_images": 6,
            "counts": {k: vars(v) for k, v in counts.items()}, "seed_reported": experiment.SEED,
            "models": {"baseline": model | {"evaluate": {"box_ap50": 0.25, "mask_ap50": 0.125, "mesh_ap50": 0.0},
                                            "pix3d_evaluator": {"box_ap@0.5": 0.5}},
                       "partial": model | {"evaluate": {"box_ap50": 0.5, "mask_ap50": 0.375, "mesh_ap50": 0.0625},
                                           "pix3d_evaluator": {"box_ap@0.5": 0.75}},
                       "panoptic": model | {"evaluate": {"pq": 0.3, "sq": 0.6, "rq": 0.5}}}}


def test_the_table_shows_ours_beside_the_seeds_with_what_trained(exported):
    counts = experiment.head_counts(Layout.pinned(exported))
    table = _table(counts)
    md = experiment.markdown(table).splitlines()
    assert len(md) == 2 + len(experiment.MODELS)
    cells = {r.split(" | ")[0].strip("| "): r.split(" | ") for r in md[2:]}
    base, part, pan = (cells[experiment.MODELS[k]] for k in ("baseline", "partial", "panoptic"))
    assert base[2:5] == ["25.0 (37.8)", "12.5 (34.2)", "0.0 (5.9)"]
    assert part[2:5] == ["50.0 (56.5)", "37.5 (52.6)", "6.2 (8.9)"]
    assert pan[5:8] == ["30.0 (46.9)", "60.0 (75.7)", "50.0 (54.4)"] and pan[1] == "-"
    b = counts["baseline"]
    assert base[1] == f"{b.instances} / {b.voxels} / {b.meshes}" and "1.5 min" in base[-1]
    html = experiment.page(table)
    assert "25.0 (37.8)" in html and "v-test" in html and "box_ap@0.5" in html


def test_the_table_is_a_derived_folder_of_the_version_it_trained_on(exported):
    ds = Layout.pinned(exported)
    index = experiment.write(exported, _table(experiment.head_counts(ds)))
    record = json.loads((ds.experiment_root / "front-render.json").read_text())
    assert record["version"] == ds.published_version()
    assert record["files"] == ["experiment.json", "index.html"] and index.is_file()
    assert json.loads((ds.experiment_root / "experiment.json").read_text())["version"] == "v-test"


def test_without_the_stack_the_command_names_the_install(exported, tmp_path):
    """In a process where detectron2 cannot be imported (as in CI), installed here or not."""
    code = ("import sys; sys.modules['detectron2'] = None; from front_render.cli import main; "
            f"sys.exit(main(['experiment', {str(exported)!r}, '--iterations', '1', '--work', {str(tmp_path / 'w')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "needs the Mesh R-CNN stack" in r.stderr and "README" in r.stderr
    assert not (tmp_path / "w").exists()  # refused before anything was made
    assert not (exported / "output").exists()


def test_a_rerun_keeps_a_finished_model_of_the_same_settings_and_trains_again_for_others(tmp_path):
    trained = []

    def train(folder):
        trained.append(folder)
        return {"evaluate": {"box_ap50": 0.5}, "run": len(trained)}

    key = {"version": "v-1", "schedule": {"iterations": 3}, "seed": 1}
    first = experiment._model(tmp_path / "baseline", key, train)
    assert experiment._model(tmp_path / "baseline", key, train) == first and len(trained) == 1
    assert experiment._model(tmp_path / "baseline", key | {"seed": 2}, train)["run"] == 2  # another seed: trains
    (tmp_path / "baseline" / "result.json").write_text('{"key": ')  # a result cut short is not a result
    assert experiment._model(tmp_path / "baseline", key | {"seed": 2}, train)["run"] == 3


def test_the_table_names_the_version_it_trained_on_when_another_is_published_meanwhile(exported, tmp_path):
    import shutil

    from front_render.cli import main

    out = tmp_path / "ds"
    shutil.copytree(exported, out, symlinks=True)
    trained_on = Layout.pinned(out)  # held, as the experiment holds it while it trains
    old = trained_on.published_version()
    assert main(["post", str(out), "--min-visible-px", "5"]) == 0  # a colleague publishes another set
    assert Layout(out).published_version() != old
    experiment.write(out, _table(experiment.head_counts(trained_on)), trained_on)
    record = json.loads((out / "experiment" / "front-render.json").read_text())
    assert record["version"] == old
