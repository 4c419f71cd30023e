# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/flextopp plan --robot qb-2dof --method ed --out demo-ed.csv
	$(VENV)/bin/flextopp reproduce

test: $(STAMP)
	$(PY) -m mypy
	$(PY) -m pytest -q

# the few heavy tests (global solves), marked slow; CI runs them after `make test`
test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	cd bench && ../$(PY) run_all.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
