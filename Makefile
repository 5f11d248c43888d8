# Two entry points: `make test` and `make demo`. Both build .venv on first use.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
# Two steps: the packages (what ruff and mypy need), then the numba kernels compiled into their cache (what the
# suite needs). `make test` starts ruff and mypy as soon as the packages are in: mypy (about 40 s of CPU with no
# cache, as on a fresh clone) then runs beside the single-threaded kernel compilation (about 20 s) instead of
# taking that share from the suite's two workers later.
PACKAGES := $(VENV)/.packages
# Bytecode is written for every command here, even where the shell sets PYTHONDONTWRITEBYTECODE (some shells and
# containers do): each module then compiles once, on its first import, not again in every process.
unexport PYTHONDONTWRITEBYTECODE
STAMP    := $(VENV)/.installed

.PHONY: install test test-all suite suite-all lint format type demo bench leaderboard leaderboard-quick sample-complexity clean

# Where pip finds the torch CPU wheel on this machine (its find-links setting); uv reads no pip configuration, so it
# is handed over. Empty where pip has none: then pip installs everything (the fallback below).
FIND_LINKS ?= $(shell $(PYTHON) -m pip config get global.find-links 2>/dev/null)
TORCH      := torch==2.13.0
UV         := uv==0.13.15
EXTRAS     := .[dev,bench,ray,human]

$(PACKAGES): pyproject.toml
	# The venv has no pip of its own (ensurepip took 9 s of the 10 s `venv` took); the machine's pip puts uv in it,
	# and uv installs the project, torch included. torch is pinned to the CPU wheel in pip's find-links folder: an
	# unpinned torch, or one from the index, is a CUDA build of several GB. uv installs in parallel (pip alone took
	# 5 min 18 s on 2 idle cores; pip for torch and uv for the rest, 49 s; uv for all, 40 s). If uv cannot run, or
	# the machine has no find-links folder, pip does it all, in the venv (ensurepip first).
	@test -x $(PY) || $(PYTHON) -m venv --without-pip $(VENV)
	$(PYTHON) -m pip --python $(PY) install --quiet --no-compile "$(UV)" 2>/dev/null \
		|| { $(PY) -m ensurepip --upgrade > /dev/null && $(PY) -m pip install --quiet --no-compile "$(UV)"; }
	$(if $(FIND_LINKS),$(VENV)/bin/uv pip install --quiet --python $(PY) $(foreach d,$(FIND_LINKS),--find-links $(d)) "$(TORCH)" -e "$(EXTRAS)",false) \
		|| { $(PY) -m pip --version > /dev/null 2>&1 || $(PY) -m ensurepip --upgrade > /dev/null; \
		     $(PY) -m pip install --quiet --no-compile "$(TORCH)" && $(PY) -m pip install --quiet --no-compile -e "$(EXTRAS)"; }
	# No byte-compiling of the whole venv: each module compiles on its first import (bytecode is written, see
	# `unexport` above), so only what runs is compiled. Compiling all of site-packages (torch, ray, ...) took
	# 130 s of CPU at install; the modules the suite and the demo import cost about 23 s the first time.
	@touch $@

# The numba kernels compile once, into their cache, instead of once in each test worker.
$(STAMP): $(PACKAGES)
	OMP_NUM_THREADS=1 $(PY) -c "from sddc_gym import kernels; kernels.warmup()"
	@touch $@

# Once per venv, beside the kernels: collecting the suite imports the whole stack (torch, SB3, cvxpy, ...) and
# rewrites the test modules' assertions, writing their bytecode once; without it both xdist workers (and the
# first subprocesses) did that work at the same time in the suite.
WARM := $(VENV)/.warm
$(WARM): $(PACKAGES)
	OMP_NUM_THREADS=1 $(PY) -m pytest --collect-only -q -n 0 tests > /dev/null
	@touch $@

install: $(STAMP)

# CI (.ci/run) runs `make test` on every submission: the linters, the type checker and the suite without the tests
# marked slow, side by side (mypy is single-threaded and would leave a core idle for a minute before pytest starts);
# any of the three failing fails `make test`. `make test-all` adds the slow tests (minutes each).
# Every test has the per-test limit of pyproject.toml ([tool.pytest.ini_options] timeout).
# --dist loadgroup: tests are handed out one by one as workers free up (xdist's default "load"), except that the
# tests marked @pytest.mark.xdist_group(NAME) run on one worker, so an expensive module fixture (the paper quick
# run, the coarse proof record, a local Ray, the estimated constants) is built once rather than once per worker.
# With PYTHONDONTWRITEBYTECODE set (unexported above), every xdist worker rewrote the assertions of every test
# module and of the hypothesis package again on every run (about 10 s of CPU per worker), and every training or
# solver subprocess compiled the project's modules again.
PYTEST := OMP_NUM_THREADS=1 $(PY) -m pytest -n 2 --dist loadgroup -q

# Without a mypy cache (a fresh clone, as in CI) writing one is pure cost: a cold run took 46.7 s of CPU
# incremental and 36.0 s with --no-incremental (load 2). So `make test` writes none unless one is there already
# (`make type` writes it; later runs then take a few seconds).
TEST_MYPY = $(if $(wildcard .mypy_cache),,--no-incremental)

test: $(PACKAGES)
	@$(MAKE) --no-print-directory -j 3 --output-sync=line lint type suite MYPY_FLAGS="$(TEST_MYPY)"

test-all: $(PACKAGES)
	@$(MAKE) --no-print-directory -j 3 --output-sync=line lint type suite-all MYPY_FLAGS="$(TEST_MYPY)"

suite: $(STAMP) $(WARM)
	$(PYTEST) -m "not slow" tests

suite-all: $(STAMP) $(WARM)
	$(PYTEST) tests

lint: $(PACKAGES)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(PACKAGES)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

type: $(PACKAGES)
	$(VENV)/bin/mypy $(MYPY_FLAGS)

demo: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) -m baselines.demo

bench: $(STAMP)
	$(PY) benchmarks/oracle.py
	$(PY) benchmarks/env_throughput.py

# The leaderboard (docs/leaderboard.md): every learner x {paper, rungs 2..64} x 5 seeds (15 503 CPU-s measured: about 2 h 10 min on 2 cores, docs/benchmark.md).
# Resumable: run it again after a kill and it continues (cells in results/leaderboard/). On a Ray cluster:
# make leaderboard LEADERBOARD_ARGS="--ray --address auto".
LEADERBOARD_ARGS ?= --workers 2
leaderboard: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) benchmarks/leaderboard.py $(LEADERBOARD_ARGS)

leaderboard-quick: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) benchmarks/leaderboard.py --quick

# Steps to within 5 % / 1 % of J* per learner, read off the leaderboard runs' checkpoints (docs/sample_complexity.md).
sample-complexity: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) benchmarks/sample_complexity.py

clean:
	rm -rf $(VENV) results runs .pytest_cache
