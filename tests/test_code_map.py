"""The code as a map: layer rules for imports, references that resolve, functions short enough to read."""

import ast
import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "front_render"
LAYERS = {
    "core": {"categories", "conventions", "paths", "raw_contract", "records", "config", "fingerprint", "errors",
             "atomic", "jsonio", "bounded_json", "versions", "derived", "shard", "typed_json", "lock", "volume_grid", "volume_settings", "presets", "outputs", "failures", "scene", "openings", "objio", "exrio", "image_files", "masks", "raycast", "pools",
             "__init__"},
    "sample": {"sample_houses", "shapes"},
    "load": {"front3d", "cameras", "textures", "house_inputs"},
    "render": {"resume", "jobs", "jobspec", "lighting", "camera_sampler", "executors", "workers", "render", "report",
               "certify"},
    "post": {"post", "splits", "convert", "merge", "publish", "instance3d", "house_rays", "volume", "amodal_depth",
             "pass_outputs"},
    "consume": {"dataset", "coco_stream", "exporters", "validate", "version_check", "image_context", "volume_check", "amodal_depth_check",
                "pass_output_checks", "evaluate", "seed_metrics", "shape_metrics", "panoptic_quality",
                "depth_metrics", "stats", "dataset_report", "preview", "consumer_exports", "webdataset_export", "pan3d_export", "reconstruction_quality", "occupancy", "instpifu_export", "mesh_alignment", "holistic_metrics", "glb_export", "integrations",
                "meshrcnn_adapter", "meshrcnn_targets", "experiment", "experiment_train"},
}
ALLOWED = {"core": {"core"}, "sample": {"core", "sample"}, "load": {"core", "load"},
           "render": {"core", "load", "render"}, "post": {"core", "load", "post"}, "consume": {"core", "consume"}}


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            out |= {node.module} if node.module else {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("front_render."):
            out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
    return out


def test_every_module_has_a_layer_and_imports_only_what_its_layer_may():
    layer_of = {m: layer for layer, ms in LAYERS.items() for m in ms}
    modules = {p.stem for p in PKG.glob("*.py")} - {"cli", "entry"}  # the commands: on top of everything
    assert modules == set(layer_of), f"modules without a layer: {sorted(modules - set(layer_of))}"
    for m in sorted(modules):
        deps = _imports(PKG / f"{m}.py")
        assert "bpy" not in deps, m
        for d in deps & set(layer_of):
            assert layer_of[d] in ALLOWED[layer_of[m]], f"{m} ({layer_of[m]}) imports {d} ({layer_of[d]})"


def test_every_doc_reference_resolves():
    sources = [*REPO.glob("front_render/*.py"), *REPO.glob("blender_scripts/*.py"), *REPO.glob("bench/*.py"),
               *REPO.glob("tests/*.py"), *REPO.glob("docs/*.md"), REPO / "README.md"]
    for p in sources:
        text = p.read_text()
        for ref in re.findall(r"docs/[A-Za-z0-9_]+\.md", text):
            assert (REPO / ref).is_file(), f"{p.name}: {ref} does not exist"


def test_no_function_is_too_long_to_read():
    for p in [*PKG.glob("*.py"), *REPO.glob("blender_scripts/*.py")]:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                assert n <= 60, f"{p.name}:{node.lineno} {node.name} has {n} lines"


def test_the_pure_tier_cannot_start_blender():
    """Outside the render tier, starting a Blender worker fails the test that tries (conftest's guard), so
    a green `make test-pure` proves that no Blender ran."""
    from front_render import workers

    from .conftest import BlenderStarted

    with pytest.raises(BlenderStarted):
        workers.Server(1)


def test_tests_using_a_rendering_fixture_are_left_out_of_the_pure_tier():
    path = REPO / "tests" / "test_lighting_classes.py"
    uses = {n.name for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.FunctionDef)
            and n.name.startswith("test_") and "natural_extended" in {a.arg for a in n.args.args}}
    r = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", "-m",
                        "not render", str(path)], capture_output=True, text=True, cwd=REPO)
    pure = {line.split("::")[1].split("[")[0] for line in r.stdout.splitlines() if "::" in line}
    assert uses and pure and not uses & pure, (uses, pure)


def test_the_output_contract_doc_holds_the_records_schema():
    from front_render.records import markdown

    text = (REPO / "docs" / "output_contract.md").read_text()
    table = text.split("<!-- records:begin -->\n", 1)[1].split("<!-- records:end -->", 1)[0]
    assert table == markdown(), ("docs/output_contract.md is out of date; paste the output of "
                                 "python -c 'from front_render.records import markdown; print(markdown(), end=\"\")'")


def test_the_cli_starts_without_the_renderer_the_sampler_or_the_validator():
    """Building the parser (every command, `--help`) reads defaults from config only: no numpy, Embree,
    pycocotools or OpenEXR until a command needs them."""
    code = ("import sys, front_render.cli as c; c.build_parser(); "
            "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'embreex', 'pycocotools', 'OpenEXR', 'PIL', 'scipy', 'trimesh', 'tqdm') "
            "or m.startswith('front_render.'))))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert not [m for m in loaded if not m.startswith("front_render.")], loaded
    assert len(loaded) <= 13, loaded  # small, stdlib-only modules (of 83)


def test_light_settings_are_read_only_through_the_scene_lights():
    """The settings a lighting mode ignores are derived from `RenderConfig.lights()`; a worker or post line
    reading `cfg.sun_strength` itself would make that derivation wrong (renders of other settings reused)."""
    from front_render.config import unused_by_mode

    light = set().union(*unused_by_mode().values())
    assert {"light_energy", "sun_strength", "exposure", "portals"} <= light
    found = []
    for path in [*(REPO / "front_render").glob("*.py"), *(REPO / "blender_scripts").glob("*.py")]:
        if path.name == "config.py":
            continue
        for n in ast.walk(ast.parse(path.read_text())):
            if isinstance(n, ast.Attribute) and n.attr in light and (
                    (isinstance(n.value, ast.Name) and n.value.id in ("cfg", "config", "self"))
                    or (isinstance(n.value, ast.Attribute) and n.value.attr in ("cfg", "config"))):
                found.append(f"{path.name}:{n.lineno}: .{n.attr}")
    assert not found, found


def test_what_each_lighting_mode_ignores_is_what_its_lights_do_not_show():
    import dataclasses

    from front_render.config import RenderConfig, unused_by_mode

    for mode, unused in unused_by_mode().items():
        base = RenderConfig(lighting=mode)
        for name in unused:  # changing an ignored setting changes neither the lights nor the fingerprint
            other = dataclasses.replace(base, **{name: not getattr(base, name) if name == "portals" else
                                                 "fixed" if name == "exposure" else getattr(base, name) + 7})
            assert other.lights() == base.lights() and other.output_settings() == base.output_settings()
    assert "light_energy" in unused_by_mode()["natural"] and "light_energy" not in unused_by_mode()["camera"]
    assert "exposure" not in unused_by_mode()["camera"] and "fill_energy" not in unused_by_mode()["mixed"]


def test_the_conventions_doc_holds_the_conventions_every_dataset_states():
    from front_render import records
    from front_render.conventions import CONVENTIONS, markdown

    text = (REPO / "docs" / "conventions.md").read_text()
    table = text.split("<!-- conventions:begin -->\n", 1)[1].split("<!-- conventions:end -->", 1)[0]
    assert table == markdown(), ("docs/conventions.md is out of date; paste the output of "
                                 "python -c 'from front_render.conventions import markdown; print(markdown(), end=\"\")'")
    k_doc = next(f for f in dataclasses.fields(records.ImageEntry) if f.name == "K").metadata["doc"]
    assert CONVENTIONS["K"] in k_doc and CONVENTIONS["K"] in (REPO / "docs" / "output_contract.md").read_text()


def test_the_output_contract_doc_holds_the_per_view_files_and_their_records_exist():
    from front_render import outputs, records

    text = (REPO / "docs" / "output_contract.md").read_text()
    table = text.split("<!-- outputs:begin -->\n", 1)[1].split("<!-- outputs:end -->", 1)[0]
    assert table == outputs.markdown(), ("docs/output_contract.md is out of date; paste the output of "
                                         "python -c 'from front_render import outputs; print(outputs.markdown(), end=\"\")'")
    fields = {f.name for f in dataclasses.fields(records.ImageEntry)}
    assert all(o.record_field in fields for o in outputs.VIEW_OUTPUTS if o.record_field)
    assert all(o.record_field or o.producer for o in outputs.VIEW_OUTPUTS if o.option), "an optional file no record names"


def test_registry_hooks_resolve_and_keep_to_their_layers():
    """Producers, checks and tiles are imported by name when used (outputs.hook): each must exist and live
    in the layer that may run it (a producer and its ids in post, a check and a tile in consume)."""
    from front_render import outputs

    layer_of = {m: layer for layer, mods in LAYERS.items() for m in mods}
    for o in outputs.VIEW_OUTPUTS:
        assert bool(o.option) == bool(o.producer), f"{o.kind}: an optional output has a producer, no other has"
        for spec, layer in ((o.producer, "post"), (o.global_ids, "post"), (o.check, "consume"), (o.tile, "consume")):
            if spec:
                assert callable(outputs.hook(spec)), spec
                assert layer_of[spec.split(":")[0].rsplit(".", 1)[-1]] == layer, spec


def test_every_exporter_resolves_and_what_it_writes_goes_with_its_set():
    """An export's folder is derived (removed when post publishes another set) or it lies in annotations/
    (the set's own folder); models/ and occupancy/ alone are kept, made again from the raw model they record."""
    from front_render.exporters import EXPORTERS
    from front_render.outputs import hook
    from front_render.paths import Layout

    ds = Layout(Path("/OUT"))
    for e in EXPORTERS:
        assert callable(hook(e.run)), e.run
        for part in e.writes.split(", "):
            kept = part in ("models/", "occupancy/")
            assert part.startswith("annotations/") or kept or ds.root / part.rstrip("/") in ds.derived(), part
