# Two commands on a fresh machine: `make demo` and `make test`.
# The environment comes from the committed lock (requirements/lock.txt, hashes included):
# `make lock` re-resolves it deliberately, `make test-latest` tries the newest releases.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
UV := $(VENV)/bin/uv
UV_VERSION := 0.13.8
LOCK := requirements/lock.txt
STAMP := $(VENV)/.installed
# the platform the lock is resolved for (the wheels of every dependency exist for it)
LOCK_FLAGS := --python-version 3.11 --python-platform x86_64-manylinux_2_28 --generate-hashes

.PHONY: demo test test-slow test-installed test-latest lock bench dist clean

# bytecode compiled at install (pip's default, not uv's): without it every process compiles
# the sources of NumPy, SciPy, numba again (the command line's start: 2.0-2.3 s instead of 0.9)
$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet uv==$(UV_VERSION)
	$(UV) pip sync --quiet --compile-bytecode --python $(PY) --require-hashes $(LOCK)
	$(UV) pip install --quiet --python $(PY) --no-deps --no-build-isolation -e .
	$(PY) -m compileall -q src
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

# what users install: the sdist and the wheel, the wheel in a clean environment from the
# lock, its command line and the unpacked sdist's tests run outside the checkout
test-installed: $(STAMP)
	bash tools/test_installed.sh $(PY) $(LOCK)

dist: $(STAMP)
	rm -rf dist
	$(PY) -m build --no-isolation --outdir dist .

# drift seen on purpose: the newest releases in a separate environment, then the suite
test-latest: $(STAMP)
	rm -rf .venv-latest
	$(PYTHON) -m venv .venv-latest
	$(UV) pip install --quiet --compile-bytecode --python .venv-latest/bin/python --upgrade \
	    -e '.[test]'
	.venv-latest/bin/python -m mypy
	.venv-latest/bin/python -m pytest -q

# re-resolve the lock to the newest releases (then `make test`, and commit the lock)
lock: $(STAMP)
	$(UV) pip compile --quiet --upgrade $(LOCK_FLAGS) pyproject.toml --extra test \
	    requirements/build.in -o $(LOCK)

bench: $(STAMP)
	cd bench && ../$(PY) run_all.py

clean:
	rm -rf $(VENV) .venv-latest build dist *.egg-info src/*.egg-info
