# softhand: every target sets up .venv on first use, so a fresh clone needs nothing else.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# Python writes each module's compiled bytecode (__pycache__) on first import and reads it after. With
# PYTHONDONTWRITEBYTECODE set (common in containers and CI images) nothing is ever written, and every
# process compiles every module it imports from source again: 9 s of CPU instead of 3 s to start the
# reconstruction's process, twice the CPU of the test suite. What make runs writes its caches.
unexport PYTHONDONTWRITEBYTECODE

.PHONY: demo test unit system bench lint models clean warm-up

WARM := $(VENV)/.warm
# the compiled loops: numba caches them beside their source and recompiles when a source changes
KERNELS := actuation/kernels.py kinematics/kernels.py vision/kernels.py vision/refit_kernels.py vision/learned/refine.py vision/learned/sides.py sim/raycast.py

$(STAMP): pyproject.toml
	@echo "softhand: installing into $(VENV) (about half a minute the first time)"
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	@# uv (from PyPI, into the venv) resolves, downloads and installs in parallel: ~25 s with nothing cached
	@# (5 s with its cache) for what pip took ~80 s. Like pip --no-compile it leaves byte-compiling to first
	@# import. pip stays in the venv for `make models` (PyTorch's CPU wheel is a local file that only pip's
	@# configuration finds)
	$(BIN)/python -m pip install --quiet uv
	$(BIN)/uv pip install --quiet --python $(BIN)/python -e '.[dev]'
	touch $(STAMP)

# compile the per-frame loops and build the workspace database before any trial can need them
$(WARM): $(STAMP) $(KERNELS)
	$(BIN)/softhand warm-up
	touch $(WARM)

warm-up: $(WARM)

demo: $(WARM)
	$(BIN)/softhand demo

# the files holding tests marked exclusive: the second pass collects only these (collecting the whole suite
# to deselect all but a few costs ~18 s of CPU)
EXCLUSIVE := $(shell grep -rl --include='test_*.py' 'pytest.mark.exclusive' tests)

# the suite on both cores (each test file on one worker), then the tests that need the machine alone
test: $(WARM) lint
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not exclusive" --durations=15
	$(BIN)/python -m pytest -q -m exclusive --durations=5 $(EXCLUSIVE)

unit: $(STAMP)
	$(BIN)/python -m pytest -q tests/unit

system: $(WARM)
	$(BIN)/python -m pytest -q tests/system

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(WARM)
	$(BIN)/python -m benchmarks

models: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,train]'
	$(BIN)/python -m training.make_models

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
