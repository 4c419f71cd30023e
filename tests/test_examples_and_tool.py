"""Examples run as they are; the tool's simulate/robots/plot/yaml paths and case-file errors."""

import runpy
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from flextopp.app.cli import EXIT_INVALID, main

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize("script", sorted(p.name for p in EXAMPLES.glob("0*.py")))
def test_example_scripts_run(script, capsys):
    runpy.run_path(str(EXAMPLES / script), run_name="__main__")
    assert capsys.readouterr().out.strip()


@pytest.mark.parametrize("case", sorted(p.name for p in EXAMPLES.glob("*.toml")))
def test_example_cases_plan(case, tmp_path, monkeypatch):
    shutil.copy(EXAMPLES / case, tmp_path / case)
    monkeypatch.chdir(tmp_path)
    assert main(["plan", case]) == 0


def test_simulate_robots_plot_yaml(tmp_path, capsys):
    png = tmp_path / "fig.png"
    yml = tmp_path / "m.yaml"
    assert main(["plan", "--robot", "qb-2dof", "--method", "ed", "--grid", "60",
                 "--plot", str(png), "--yaml", str(yml), "--rate", "200"]) == 0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    text = yml.read_text()
    assert text.count("time_from_start") == text.count("positions:") > 100
    assert 'joint_names: ["J1_motor", "J2_motor"]' in text     # motor references
    # (a 5 % stiffness error makes the executed torque exceed its bound: exit 5, see
    # test_cli_promises; friction alone is within the contract)
    assert main(["simulate", "--robot", "qb-2dof", "--method", "ed", "--grid", "60",
                 "--viscous-friction", "0.005"]) == 0
    assert "executed: T =" in capsys.readouterr().out
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    for name in ("qb-2dof", "qb-2dof-vertical", "panda-sea", "3.7092", "panda_joint7"):
        assert name in out


def test_case_file_error_names_line(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text("[robot]\nbuiltin = 'qb-2dof'\n\n[plan]\nmethod = 'ed'\ngird = 100\n")
    assert main(["plan", str(f)]) == EXIT_INVALID
    err = capsys.readouterr().err
    assert "plan.gird (line 6)" in err
    f.write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\ngrid = 'many'\n")
    assert main(["plan", str(f)]) == EXIT_INVALID
    assert "plan.grid (line 4): expected int" in capsys.readouterr().err


# ------------------------------------------------------------------ what users install

ROOT = EXAMPLES.parent
CASES = sorted(p.name for p in EXAMPLES.glob("*.toml"))


def _flextopp(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The installed command (the console script next to this interpreter)."""
    script = Path(sys.executable).with_name("flextopp")
    argv = [str(script)] if script.exists() else [sys.executable, "-m", "flextopp"]
    return subprocess.run([*argv, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def test_examples_command_lists_copies_and_refuses_overwrite(tmp_path):
    assert len(CASES) == 7
    r = _flextopp("examples", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    listed = [line.split()[0] for line in r.stdout.splitlines() if line.startswith("  ")]
    assert set(CASES) <= set(listed)
    for name in CASES:                       # one line each, with its description
        line = next(ln for ln in r.stdout.splitlines() if ln.split()[:1] == [name])
        assert len(line.split()) > 3, line

    r = _flextopp("examples", "--copy", "cases", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    copied = tmp_path / "cases"
    for name in CASES:
        assert (copied / name).read_bytes() == (EXAMPLES / name).read_bytes()
    assert not (copied / "__init__.py").exists()

    before = {p.name: p.stat().st_mtime_ns for p in copied.iterdir()}
    r = _flextopp("examples", "--copy", "cases", cwd=tmp_path)
    assert r.returncode == EXIT_INVALID
    assert "refusing to overwrite" in r.stderr and CASES[0] in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in copied.iterdir()} == before

    r = _flextopp("plan", "cases/qb-2dof.toml", "--grid", "40", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "status optimal" in r.stdout
    assert (tmp_path / "qb-2dof-ed.csv").stat().st_size > 0     # the file's [output]


def test_examples_found_as_package_data():
    """importlib.resources finds the same case files in this install (editable or wheel)."""
    from flextopp.app.examples import case_files, scripts
    assert [f.name for f in case_files()] == CASES
    assert [f.name for f in scripts()] == sorted(p.name for p in EXAMPLES.glob("0*.py"))


def test_pyproject_lists_every_subpackage():
    """pyproject.toml lists the packages (examples/ is mapped in, so no `packages.find`): a
    subpackage of src/flextopp missing there would be missing from the wheel."""
    tomllib = pytest.importorskip("tomllib")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    src = ROOT / "src"
    found = {".".join(p.parent.relative_to(src).parts)
             for p in (src / "flextopp").rglob("__init__.py")}
    assert found | {"flextopp.examples_data"} == set(config["packages"])
    assert config["package-dir"]["flextopp.examples_data"] == "examples"


def test_sdist_carries_what_its_tests_need(tmp_path):
    pytest.importorskip("build", reason="the `build` package is not installed")
    r = subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--sdist",
                        "--outdir", str(tmp_path), str(ROOT)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    (sdist,) = tmp_path.glob("flextopp-*.tar.gz")
    with tarfile.open(sdist) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
        info = next(m for m in tar.getmembers() if m.name.count("/") == 1
                    and m.name.endswith("/PKG-INFO"))
        pkg_info = tar.extractfile(info).read().decode()
    # the SPDX license expression (not the deprecated table) and its file
    assert "License-Expression: BSD-3-Clause" in pkg_info and "License-File: LICENSE" in pkg_info
    for need in ("tests/conftest.py", "tests/oracles.py", "tests/tolerances.py",
                 "examples/qb-2dof.toml", "LICENSE", "README.md", "requirements/lock.txt",
                 "src/flextopp/app/examples.py"):
        assert need in names, need
    assert {f"examples/{c}" for c in CASES} <= names
    assert any(n.startswith("docs/") for n in names) and any(n.startswith("bench/")
                                                               for n in names)


@pytest.mark.parametrize("script", sorted(EXAMPLES.glob("0*.py")), ids=lambda p: p.name)
def test_example_scripts_use_the_public_api_only(script):
    """Every import is `import flextopp as ft` (or of another package); every ft.X names an
    export of flextopp (its __all__ or a public submodule), none begins with an underscore."""
    import ast
    import flextopp
    tree = ast.parse(script.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert not (node.module or "").startswith("flextopp"), \
                f"{script.name}:{node.lineno} imports from {node.module}"
        if isinstance(node, ast.Import):
            for a in node.names:
                assert a.name == "flextopp" or not a.name.startswith("flextopp"), a.name
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id == "ft"):
            assert not node.attr.startswith("_"), f"{script.name}:{node.lineno} ft.{node.attr}"
            assert node.attr in flextopp.__all__, f"{script.name}:{node.lineno} ft.{node.attr}"
