# Two commands do all the set-up on a fresh machine, in either order:
#   make demo   -- the main job (ompl-handnet demo on the shipped model)
#   make test   -- the test suite
# Each creates .venv and installs the package into it when it is missing or stale.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv test demo bench clean

$(STAMP): setup.cfg pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(VENV)/bin/ompl-handnet info

bench: $(STAMP)
	$(PY) benchmarks/groundtruth_speed.py

clean:
	rm -rf $(VENV) build *.egg-info demo_out
