# Set-up and the two main jobs. Each target creates .venv when it is missing.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test test-fast lint bench clean c-test c-harness lock results

# CI (CI=true, as GitHub Actions and .ci/run set it) installs the exact versions of the
# lock file; elsewhere pip resolves the ranges of pyproject.toml (docs/dependencies.md).
LOCK := requirements-lock.txt
PIP_LOCK := $(if $(filter true,$(CI)),-c $(LOCK),)

# setup.py compiles sim_plant/kernel.py (Cython): editing the kernel re-installs, so that
# the compiled module is never older than its source (a stale one is not used anyway).
# pip's own lines (Collecting ..., Installing ...) are the progress of the first install
# (a few minutes: the 80 packages of the lock file, and the plant's kernel compiled)
$(STAMP): pyproject.toml $(LOCK) setup.py sim_plant/kernel.py sim_plant/kernel.pxd
	@echo "inpipe: installing into $(VENV) (the first time takes a few minutes)"
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --progress-bar off -e '.[dev]' $(PIP_LOCK)
	touch $(STAMP)
	@echo "inpipe: installed; the command is $(VENV)/bin/inpipe"

## run: install, then the paper's scenario end to end (inpipe run)
run: $(STAMP)
	$(VENV)/bin/inpipe run

## test: install, then the whole test suite (CI: every behaviour is tested here), on
## TEST_WORKERS pytest-xdist workers (tests/conftest.py groups and orders the tests); with
## bytecode caching on (__pycache__/, git-ignored) also where PYTHONDONTWRITEBYTECODE is
## set: the suite starts some 30 interpreters, each of which would compile the project again
TEST_WORKERS ?= 2
test: $(STAMP)
	PYTHONDONTWRITEBYTECODE= $(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder

## test-fast: the edit loop: the suite without the slow traverses and the fuzz
## properties, stopping at the first failure
test-fast: $(STAMP)
	$(PY) -m pytest -x -q -m "not slow and not fuzz"

## lint: ruff and mypy (strict)
lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m mypy

## c-test: the MCU's C codec: C generated from the DBC by cantools, compiled with -Werror,
## decodes a recorded run as Python does, re-packs it byte for byte, checks the E2E vectors
C_TEST_CC ?= gcc
CFLAGS_C_TEST := -std=c99 -Wall -Wextra -Wpedantic -Werror -O2
C_BUILD ?= build/c
c-test: $(STAMP)
	$(MAKE) --no-print-directory -f $(firstword $(MAKEFILE_LIST)) c-harness

## c-harness: c-test's steps on any install: C_VENV (a venv with inpipe installed; default
## the checkout's), C_DBC (the folder of inpipe.dbc and c/, default dbc), C_NETWORK, C_BUILD
## (.ci/wheel runs it on the wheel's installed files, from a folder outside the checkout)
C_VENV ?= $(VENV)
C_DBC ?= dbc
C_NETWORK ?= tests/data/short.toml
c-harness:
	rm -rf $(C_BUILD)
	mkdir -p $(C_BUILD)
	$(C_VENV)/bin/python -m cantools generate_c_source --database-name inpipe -o $(C_BUILD) \
		$(C_DBC)/inpipe.dbc
	$(C_VENV)/bin/inpipe run -q --network $(C_NETWORK) --log $(C_BUILD)/run.log > /dev/null
	$(C_VENV)/bin/python -m dbc.c_export $(C_BUILD)/run.log $(C_BUILD)
	$(C_TEST_CC) $(CFLAGS_C_TEST) -I$(C_BUILD) -I$(C_DBC)/c -o $(C_BUILD)/codec_test \
		$(C_DBC)/c/codec_test.c $(C_DBC)/c/e2e_p01.c $(C_BUILD)/inpipe.c $(C_BUILD)/codec_table.c
	$(C_BUILD)/codec_test $(C_BUILD)/run.log $(C_BUILD)/expected.txt $(C_DBC)/c/e2e_p01_vectors.txt

## results: docs/results.md's tables from five fresh traverses of the paper's scenario,
## with the machine and its load (scripts/results_tables.py)
results: $(STAMP)
	$(PY) scripts/results_tables.py --write docs/results.md

## bench: the benchmark suite: one table, benchmarks/results.json (BENCH_ARGS="--quick": one
## repeat; "--long": also the 100 m pipeline)
BENCH_ARGS ?=
bench: $(STAMP)
	$(PY) benchmarks/bench.py $(BENCH_ARGS)

## lock: rewrite the lock file from a fresh venv with the newest versions in range
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade pip
	.lock-venv/bin/python -m pip install --quiet '.[dev]'
	.lock-venv/bin/python -m pip freeze --exclude inpipe > $(LOCK)
	rm -rf .lock-venv

clean:
	rm -rf $(C_BUILD) $(VENV) .pytest_cache .mypy_cache .ruff_cache
