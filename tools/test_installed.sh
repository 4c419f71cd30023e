#!/usr/bin/env bash
# What users install, tested as they get it (`make test-installed`; CI runs it after
# `make test` and `make test-slow`):
#   1. the sdist and, built from it, the wheel (`python -m build --no-isolation`);
#   2. a clean virtual environment outside the checkout with the lock's dependencies
#      (hashes required) and the wheel alone (--no-deps);
#   3. from the unpacked sdist (not the checkout): the installed command line, then the
#      sdist's tests run against the installed package, which a pytest plugin confirms.
# Usage: bash tools/test_installed.sh PYTHON LOCK
#   PYTHON: the checkout's .venv python (it has `build`, and `uv` next to it, from the lock)
set -euo pipefail

if [ $# -ne 2 ]; then
    echo "usage: $0 PYTHON LOCK" >&2
    exit 2
fi
ROOT=$(cd "$(dirname "$0")/.." && pwd -P)
PY=$(cd "$(dirname "$1")" && pwd -P)/$(basename "$1")
LOCK=$(cd "$(dirname "$2")" && pwd -P)/$(basename "$2")
UV=$(dirname "$PY")/uv
[ -x "$UV" ] || { echo "test_installed: no uv next to $PY (make .venv/.installed)" >&2; exit 2; }

WORK=$(mktemp -d "${TMPDIR:-/tmp}/flextopp-installed.XXXXXX")
WORK=$(cd "$WORK" && pwd -P)
trap 'rm -rf "$WORK"' EXIT
case "$WORK/" in
    "$ROOT"/*) echo "test_installed: the temporary folder $WORK is inside the checkout" >&2
               exit 2 ;;
esac
DIST=$WORK/dist
VENV=$WORK/venv
UNPACKED=$WORK/unpacked
step() { printf '\n== test_installed: %s\n' "$*"; }

step "sdist and wheel (python -m build --no-isolation)"
(cd "$ROOT" && "$PY" -m build --no-isolation --outdir "$DIST" .)
SDIST=$(ls "$DIST"/flextopp-*.tar.gz)
WHEEL=$(ls "$DIST"/flextopp-*.whl)

step "clean environment from the lock: $VENV"
"$PY" -m venv --without-pip "$VENV"
# (--compile-bytecode: what pip does by default; without bytecode every process compiles
# the sources of NumPy, SciPy and numba again, ~1.2 s of a command's start)
"$UV" pip sync --quiet --compile-bytecode --python "$VENV/bin/python" --require-hashes "$LOCK"
"$UV" pip install --quiet --compile-bytecode --python "$VENV/bin/python" --no-deps "$WHEEL"

mkdir "$UNPACKED"
tar xzf "$SDIST" -C "$UNPACKED"
SRC=$(echo "$UNPACKED"/flextopp-*)

step "the wheel holds every module of the sdist's src/flextopp and the example case files"
"$VENV/bin/python" - "$WHEEL" "$SRC" <<'PY'
import sys, zipfile
from pathlib import Path
wheel, src = sys.argv[1], Path(sys.argv[2])
names = set(zipfile.ZipFile(wheel).namelist())
modules = {p.relative_to(src / "src").as_posix() for p in (src / "src/flextopp").rglob("*.py")}
cases = {f"flextopp/examples_data/{p.name}" for p in (src / "examples").glob("*.toml")}
missing = sorted((modules | cases | {"flextopp/py.typed"}) - names)
if missing or len(cases) < 5:
    sys.exit(f"the wheel lacks {missing} ({len(cases)} case files in the sdist)")
print(f"{len(modules)} modules, {len(cases)} case files")
PY

# everything below runs in the unpacked sdist, with the new environment first on PATH and
# nothing of the checkout's environment inherited
cd "$SRC"
export PATH="$VENV/bin:$PATH" VIRTUAL_ENV="$VENV"
unset PYTHONPATH PYTHONHOME PYTHONSTARTUP

step "the installed command line, in $SRC"
"$VENV/bin/python" -c "import flextopp; print('flextopp from', flextopp.__file__)"
"$VENV/bin/flextopp" robots
"$VENV/bin/flextopp" examples
"$VENV/bin/flextopp" examples --copy ./cases
"$VENV/bin/flextopp" plan cases/qb-2dof.toml --grid 40 --out t.csv
test -s t.csv

step "the sdist's tests against the installed package"
# --import-mode=importlib: pytest puts no test or root folder on sys.path (tests/conftest.py
# still adds tests/ itself, for oracles.py and tolerances.py).  The unpacked src/ is kept, as
# tests/test_layers.py reads the sources, and it cannot shadow the installed package: neither
# the working directory (first on sys.path with `python -m pytest`) nor tests/ holds a
# flextopp folder.  The plugin below checks it: every flextopp module loaded, when collection
# ends and when the session ends, must come from the new environment.
mkdir "$WORK/plugins"
cat > "$WORK/plugins/installed_check.py" <<'PY'
import os
import sys

import pytest

VENV = os.path.realpath(os.environ["FLEXTOPP_INSTALLED_VENV"]) + os.sep


def _outside():
    import flextopp  # noqa: F401 - the package the tests use
    return sorted(f"{name}: {mod.__file__}" for name, mod in list(sys.modules.items())
                  if (name == "flextopp" or name.startswith("flextopp."))
                  and getattr(mod, "__file__", None)
                  and not os.path.realpath(mod.__file__).startswith(VENV))


def pytest_collection_finish(session):
    import flextopp
    bad = _outside()
    if bad:
        pytest.exit("flextopp is not the installed package:\n  " + "\n  ".join(bad),
                    returncode=3)
    print(f"\n[installed check] flextopp from {flextopp.__file__}")


def pytest_sessionfinish(session, exitstatus):
    bad = _outside()
    if bad:
        print("\n[installed check] flextopp modules from outside the environment:\n  "
              + "\n  ".join(bad))
        session.exitstatus = 3
PY
FLEXTOPP_INSTALLED_VENV="$VENV" PYTHONPATH="$WORK/plugins" \
    "$VENV/bin/python" -m pytest -q -p no:cacheprovider -p installed_check \
    --import-mode=importlib tests

step "passed: sdist, wheel, installed command line and the sdist's tests"
