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

.PHONY: setup setup-render meshrcnn-stack mshalign browser render test test-pure coverage-pure bench quality exposure sheets volume-cost scale lint sample

setup: $(STAMP)

setup-render: $(RENDER_STAMP)

# setuptools ends every editable install of a layout like ours (not src/) with a 10-line "Editable
# installation" notice (be careful with folders named like the package); the checkout is that folder on
# purpose. Only that notice is filtered: its other warnings (a package missing from `packages`) still show.
QUIET_EDITABLE := PYTHONWARNINGS="ignore:Editable installation"

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(QUIET_EDITABLE) $(BIN)/pip install -q -e ".[dev,ray,render,train]"
	touch $(STAMP) $(RENDER_STAMP)

$(RENDER_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(QUIET_EDITABLE) $(BIN)/pip install -q -e ".[render]"
	touch $(RENDER_STAMP)

$(DATA)/.done: | setup-render
	$(BIN)/front-render sample $(DATA)
	touch $@

sample: $(DATA)/.done

render: setup-render $(DATA)/.done
	$(BIN)/front-render build --front $(FRONT) --future $(FUTURE) --cameras $(CAMERAS) \
	  --out $(OUT) $(if $(HOUSES),--houses $(HOUSES)) $(ARGS)
	$(BIN)/front-render validate $(OUT)

# Mesh R-CNN's stack (front-render experiment, tests/test_meshrcnn.py): detectron2, pytorch3d and Mesh R-CNN have
# no wheels, so they are cloned at these commits and built from source against the `train` extra's torch
# (~45 min on 2 cores; FORCE_CUDA=1 on a CUDA machine). Needs the internet; CI does not run it.
STACK   ?= .stack
D2_COMMIT   := 02b5c4e295e990042a714712c21dc79b731e8833
P3D_COMMIT  := 9381c4016376345bb795b97c45a6c2de66db354a
MRCNN_COMMIT := 2c6ecbe9da47cc3e70061ded9d6c48ccad49c4a3
FORCE_CUDA ?= 0

$(STACK)/%/.git:
	git clone -q https://github.com/facebookresearch/$*.git $(STACK)/$*

meshrcnn-stack: setup $(STACK)/detectron2/.git $(STACK)/pytorch3d/.git $(STACK)/meshrcnn/.git
	git -C $(STACK)/detectron2 checkout -q $(D2_COMMIT)
	git -C $(STACK)/pytorch3d checkout -q $(P3D_COMMIT)
	git -C $(STACK)/meshrcnn checkout -q $(MRCNN_COMMIT)
	sed -i 's/-std=c++17/-std=c++20/' $(STACK)/pytorch3d/setup.py  # torch 2.14's headers need C++20
	FORCE_CUDA=$(FORCE_CUDA) MAX_JOBS=$${MAX_JOBS:-2} $(BIN)/pip install -q --no-build-isolation -e $(STACK)/detectron2
	FORCE_CUDA=$(FORCE_CUDA) MAX_JOBS=$${MAX_JOBS:-2} $(BIN)/pip install -q --no-build-isolation -e $(STACK)/pytorch3d
	$(BIN)/pip install -q --no-build-isolation -e $(STACK)/meshrcnn --config-settings editable_mode=compat
	$(BIN)/python -c "from front_render import meshrcnn_adapter as m; r = m.available(); print(r or 'Mesh R-CNN stack: ok'); raise SystemExit(bool(r))"

# GAPS `mshalign`, the alignment InstPIFu's object metric runs before its distances: tests/test_mesh_alignment.py
# compares front_render.evaluate.mesh_alignment with it (skipped without it). Needs the internet and GL/GLU's libraries;
# GLEW's headers are replaced by a stand-in (mshalign draws nothing). CI does not run it.
GAPS_COMMIT := c7e5b3231c4d1eff25ef0e4f04273e094494a3e1
GAPS_FLAGS  := USER_CFLAGS="-I$(abspath $(STACK))/gaps-glew -w"
mshalign: $(STACK)/gaps/bin/x86_64/mshalign

$(STACK)/gaps/bin/x86_64/mshalign:
	test -d $(STACK)/gaps/.git || git clone -q https://github.com/tomfunkhouser/gaps.git $(STACK)/gaps
	git -C $(STACK)/gaps checkout -q $(GAPS_COMMIT)
	mkdir -p $(STACK)/gaps-glew/GL
	printf '#define GL_GLEXT_PROTOTYPES 1\n#include <GL/gl.h>\n#include <GL/glext.h>\n#define GLEW_OK 0\nstatic inline int glewInit(void) { return GLEW_OK; }\n' \
	  > $(STACK)/gaps-glew/GL/glew.h
	for p in RNBasics R2Shapes R3Shapes jpeg png fglut; do $(MAKE) -s -C $(STACK)/gaps/pkgs/$$p opt $(GAPS_FLAGS) || exit 1; done
	$(MAKE) -s -C $(STACK)/gaps/apps/mshalign opt $(GAPS_FLAGS) OPENGL_LIBS="-pthread -lfglut -lGLU -lGL -lm"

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

COVERED := front_render/post/post.py,front_render/post/convert.py,front_render/post/merge.py,front_render/consume/validate.py,front_render/evaluate/evaluate.py,front_render/core/outputs.py,front_render/post/pass_outputs.py,front_render/consume/pass_output_checks.py,front_render/consume/image_context.py,front_render/core/typed_json.py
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
