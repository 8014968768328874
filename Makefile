# Every target depends on a setup, so a fresh clone needs nothing but `make render` / `make test`.
# `make render` installs what rendering needs (the package and its `render` extra: no torch); the tests,
# lint and benchmarks install everything (`setup`: dev, ray, render, train).
PY      ?= python3.11
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
RENDER_STAMP := $(VENV)/.installed-render
DATA    ?= data/sample
FRONT   ?= $(DATA)/3D-FRONT
FUTURE  ?= $(DATA)/3D-FUTURE-model
CAMERAS ?= $(DATA)/camera_data.json
OUT     ?= out/dataset
HOUSES  ?=
ARGS    ?=

.PHONY: setup setup-render browser render test test-pure coverage-pure bench quality exposure sheets volume-cost scale lint sample

setup: $(STAMP)

setup-render: $(RENDER_STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[dev,ray,render,train]"
	touch $(STAMP) $(RENDER_STAMP)

$(RENDER_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[render]"
	touch $(RENDER_STAMP)

$(DATA)/.done: | setup-render
	$(BIN)/front-render sample $(DATA)
	touch $@

sample: $(DATA)/.done

render: setup-render $(DATA)/.done
	$(BIN)/front-render build --front $(FRONT) --future $(FUTURE) --cameras $(CAMERAS) \
	  --out $(OUT) $(if $(HOUSES),--houses $(HOUSES)) $(ARGS)
	$(BIN)/front-render validate $(OUT)

# Chromium for the report's browser test (tests/test_report.py): installed where this may (root with apt-get);
# elsewhere that test skips and names the command.
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null && \
	  { apt-get install -y -q chromium >/dev/null 2>&1 || { apt-get update -q >/dev/null && \
	    apt-get install -y -q chromium >/dev/null; }; }; } || \
	  echo "no chromium here: the report's browser test will skip (apt-get install -y chromium)"

test: setup browser
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

test-pure: setup  # the tier that starts no Blender (conftest enforces it): about 3 minutes
	$(BIN)/python -m pytest -q -m "not render" $(PYTEST_ARGS)

COVERED := front_render/post.py,front_render/convert.py,front_render/merge.py,front_render/validate.py,front_render/evaluate.py,front_render/outputs.py,front_render/pass_outputs.py,front_render/pass_output_checks.py,front_render/image_context.py,front_render/typed_json.py
coverage-pure: setup  # line coverage of the tier without Blender (its dataset: tests/fake_worker.py's raw files)
	$(BIN)/python -m coverage erase
	$(BIN)/python -m coverage run -m pytest -q -m "not render" $(PYTEST_ARGS)
	$(BIN)/python -m coverage combine -q
	$(BIN)/python -m coverage report --include='$(COVERED)'

BENCH_DATA ?= data/bench

$(BENCH_DATA)/.done: | setup  # real-sized houses: ~15k-triangle models, 1024² textures
	$(BIN)/front-render sample $(BENCH_DATA) --model-faces 15000
	touch $@

bench: setup $(BENCH_DATA)/.done
	$(BIN)/python bench/bench_render.py --data $(BENCH_DATA) $(ARGS)
	$(BIN)/python bench/volume_cost.py --data $(BENCH_DATA)

exposure: setup $(BENCH_DATA)/.done
	$(BIN)/python bench/exposure.py --data $(BENCH_DATA) $(ARGS)

sheets: setup $(BENCH_DATA)/.done  # contact sheets a person looks at: every view, RGB beside its labels
	for mode in camera natural mixed; do \
		$(BIN)/python bench/contact_sheet.py bench/results/sheet_$$mode.png --data $(BENCH_DATA) --lighting $$mode || exit 1; \
	done

quality: setup $(BENCH_DATA)/.done
	$(BIN)/python bench/quality.py --data $(BENCH_DATA) $(ARGS)

volume-cost: setup $(BENCH_DATA)/.done  # --volume per view against the beauty render (bench/results/volume_cost.json)
	$(BIN)/python bench/volume_cost.py --data $(BENCH_DATA) $(ARGS)

scale: setup  # 3D-FRONT's full size simulated: post, validate, the reader, the exports (bench/results/scale.json)
	$(BIN)/python bench/scale.py $(ARGS)

lint: setup
	$(BIN)/ruff check front_render blender_scripts tests bench textures examples
	$(BIN)/mypy
