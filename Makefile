# Two commands do everything on a fresh machine (README): `make demo` and `make test`.
# Both are safe to run twice: setup only installs what is missing.
PY ?= .venv/bin/python
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export OMP_WAIT_POLICY ?= PASSIVE

.PHONY: setup demo test test-all lint bench

setup: .venv/.setup-stamp

.venv/.setup-stamp: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $@

demo: setup
	$(PY) -m pipeline.cli demo

test: setup
	$(PY) -m pytest -q -m "not slow"

test-all: setup
	$(PY) -m pytest -q

lint: setup
	.venv/bin/ruff check . && .venv/bin/ruff format --check .

bench: setup
	$(PY) bench/bench_imagenav.py
