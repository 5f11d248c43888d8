# Two entry points: `make test` and `make demo`. Both build .venv on first use.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test demo bench clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch pinned to the CPU wheel that ships on this machine; unpinned pulls a CUDA build.
	$(PY) -m pip install --quiet "torch==2.13.0"
	$(PY) -m pip install --quiet -e ".[dev,bench,ray,human]"
	@touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) -m pytest -n 2 -q tests

demo: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) -m sddc_gym.demo

bench: $(STAMP)
	$(PY) benchmarks/oracle.py
	$(PY) benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) results runs .pytest_cache
