# Every target runs `setup` first, so on a fresh machine `make demo` and `make test` are the whole set-up.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl

.PHONY: setup demo test test-slow bench bench-ray lint

setup: $(VENV)/.installed

# Re-installs only when the pins or the project's metadata change (idempotent).
$(VENV)/.installed: pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q pip==24.3.1
	$(PY) -m pip install -q -c constraints.txt -e ".[dev,distributed]"
	touch $@

demo: setup
	$(PY) scripts/transfer_eval.py --landmarks 5 --fidelity realistic ideal --out outputs/demo
	@echo "demo outputs: outputs/demo/ (results.json, transfer.md, trajectories_n5.png, trajectories_n5_ideal.png, episode_n5.mp4)"

test: setup
	$(PY) -m pytest -q -m "not slow"

test-slow: setup
	$(PY) -m pytest -q -m slow

bench: setup
	$(PY) scripts/benchmark.py --json outputs/bench.json

# Ray: 1 vs 2 workers on Table I and transfer, a sweep's overhead over train.py (docs/SCALE_OUT.md).
bench-ray: setup
	$(PY) scripts/benchmark_ray.py --json outputs/bench_ray.json

# The same checks as .pre-commit-config.yaml; .ci/run runs them first, so style errors fail fast.
lint: setup
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .
