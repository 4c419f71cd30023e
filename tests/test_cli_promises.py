"""The command line keeps its promises: every output, extra and option checked before
solving, time limits of the whole process, the live line and the summary consistent,
``simulate`` exiting 5 when an executed peak exceeds a bound, ``Bounds`` taking what case
files take, progress on stderr also off a terminal."""

import json
import logging
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import flextopp as ft

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str, cwd: Path | None = None, code: str | None = None
        ) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", code, *args] if code else [sys.executable, "-m", "flextopp",
                                                              *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=300)


def error_line(r: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in r.stderr, r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("flextopp:")]
    assert len(err) == 1, r.stderr
    return err[0]


def test_an_output_folder_that_refuses_files_is_an_input_error_before_planning():
    # /proc passes a permission check on the folder but refuses new files
    r = run("plan", "--robot", "qb-2dof", "--grid", "12", "--out", "/proc/x.csv")
    assert r.returncode == 2
    line = error_line(r)
    assert "output.csv" in line and "/proc/x.csv" in line
    assert "planning" not in r.stderr                 # refused before any planning


#: runs the command line in a Python where matplotlib cannot be imported (as without the
#: plots extra)
NO_MATPLOTLIB = ("import sys; sys.modules['matplotlib'] = None\n"
                 "from flextopp.app.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.mark.parametrize("command", [["plan", "--grid", "12"], ["simulate", "--grid", "12"],
                                     ["reproduce", "--grid", "12"]])
def test_plot_without_the_plots_extra_is_refused_before_planning(tmp_path, command):
    r = run(*command, "--plot", str(tmp_path / "f.png"), code=NO_MATPLOTLIB)
    assert r.returncode == 2
    line = error_line(r)
    assert "flextopp[plots]" in line and "matplotlib" in line
    assert "planning" not in r.stderr and "Table I" not in r.stdout


def test_ipopt_options_with_the_banded_solver_are_said_to_be_unused(tmp_path):
    case = tmp_path / "c.toml"
    case.write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\nmethod = 'r'\ngrid = 20\n"
                    "ipopt = { max_iter = 500 }\n")
    r = run("plan", str(case), "--json")
    assert r.returncode == 0, r.stderr
    # said before solving (a warning on stderr) and in the plan's message
    err = r.stderr.splitlines()
    warn = [k for k, ln in enumerate(err) if "plan.ipopt options apply to IPOPT alone" in ln]
    done = [k for k, ln in enumerate(err) if "done in" in ln]
    assert warn and done and warn[0] < done[0], r.stderr
    assert "(unused here)" in json.loads(r.stdout)["message"]
    # with solver = 'ipopt' they are used, and nothing is said
    case.write_text(case.read_text().replace("grid = 20", "grid = 20\nsolver = 'ipopt'"))
    r = run("plan", str(case))
    assert r.returncode == 0 and "IPOPT alone" not in r.stderr + r.stdout


#: the whole process may run over its time limit by the interpreter's start before the
#: clock (~0.05 s), SCIP's last node and the child's exit; the issue's contract is one
#: second (measured here: 4.8 s for a 5 s limit, 5.4 s for 8, 10.6 s for 10)
TIME_LIMIT_SLACK = 1.0


@pytest.mark.slow
@pytest.mark.parametrize("limit", [5.0, 10.0])
def test_global_time_limit_is_the_whole_process(limit):
    t0 = time.perf_counter()
    r = run("plan", "--robot", "qb-2dof", "--grid", "8", "--solver", "global",
            "--time-limit", f"{limit:g}")
    wall = time.perf_counter() - t0
    assert r.returncode in (0, 4), r.stderr
    assert wall <= limit + TIME_LIMIT_SLACK, wall
    summary = [ln.strip() for ln in r.stdout.splitlines()]
    assert any(ln.startswith("objective") for ln in summary)
    live = [ln for ln in r.stderr.replace("\r", "\n").splitlines() if "incumbent" in ln]
    if not live:
        # no time left for SCIP's process to start (5 s: the CLI's start, the local plan
        # and the relaxation use ~4 s of it): the summary says so
        assert limit < 10 and "SCIP not started" in r.stdout, r.stdout
        return
    # the live line's last incumbent is the one the summary names, and says of which problem
    inc = float(live[-1].split("incumbent")[1].split()[0])
    scip = [ln for ln in summary if ln.startswith("SCIP's incumbent")]
    assert scip and abs(float(scip[0].split()[2]) - inc) <= 1e-6 * inc, (scip, live[-1])


def test_simulate_exits_5_when_an_executed_peak_exceeds_a_bound():
    # a 5 % stiffer robot than planned: the executed motor torque leaves its bound
    r = run("simulate", "--robot", "qb-2dof", "--grid", "60", "--stiffness-error", "5")
    assert r.returncode == 5, (r.stdout, r.stderr)
    assert "exceeds its bound" in r.stdout and "motor_torque" in r.stdout
    # the same plan on the robot it was made for holds its bounds
    r = run("simulate", "--robot", "qb-2dof", "--grid", "60")
    assert r.returncode == 0, (r.stdout, r.stderr)


def test_bounds_take_numbers_and_lists_as_case_files_do(get_case):
    c = get_case("qb-2dof")
    b = ft.Bounds(link_velocity=6.0, link_acceleration=[50, 50], motor_torque=3)
    ref = ft.Bounds(link_velocity=ft.Bound.symmetric([6.0, 6.0]),
                    link_acceleration=ft.Bound.symmetric([50.0, 50.0]),
                    motor_torque=ft.Bound.symmetric([3.0, 3.0]))
    T = ft.plan(c.robot, c.path, b, "r", options=ft.PlanOptions(grid=30)).duration
    assert T == ft.plan(c.robot, c.path, ref, "r", options=ft.PlanOptions(grid=30)).duration
    np.testing.assert_array_equal(b.validated(c.robot).motor_torque.lower, [-3.0, -3.0])


def test_bounds_reject_unknown_names_and_bad_values_at_construction():
    with pytest.raises(ft.InvalidInputError) as e:
        ft.Bounds(motor_torq=3.0)
    assert e.value.field == "bounds.motor_torq" and "did you mean 'motor_torque'" in str(e.value)
    with pytest.raises(ft.InvalidInputError) as e:
        ft.Bounds(motor_torque="three")
    assert e.value.field == "bounds.motor_torque"
    with pytest.raises(ft.InvalidInputError) as e:
        ft.Bounds(motor_torque=-3.0)
    assert "x > 0" in str(e.value)


def test_batch_progress_reaches_a_redirected_stderr(tmp_path):
    case = tmp_path / "c.toml"
    case.write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\nmethod = 'r'\ngrid = 12\n"
                    "[sweep]\n\"robot.stiffness_scale\" = [1.0, 2.0]\n")
    r = run("batch", str(case), "--out", str(tmp_path / "r.parquet"))
    assert r.returncode == 0, r.stderr
    # a plain line (not a terminal): the last one says all are done; in this process
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("[flextopp]")]
    assert any("in this process" in ln for ln in lines), r.stderr
    assert lines[-1].startswith("[flextopp] batch: 2/2 done, 0 not optimal"), r.stderr
    assert "\r" not in r.stderr


def test_plan_many_progress_callable_and_log_records(caplog):
    seen = []
    base = {"robot": {"builtin": "qb-2dof"}, "plan": {"method": "r", "grid": 12}}
    with caplog.at_level(logging.INFO, logger="flextopp"):
        df = ft.plan_many(ft.Sweep(base=base, axes={"robot.stiffness_scale": [1.0, 2.0]}),
                          progress=seen.append)
    assert len(df) == 2
    assert [u.done for u in seen] == [0, 1, 2, 2] and seen[-1].final
    assert seen[-1].total == 2 and "2/2 done" in seen[-1].text
    assert any("batch: 2/2 done" in r.getMessage() for r in caplog.records)


def test_grid_auto_logs_every_grid(get_case, caplog):
    c = get_case("qb-2dof")
    with caplog.at_level(logging.INFO, logger="flextopp"):
        p = ft.plan(c.robot, c.path, c.bounds, "r", options=ft.PlanOptions(grid="auto"))
    grids = [r.getMessage() for r in caplog.records if r.getMessage().startswith("grid=auto")]
    Ns = [int(m.split("N = ")[1].split(",")[0]) for m in grids]
    assert Ns == [50 * 2 ** k for k in range(len(Ns))] and Ns[-1] == p.grid


def test_grid_auto_from_the_command_line_prints_every_grid():
    r = run("plan", "--robot", "qb-2dof", "--method", "r", "--grid", "auto")
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("grid=auto: N =") >= 2, r.stderr


@pytest.mark.slow           # the docs' 36-case sweep on a local cluster of 2 workers, ~17 s
def test_the_batch_script_of_the_docs_runs_as_written(tmp_path):
    """docs/batch.md's script, at a script's top level (no __main__ guard), on a small batch
    (in this process by the rule) and with the guard the docs show for a local cluster."""
    text = (ROOT / "docs" / "batch.md").read_text()
    block = text.split("```python\n")[1].split("```")[0]
    assert 'if __name__ == "__main__":' in block
    script = tmp_path / "s.py"
    # the docs' file names, relative to a checkout: run it from one with its examples
    script.write_text(block.replace("examples/", str(ROOT / "examples") + "/"))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    small = tmp_path / "small.py"
    small.write_text(textwrap.dedent("""\
        import flextopp as ft
        base = {"robot": {"builtin": "qb-2dof"}, "plan": {"method": "r", "grid": 12}}
        df = ft.plan_many(ft.Sweep(base=base, axes={"robot.stiffness_scale": [1.0, 2.0]}))
        print(list(df["status"]))
        """))
    r = subprocess.run([sys.executable, str(small)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and "['optimal', 'optimal']" in r.stdout, r.stderr[-2000:]


def test_a_closed_pipe_is_no_internal_error():
    # `flextopp robots | head -1`: the reader leaves after one line
    p = subprocess.Popen([sys.executable, "-m", "flextopp", "robots"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, bufsize=0)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.read(10)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 0, err
    assert "internal error" not in err and "Traceback" not in err, err


#: runs flextopp's own entry with the arguments given, an exit handler reporting whether
#: Python's cycle collector was on when the process ended
ENTRY = ("import atexit, gc, sys\n"
         "atexit.register(lambda: print('collector', gc.isenabled(), file=sys.stderr))\n"
         "sys.argv = ['flextopp'] + sys.argv[1:]\n"
         "from flextopp.app.entry import run; run()")


@pytest.mark.parametrize("args, code, collector", [
    (["robots"], 0, False),
    (["--debug", "examples"], 0, False),
    (["plan", "--help"], 0, False),
    (["plan", "--robot", "no-such-robot"], 2, False),       # a usage error: argparse's 2
    (["batch", "--help"], 0, True),                          # many jobs: the collector on
])
def test_the_entry_ends_a_one_job_command_with_its_exit_handlers_and_code(args, code,
                                                                           collector):
    r = run(*args, code=ENTRY)
    assert r.returncode == code, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    # the exit handlers ran (the process ended early, not abruptly), with the collector off
    # for a one-job command only
    assert f"collector {collector}" in r.stderr.splitlines(), r.stderr[-2000:]


def test_a_plan_ending_its_process_at_once_has_written_all_its_outputs(tmp_path):
    # the process skips the interpreter's teardown: every file and stream is complete first
    out = tmp_path / "t.csv"
    r = run("plan", "--robot", "qb-2dof", "--grid", "20", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout)
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    # every 1 kHz sample from t = 0, then the end at T (the summary's duration; its JSON
    # float is the plan's own to the last digit printed)
    T = summary["duration"]
    assert rows.shape[0] == int(np.floor(T * 1000.0)) + 2
    assert rows[-1, 0] == pytest.approx(T, rel=1e-12)
    np.testing.assert_allclose(np.diff(rows[:-1, 0]), 1e-3, rtol=1e-9)
    assert "done in" in r.stderr                      # the last progress line, flushed
