"""Examples run as they are; the tool's simulate/robots/plot/yaml paths and case-file errors."""

import runpy
import shutil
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
    assert "joint_names: ['J1', 'J2']" in text
    assert main(["simulate", "--robot", "qb-2dof", "--method", "ed", "--grid", "60",
                 "--viscous-friction", "0.005", "--stiffness-error", "5"]) == 0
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
