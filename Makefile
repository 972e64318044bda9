# sdagger: `make demo` runs the main job, `make test` the tests. Both install first on a fresh clone.
VENV   ?= .venv
PY     := $(VENV)/bin/python
SDAG   := $(VENV)/bin/sdagger
# torch is pinned to the CPU wheel on this machine's disk; set TORCH_SPEC="torch" to take your own build.
TORCH_SPEC ?= torch==2.13.0

.PHONY: install test test-slow demo bench lint clean

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "$(TORCH_SPEC)"
	$(PY) -m pip install -q -e ".[dev,ray,tb]"
	touch $@

install: $(VENV)/.installed

# One pytest-xdist worker per core; tests that share a fixture stay on one worker (tests/conftest.py).
test: $(VENV)/.installed
	$(PY) -m pytest -q -n auto --dist loadgroup

# The slow tier (`pytest -m slow`, which the default run deselects): the bench commands and the
# same-metrics fixtures (tests/fixtures/metrics/README.md), one process: 17 min on a loaded 2-core EPYC.
test-slow: $(VENV)/.installed
	$(PY) -m pytest -q -m slow -p no:xdist

demo: $(VENV)/.installed
	$(SDAG) demo

bench: $(VENV)/.installed
	$(SDAG) bench --json

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check src tests

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
