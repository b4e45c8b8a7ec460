# Quick start: `make demo` (sets up .venv on first use, then runs the main job), `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: setup demo test test-fast bench bench-realtime assets clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/drake-grasp demo

test: $(STAMP)
	$(PY) -m pytest

test-fast: $(STAMP)
	$(PY) -m pytest -m "not slow"

# the benchmark suite (a few minutes; ratios against baselines in the same run): writes
# benchmarks/results.json and benchmarks/results.md (docs/performance.md explains them)
bench: $(STAMP)
	$(PY) benchmarks/perf_suite.py

bench-realtime: $(STAMP)
	$(PY) benchmarks/pick_realtime.py

assets: $(STAMP)
	$(PY) -m drake_grasp.core.assets

clean:
	rm -rf $(VENV) runs .pytest_cache
