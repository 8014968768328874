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
ROOT = {"__init__", "cli", "entry"}  # the package and the commands, on top of every layer
# What each layer (a folder of front_render/) may import besides itself; docs/architecture.md's table says the
# same (test_the_architecture_doc_is_the_tree)
ALLOWED = {"core": set(), "sample": {"core"}, "load": {"core"}, "render": {"core", "load"},
           "post": {"core", "load"}, "consume": {"core"}, "export": {"core", "consume"},
           "evaluate": {"core", "consume", "export"}, "train": {"core", "consume", "export", "evaluate"},
           "plugins": {"core", "load", "post", "consume"}}  # one module per output, found by its folder (no imports)


def _modules() -> dict[str, Path]:
    """Every module of the package by dotted name (package data folders left out)."""
    return {".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__"): p
            for p in PKG.rglob("*.py") if not p.relative_to(PKG).parts[0].startswith("_")}


def _imports(name: str, path: Path) -> set[str]:
    """The package's modules (and packages) a module imports anywhere in it, TYPE_CHECKING and function
    bodies included: a circle through a lazy import is still a circle."""
    known = _modules()
    here = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = ".".join(here.split(".")[:len(here.split(".")) - node.level + 1]) if node.level else ""
            mod = ".".join(x for x in (base, node.module or "") if x)
            out |= {m for m in (mod, *(f"{mod}.{a.name}" for a in node.names)) if m in known}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in known}
    return out - {name}


def _layer(name: str) -> str | None:
    parts = name.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in ALLOWED) else None


def _public_aliases() -> dict[str, str]:
    """Root modules other than the package and the commands: each is one star import of a layer's module
    (the names the README gives users: front_render.dataset, ...)."""
    out = {}
    for p in PKG.glob("*.py"):
        if p.stem not in ROOT:
            body = [n for n in ast.parse(p.read_text()).body if not isinstance(n, ast.Expr)]
            assert len(body) == 1 and isinstance(body[0], ast.ImportFrom) and body[0].names[0].name == "*", p.name
            out[p.stem] = f"front_render.{body[0].module}"
    return out


def test_every_module_lies_in_a_layer_folder_and_imports_only_what_its_layer_may():
    folders = {p.name for p in PKG.iterdir() if p.is_dir() and not p.name.startswith(("_", "."))}
    assert folders == set(ALLOWED), f"folders without a rule (or rules without a folder): {folders ^ set(ALLOWED)}"
    aliases = _public_aliases()
    for name, path in _modules().items():
        layer = _layer(name)
        deps = _imports(name, path)
        assert "bpy" not in {n.split(".")[0] for n in deps}, name
        if layer is None:
            continue  # the root: the package, the commands and the public aliases
        for d in deps:
            assert d == "front_render" or _layer(d) in {layer} | ALLOWED[layer], \
                f"{name} ({layer}) imports {d} ({_layer(d) or 'the root'})"
    importers = sorted(n for n, p in _modules().items() if _layer(n) != "plugins"
                       and any(_layer(d) == "plugins" for d in _imports(n, p)))
    assert not importers, f"plug-ins are found by their folder (core.outputs.discovered), not imported: {importers}"
    for alias, target in aliases.items():
        import importlib

        mod = importlib.import_module(f"front_render.{alias}")
        assert all(getattr(mod, k) is v for k, v in vars(importlib.import_module(target)).items()
                   if not k.startswith("_")), alias


def test_no_import_circles():
    """No module reaches itself through the package's imports (lazy and TYPE_CHECKING ones included)."""
    graph = {m: _imports(m, p) for m, p in _modules().items()}
    circles = []
    for start in graph:
        seen, todo = set(), list(graph[start])
        while todo:
            m = todo.pop()
            if m == start:
                circles.append(start)
                break
            if m not in seen:
                seen.add(m)
                todo += graph[m]
    assert not circles, f"modules on an import circle: {sorted(circles)}"


def test_the_architecture_doc_is_the_tree():
    """docs/architecture.md's module map names every layer folder, exactly its modules and exactly what it may
    import."""
    text = (REPO / "docs" / "architecture.md").read_text()
    rows = re.findall(r"^\| `(\w+)/` \|[^|]*\|([^|]*)\|([^|]*)\|$", text, re.M)
    assert {r[0] for r in rows} == set(ALLOWED), rows
    for folder, modules, may in rows:
        tree = {p.stem for p in (PKG / folder).glob("*.py")} - {"__init__"}
        assert set(re.findall(r"`(\w+)`", modules)) == tree, folder
        assert set(re.findall(r"`(\w+)`", may)) == ALLOWED[folder], folder


def test_every_doc_reference_resolves():
    sources = [*PKG.rglob("*.py"), *REPO.glob("blender_scripts/*.py"), *REPO.glob("bench/*.py"),
               *REPO.glob("tests/*.py"), *REPO.glob("docs/*.md"), REPO / "README.md"]
    for p in sources:
        text = p.read_text()
        for ref in re.findall(r"docs/[A-Za-z0-9_]+\.md", text):
            assert (REPO / ref).is_file(), f"{p.name}: {ref} does not exist"


def test_no_function_is_too_long_to_read():
    for p in [*PKG.rglob("*.py"), *REPO.glob("blender_scripts/*.py")]:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                assert n <= 60, f"{p.name}:{node.lineno} {node.name} has {n} lines"


def test_the_pure_tier_cannot_start_blender():
    """Outside the render tier, starting a Blender worker fails the test that tries (conftest's guard), so
    a green `make test-pure` proves that no Blender ran."""
    from front_render.render import workers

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
    from front_render.core.records import markdown

    text = (REPO / "docs" / "output_contract.md").read_text()
    table = text.split("<!-- records:begin -->\n", 1)[1].split("<!-- records:end -->", 1)[0]
    assert table == markdown(), ("docs/output_contract.md is out of date; paste the output of "
                                 "python -c 'from front_render.core.records import markdown; print(markdown(), end=\"\")'")


def test_the_cli_starts_without_the_renderer_the_sampler_or_the_validator():
    """Building the parser (every command, `--help`) reads defaults from config only: no numpy, Embree,
    pycocotools or OpenEXR until a command needs them."""
    code = ("import sys, front_render.cli as c; c.build_parser(); "
            "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'embreex', 'pycocotools', 'OpenEXR', 'PIL', 'scipy', 'trimesh', 'tqdm') "
            "or m.startswith('front_render.'))))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert not [m for m in loaded if not m.startswith("front_render.")], loaded
    modules = [m for m in loaded if m.count(".") == 2 or m == "front_render.cli"]  # not the packages
    plugins = [m for m in modules if m.startswith("front_render.plugins.")]  # their entries, read at start
    assert len(modules) - len(plugins) <= 14, modules  # small, stdlib-only modules (of 91)


def test_light_settings_are_read_only_through_the_scene_lights():
    """The settings a lighting mode ignores are derived from `RenderConfig.lights()`; a worker or post line
    reading `cfg.sun_strength` itself would make that derivation wrong (renders of other settings reused)."""
    from front_render.core.config import unused_by_mode

    light = set().union(*unused_by_mode().values())
    assert {"light_energy", "sun_strength", "exposure", "portals"} <= light
    found = []
    for path in [*PKG.rglob("*.py"), *(REPO / "blender_scripts").glob("*.py")]:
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

    from front_render.core.config import RenderConfig, unused_by_mode

    for mode, unused in unused_by_mode().items():
        base = RenderConfig(lighting=mode)
        for name in unused:  # changing an ignored setting changes neither the lights nor the fingerprint
            other = dataclasses.replace(base, **{name: not getattr(base, name) if name == "portals" else
                                                 "fixed" if name == "exposure" else getattr(base, name) + 7})
            assert other.lights() == base.lights() and other.output_settings() == base.output_settings()
    assert "light_energy" in unused_by_mode()["natural"] and "light_energy" not in unused_by_mode()["camera"]
    assert "exposure" not in unused_by_mode()["camera"] and "fill_energy" not in unused_by_mode()["mixed"]


def test_the_conventions_doc_holds_the_conventions_every_dataset_states():
    from front_render.core import records
    from front_render.core.conventions import CONVENTIONS, markdown

    text = (REPO / "docs" / "conventions.md").read_text()
    table = text.split("<!-- conventions:begin -->\n", 1)[1].split("<!-- conventions:end -->", 1)[0]
    assert table == markdown(), ("docs/conventions.md is out of date; paste the output of "
                                 "python -c 'from front_render.core.conventions import markdown; print(markdown(), end=\"\")'")
    k_doc = next(f for f in dataclasses.fields(records.ImageEntry) if f.name == "K").metadata["doc"]
    assert CONVENTIONS["K"] in k_doc and CONVENTIONS["K"] in (REPO / "docs" / "output_contract.md").read_text()


def test_the_output_contract_doc_holds_the_per_view_files_and_their_records_exist():
    from front_render.core import outputs, records

    text = (REPO / "docs" / "output_contract.md").read_text()
    table = text.split("<!-- outputs:begin -->\n", 1)[1].split("<!-- outputs:end -->", 1)[0]
    assert table == outputs.markdown(), ("docs/output_contract.md is out of date; paste the output of "
                                         "python -c 'from front_render.core import outputs; print(outputs.markdown(), end=\"\")'")
    fields = {f.name for f in dataclasses.fields(records.ImageEntry)}
    assert all(o.record_field in fields for o in outputs.VIEW_OUTPUTS if o.record_field)
    assert all(o.record_field or o.option for o in outputs.VIEW_OUTPUTS if o.option), "an optional file no record names"


def test_every_optional_output_has_its_producer_and_its_check_and_nothing_else_does():
    """The tables post and consume run (post.producers, consume.plugins, consume.preview.TILES) name exactly
    the optional outputs: one entry missing, and convert would never make its file or validate never check
    it."""
    from front_render.consume.plugins import OUTPUT_CHECKS
    from front_render.consume.preview import TILES
    from front_render.core import outputs
    from front_render.post.producers import GLOBAL_IDS, PRODUCERS

    assert set(PRODUCERS) == set(OUTPUT_CHECKS) == set(outputs.OPTIONAL)
    assert set(GLOBAL_IDS) <= set(PRODUCERS) and set(TILES) <= set(outputs.OPTIONAL)
    assert all(map(callable, [*PRODUCERS.values(), *GLOBAL_IDS.values(), *OUTPUT_CHECKS.values(), *TILES.values()]))


def test_every_exporter_resolves_and_what_it_writes_goes_with_its_set():
    """An export's folder is derived (removed when post publishes another set) or it lies in annotations/
    (the set's own folder); models/ and occupancy/ alone are kept, made again from the raw model they record."""
    from front_render.core.paths import Layout
    from front_render.export.exporters import EXPORTERS

    ds = Layout(Path("/OUT"))
    for e in EXPORTERS:
        assert callable(e.run), e.name
        for part in e.writes.split(", "):
            kept = part in ("models/", "occupancy/")
            assert part.startswith("annotations/") or kept or ds.root / part.rstrip("/") in ds.derived(), part


def _help(parser, command: str) -> str:
    import io
    from contextlib import redirect_stdout

    text = io.StringIO()
    with redirect_stdout(text), pytest.raises(SystemExit):
        parser.parse_args([command, "--help"])
    return " ".join(text.getvalue().split())


def test_every_settings_class_is_offered_from_its_fields_alone():
    """The output settings (--volume's, the plug-in's) on post and the sampler's on build: each offered field
    is an option whose help shows the field's default, a value given reaches the settings, and none given is
    the dataclass's defaults: no default written twice."""
    from front_render.cli import _config, _post_options, _sampler, build_parser
    from front_render.core import outputs
    from front_render.core.config import SamplerConfig, option_name
    from front_render.core.volume_settings import VolumeSettings

    parser = build_parser()
    post, build = _help(parser, "post"), _help(parser, "build")
    with_settings = [o for o in outputs.POST if o.settings]
    assert {o.kind for o in with_settings} >= {"volume", "amodal_normals"}
    for cls, flat in [(o.settings, post) for o in with_settings] + [(SamplerConfig, build)]:
        for f in dataclasses.fields(cls):
            if not f.metadata.get("offered", True):
                continue
            default = ",".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
            assert f"--{option_name(f)}" in flat, f.name
            assert f"default {default}" in flat or f.name.startswith("depth"), f.name
    d = VolumeSettings()
    assert f"default {d.depth_min},{d.depth_max}" in post
    assert _post_options(parser.parse_args(["post", "OUT"])).settings == {}
    a = parser.parse_args(["post", "OUT", *(o.option for o in with_settings)])
    assert _post_options(a).settings == {o.kind: o.settings() for o in with_settings}
    a = parser.parse_args(["post", "OUT", "--volume", "--volume-size", "64", "--volume-grid", "pan3d",
                           "--volume-depth", "0.5,4"])
    assert _post_options(a).settings["volume"] == VolumeSettings(size=64, grid="pan3d", depth_min=0.5, depth_max=4.0)
    base = ["build", "--front", "F", "--future", "M", "--out", "O"]
    a = parser.parse_args(base)
    assert _sampler(a, _config(a)) == SamplerConfig()
    a = parser.parse_args([*base, "--camera-height", "0.75,0.75", "--views-per-room", "5", "--fov", "58.5",
                           "--seed", "3", "--camera-min-coverage", "0.05"])
    assert _sampler(a, _config(a)) == SamplerConfig(height=(0.75, 0.75), views_per_room=5, fov_y=58.5, seed=3,
                                                    min_coverage=0.05)


def test_one_thing_geometry_from_the_shard_to_the_annotations():
    """A thing's 3D fields are defined once (records.Geometry3D, in both annotation records); merge copies
    them by name from the shard's Thing, which must hold each with the same type (valid_3d, merge's own
    judgement, aside), and the worker's InstanceSpec shares the identity fields with it."""
    import typing

    from front_render.core import records, shard
    from front_render.core.raw_contract import InstanceSpec

    hints = {c: typing.get_type_hints(c) for c in (records.Geometry3D, shard.Thing, InstanceSpec,
                                                   records.ThingAnnotation, records.AmodalAnnotation)}
    geometry = set(hints[records.Geometry3D]) - {"valid_3d"}
    assert all(hints[shard.Thing].get(k) == hints[records.Geometry3D][k] for k in geometry), \
        sorted(k for k in geometry if hints[shard.Thing].get(k) != hints[records.Geometry3D][k])
    for ann in (records.ThingAnnotation, records.AmodalAnnotation):
        assert all(hints[ann][k] == hints[records.Geometry3D][k] for k in hints[records.Geometry3D]), ann
    for k in ("pass_index", "instance_key", "jid", "category_id", "model"):
        assert hints[InstanceSpec][k] == hints[shard.Thing][k], k
    # the reader's record: every geometry field (copied by name), and nothing the annotations do not hold
    from front_render.consume.dataset import InstanceRecord

    reader = {f.name for f in dataclasses.fields(InstanceRecord)}
    assert set(hints[records.Geometry3D]) <= reader
    assert reader - set(hints[records.ThingAnnotation]) - set(hints[records.AmodalAnnotation]) == {
        "amodal_bbox", "_rle", "_amodal_rle"}  # the amodal file's bbox and the two masks


def test_a_decoder_name_is_a_decoder():
    """ViewOutput.decoder is a Literal (mypy checks the entries); it names exactly DECODERS and the plug-ins'."""
    import typing

    from front_render.core import outputs

    assert set(typing.get_args(outputs.Decoder)) == set(outputs.DECODERS) | {"plugin"}
    assert all(p.decode is not None for p in outputs.discovered() if p.output.decoder == "plugin")


def test_the_wheel_ships_every_package_folder():
    """pyproject's `packages` is a list kept by hand (setuptools needs it for the package-dir mapping of
    blender_scripts/ and textures/): a layer folder missing there is missing from every non-editable install."""
    import tomllib

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {".".join(p.parent.relative_to(REPO).parts) for p in PKG.rglob("__init__.py")}
    mapped = {"front_render._blender_scripts", "front_render._textures"} | {
        f"front_render._textures.{d.name}" for d in (REPO / "textures").iterdir() if d.is_dir()}
    assert listed == folders | mapped
