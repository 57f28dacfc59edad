# Two entry points (see README "Quick start"): `make train` and `make test`.
# Each creates .venv on first use and installs the package into it (not editable,
# so the tests see what a user's `pip install` gets).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# On a machine with an NVIDIA driver, pull JAX's CUDA plugin as well.
GPU_EXTRA := $(shell command -v nvidia-smi >/dev/null 2>&1 && echo ",cuda")
OUT ?= runs/quickstart-$(shell date +%Y%m%d-%H%M%S)
TRAIN_ARGS ?=
# pytest-xdist workers; each test module runs whole on one (its module fixtures
# once). The suite is XLA-compile bound, so 2 workers gain on 2 cores (README).
TEST_WORKERS ?= 2

.PHONY: train test lint install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml $(shell find fars_jax assets -type f -not -path '*/__pycache__/*')
	$(BIN)/python -m pip install -q ".[test$(GPU_EXTRA)]"
	touch $@

install: $(VENV)/.installed

# The offscreen OpenGL back end for the rendering tests (egl or osmesa); installs
# Mesa's from Debian's packages where neither works (tests/setup_render.sh).
$(VENV)/.render: $(VENV)/.installed tests/setup_render.sh
	sh tests/setup_render.sh $(BIN)/python > $@.tmp && mv $@.tmp $@

train: $(VENV)/.installed
	$(BIN)/fars-train --scenario easy --reward mamdani --seed 0 --out $(OUT) $(TRAIN_ARGS)

test: $(VENV)/.installed $(VENV)/.render
	$(BIN)/ruff check fars_jax tests experiments
	cd tests && MUJOCO_GL=$$(cat ../$(VENV)/.render) JAX_PLATFORMS=cpu \
		../$(BIN)/python -m pytest -q -p no:cacheprovider -n $(TEST_WORKERS) --dist loadfile \
		--durations=20 .

clean:
	rm -rf $(VENV) build *.egg-info
