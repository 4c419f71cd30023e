"""Output files of the command line: checked before solving, written atomically, the format
from the extension; every bad value an exit code and one line, never a traceback."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flextopp.app.casefile import Output
from flextopp.app.outputs import check_outputs, write_outputs
from flextopp.errors import InvalidInputError


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flextopp", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def one_line_error(r: subprocess.CompletedProcess, code: int, *words: str) -> None:
    assert r.returncode == code, r.stderr
    assert "Traceback" not in r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("flextopp:")]
    assert len(err) == 1, r.stderr
    for w in words:
        assert w in err[0], err[0]


@pytest.mark.parametrize("out, words", [
    ("missing/x.csv", ("output.csv", "does not exist")),
    ("afile/x.csv", ("output.csv", "is a file, not a folder")),
    (".", ("--out", "unknown output format")),
    ("traj.txt", ("--out", "unknown output format '.txt'")),
])
def test_bad_output_paths_are_refused_before_solving(tmp_path, out, words):
    (tmp_path / "afile").write_text("x")
    r = run("plan", "--robot", "qb-2dof", "--grid", "12", "--out", out, cwd=tmp_path)
    one_line_error(r, 2, *words)
    assert "planning" not in r.stderr            # refused before the solve started


def test_a_bad_second_output_leaves_the_first_unwritten(tmp_path):
    r = run("plan", "--robot", "qb-2dof", "--grid", "12", "--out", "good.csv", "--plot",
            "missing/fig.png", cwd=tmp_path)
    one_line_error(r, 2, "output.plot")
    assert not (tmp_path / "good.csv").exists()


def test_out_extension_selects_the_format(tmp_path):
    r = run("plan", "--robot", "qb-2dof", "--grid", "12", "--out", "traj.npz", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    d = np.load(tmp_path / "traj.npz")
    assert d["t"][0] == 0.0 and d["q_1"].size == d["t"].size
    assert [p.name for p in tmp_path.iterdir()] == ["traj.npz"]     # no temporary left


@pytest.mark.parametrize("grid, word", [("0", ">= 8"), ("10000000", "at most 20000")])
def test_grid_out_of_range_is_an_input_error(grid, word):
    r = run("plan", "--robot", "qb-2dof", "--grid", grid)
    one_line_error(r, 2, "grid", word)


def test_unknown_figure_format_refused(tmp_path):
    r = run("plan", "--robot", "qb-2dof", "--grid", "12", "--plot", "f.xyz", cwd=tmp_path)
    one_line_error(r, 2, "output.plot", "unknown figure format")


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root may write into any folder, whatever its mode")
def test_unwritable_folder_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    with pytest.raises(InvalidInputError, match="not writable"):
        check_outputs(Output(csv=str(ro / "x.csv")))


def test_failure_while_writing_leaves_no_file(tmp_path, get_plan):
    # the folder of the second output disappears between the check and the write: the
    # first file must not appear and no temporary may be left behind
    p = get_plan("qb-2dof", "ed", 12)
    gone = tmp_path / "gone"
    gone.mkdir()
    out = Output(rate=200.0, csv=str(tmp_path / "a.csv"), plot=str(gone / "f.png"))
    check_outputs(out)
    gone.rmdir()
    with pytest.raises(InvalidInputError) as e:         # typed: exit 2, naming the file
        write_outputs(p, out)
    assert "gone" in str(e.value) and "no output was written" in str(e.value)
    assert list(tmp_path.iterdir()) == []


def test_non_utf8_case_file_is_an_input_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[robot]\n")
    one_line_error(run("plan", str(bad)), 2, "UTF-8")


def test_last_resort_handler_prints_one_line_and_debug_shows_the_traceback(monkeypatch,
                                                                           capsys):
    # failure injection: an unexpected exception inside the planner
    import flextopp.app.cli as cli

    def broken(*a, **k):
        raise RuntimeError("injected")

    monkeypatch.setattr(cli, "plan", broken)
    assert cli.main(["plan", "--robot", "qb-2dof", "--grid", "12"]) == cli.EXIT_INTERNAL
    err = capsys.readouterr().err
    assert "internal error: RuntimeError: injected" in err and "--debug" in err
    assert "Traceback" not in err
    with pytest.raises(RuntimeError, match="injected"):
        cli.main(["--debug", "plan", "--robot", "qb-2dof", "--grid", "12"])


def test_grid_auto_from_the_command_line():
    import json
    r = run("plan", "--robot", "qb-2dof", "--method", "r", "--grid", "auto", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    # grid="auto" doubles N from 50 until |T_N - T_N/2| <= 0.1 % of T (the default tolerance)
    assert d["grid"] >= 100 and d["duration_error"] <= 1e-3 * d["duration"]
    bad = run("plan", "--robot", "qb-2dof", "--grid", "x")       # argparse's usage error
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "expected a number of intervals or 'auto'" in bad.stderr
