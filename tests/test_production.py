"""Production runs: Ray vs local, kill and resume, broken houses mixed in, disk full, loader fuzzing."""

import copy
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from front_render.cli import main
from front_render.core.errors import InputError
from front_render.load.front3d import load_house

from .conftest import fixture_path, renders

CLI = [sys.executable, "-m", "front_render.cli"]


def _args(sample_data, out, *extra):
    return ["build", "--front", str(sample_data / "3D-FRONT"), "--future", str(sample_data / "3D-FUTURE-model"),
            "--cameras", str(sample_data / "camera_data.json"), "--out", str(out), "--resolution", "48x36",
            "--samples", "1", *extra]


def _dataset_files(out):
    """Everything a user reads, with contents; raw renders, logs and timings excluded."""
    skip = {"raw", "shards", "run_report.json", "failures.jsonl", ".published"}  # the set: through its links
    out_files = {}
    for folder, _, names in os.walk(out, followlinks=True):
        for name in names:
            rel = (Path(folder) / name).relative_to(out)
            if rel.parts[0] not in skip:
                out_files[str(rel)] = (out / rel).read_bytes()
    return out_files


@pytest.fixture(scope="module")
@renders
def reference_run(sample_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    assert main(_args(sample_data, out, "--views-per-house", "3")) == 0
    return out


@pytest.mark.render
def test_ray_executor_matches_local(sample_data, reference_run, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)  # a real local cluster
    try:
        out = tmp_path / "ray"
        assert main(_args(sample_data, out, "--views-per-house", "3", "--executor", "ray", "--threads", "1")) == 0
    finally:
        ray.shutdown()
    ref, got = _dataset_files(reference_run), _dataset_files(out)
    assert sorted(ref) == sorted(got)
    for rel in ref:
        if rel.startswith(("images/", "preview/")) or rel == "dataset_info.json":
            continue  # denoised RGB may differ in the last bit with other thread counts; config records threads
        if rel == "manifest.json":  # the same but for those RGB files' digests (and dataset_info's)
            ref_m, got_m = (json.loads(x[rel]) for x in (ref, got))
            for m in (ref_m, got_m):
                m["views"] = {k: v for k, v in m["views"].items() if not k.startswith("images/")}
                m["set"].pop("dataset_info.json")
            assert ref_m == got_m
            continue
        assert ref[rel] == got[rel], rel
    report = json.loads((out / "run_report.json").read_text())
    assert report["houses"]["ok"] == 3 and report["views_rendered"] == 9


@pytest.mark.render
def test_killed_run_resumes_to_the_same_dataset(sample_data, reference_run, tmp_path):
    out = tmp_path / "killed"
    cmd = CLI + _args(sample_data, out, "--views-per-house", "3")
    raw = out / "raw"
    for kill_after in ("first beauty", "first DONE"):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            exrs = list(raw.glob("*/beauty_*.exr")) if raw.exists() else []
            dones = list(raw.glob("*/DONE")) if raw.exists() else []
            if (kill_after == "first beauty" and exrs and not dones) or (kill_after == "first DONE" and dones):
                os.killpg(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.01)
        proc.wait()
        time.sleep(0.5)
    assert main(_args(sample_data, out, "--views-per-house", "3")) == 0
    assert not list(out.rglob("*.tmp")) and not list(out.rglob("*.part*"))
    ref, got = _dataset_files(reference_run), _dataset_files(out)
    assert sorted(ref) == sorted(got)
    for rel in ref:
        if not rel.startswith("images/"):
            assert ref[rel] == got[rel], rel


def _copy_house(sample_data, dst, mutate, new_uid):
    src = sorted((sample_data / "3D-FRONT").glob("*.json"))[0]
    d = json.loads(src.read_text())
    d["uid"] = new_uid
    mutate(d)
    (dst / f"{new_uid}.json").write_text(json.dumps(d) if isinstance(d, dict) else d)


@pytest.mark.render
def test_broken_houses_fail_alone_with_clear_lines(sample_data, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(sample_data, data)
    front = data / "3D-FRONT"
    cams = json.loads((data / "camera_data.json").read_text())
    first = sorted(front.glob("*.json"))[0].stem
    broken = {
        "zz-wrong-type": lambda d: d.__setitem__("mesh", "oops"),
        "zz-traversal": lambda d: d["furniture"][0].__setitem__("jid", "../../../etc"),
        "zz-no-cameras": lambda d: None,
        "zz-bad-face": lambda d: d["mesh"][0].__setitem__("faces", [0, 1, 10 ** 6]),
    }
    for uid, fn in broken.items():
        _copy_house(sample_data, front, fn, uid)
        if uid != "zz-no-cameras":
            for k, v in list(cams.items()):
                if k.startswith(first):
                    cams[k.replace(first, uid)] = v
    (front / "zz-truncated.json").write_text((front / f"{first}.json").read_text()[:3000])
    # a model Blender and we cannot parse, and a model without texture, in otherwise good houses
    d = json.loads((front / f"{first}.json").read_text())
    jids = [f["jid"] for f in d["furniture"] if f.get("valid")]
    (data / "3D-FUTURE-model" / jids[0] / "raw_model.obj").write_text("v 1 2\nf 1 2 3\n")
    (data / "3D-FUTURE-model" / jids[1] / "texture.png").unlink()
    (data / "camera_data.json").write_text(json.dumps(cams))
    out = tmp_path / "out"
    args = ["build", "--front", str(front), "--future", str(data / "3D-FUTURE-model"), "--cameras",
            str(data / "camera_data.json"), "--out", str(out), "--resolution", "32x24", "--samples", "1",
            "--views-per-house", "2"]
    assert main(args) == 1  # something failed
    fails = {f["house"]: f for f in map(json.loads, (out / "failures.jsonl").read_text().splitlines())}
    assert set(fails) == set(broken) | {"zz-truncated"}
    assert "$.mesh" in fails["zz-wrong-type"]["reason"] and "expected list" in fails["zz-wrong-type"]["reason"]
    assert "$.furniture[0].jid" in fails["zz-traversal"]["reason"]
    assert "no camera views" in fails["zz-no-cameras"]["reason"]
    assert "$.mesh[0].faces" in fails["zz-bad-face"]["reason"]
    assert "malformed JSON" in fails["zz-truncated"]["reason"]
    report = json.loads((out / "run_report.json").read_text())
    assert report["houses"] == {"ok": 3, "failed": 5, "skipped": 0, "not_a_house": 0}
    meta = json.loads((out / "raw" / first / "meta.json").read_text())
    assert any("malformed vertex" in w for w in meta["warnings"]) and any("texture" in w for w in meta["warnings"])
    assert main(["validate", str(out)]) == 0
    # nothing was written outside OUT
    assert not (tmp_path / "etc").exists()


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))


@pytest.mark.render
def test_disk_full_is_one_clear_message_and_no_half_files(reference_run, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference_run, out)
    for p in (out / "annotations").glob("*.json"):
        p.unlink()
    shutil.rmtree(out / "shards")
    for p in (out / "images").rglob("*.jpg"):
        p.unlink()
    r = subprocess.run(CLI + ["post", str(out)], capture_output=True, text=True, preexec_fn=_limit_file_size)
    assert r.returncode != 0
    assert "Traceback" not in r.stderr and "File too large" in r.stderr
    assert not list(out.rglob("*.tmp"))
    for p in out.rglob("*.json"):
        json.loads(p.read_text())  # every JSON that exists is whole


REAL = json.loads(fixture_path("front3d/sample_house_v2.json").read_text())
_values = st.one_of(st.none(), st.booleans(), st.integers(-10**9, 10**9), st.floats(allow_nan=True),
                    st.text(max_size=5), st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=3),
                                                                                             st.integers(), max_size=2))


def _paths(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:4]):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


PATHS = list(_paths(REAL))


def test_a_face_index_too_large_for_an_integer_is_a_clear_error_not_a_cast_warning(tmp_path):
    """The fuzz test's find: 1e30 as a face index overflowed numpy's cast (a RuntimeWarning) before the range
    check refused it; the check now comes first."""
    import warnings

    d = copy.deepcopy(REAL)
    d["mesh"][0]["faces"][0] = 1e30
    p = tmp_path / "house.json"
    p.write_text(json.dumps(d))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError, match="face index outside") as e:
            load_house(p, p.parent)
    assert e.value.field.endswith(".faces") and str(p) in str(e.value)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.sampled_from(PATHS), _values, st.booleans()), min_size=1, max_size=4),
       cut=st.one_of(st.none(), st.integers(0, 20000)))
def test_fuzzed_houses_give_clear_errors_or_counted_warnings(tmp_path_factory, edits, cut):
    d = copy.deepcopy(REAL)
    for path, value, delete in edits:
        node = d
        try:
            for k in path[:-1]:
                node = node[k]
            if delete:
                del node[path[-1]]
            else:
                node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    text = json.dumps(d)
    if cut is not None:
        text = text[:cut]
    p = tmp_path_factory.mktemp("fuzz") / "house.json"
    p.write_text(text)
    try:
        s = load_house(p, p.parent)
    except InputError as e:
        assert str(p) in str(e) and e.field.startswith("$")
    else:
        assert s.uid and isinstance(s.warnings.counts, dict)
