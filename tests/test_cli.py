"""The command line: JSON output, exit codes, case files."""

import json
import subprocess
import sys

import pytest

from flextopp.app.casefile import load_case_file
from flextopp.app.cli import EXIT_INVALID, main
from tolerances import PEAK


def run(*args):
    return subprocess.run([sys.executable, "-m", "flextopp", *args], capture_output=True,
                          text=True, timeout=600)


def test_plan_json_and_csv(tmp_path):
    out = tmp_path / "traj.csv"
    r = run("plan", "--robot", "qb-2dof", "--method", "r", "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("method", "status", "duration", "grid", "solve_seconds", "peaks"):
        assert key in d
    assert d["method"] == "R" and d["status"] == "optimal" and d["grid"] == 150
    assert set(d["peaks"]) >= {"link_velocity", "link_acceleration", "link_jerk", "link_snap",
                               "motor_angle", "motor_velocity", "motor_torque",
                               "elastic_deflection"}
    assert out.read_text().startswith("t [s],s [1],s_dot [1/s],s_ddot [1/s^2],q:J1 [rad],"
                                      "q:J2 [rad],")


CASE = """
[robot]
builtin = "qb-2dof-vertical"

[bounds]
motor_angle = [0.7, 1.75]

[plan]
method = "ed"
grid = 60
"""


def test_case_file_infeasible_exit_code(tmp_path):
    f = tmp_path / "case.toml"
    f.write_text(CASE)
    assert main(["plan", str(f)]) == 3


def test_case_file_urdf_and_waypoints(tmp_path):
    from flextopp.model.robot import example_robot_data_dir
    urdf = example_robot_data_dir() / "asr_twodof_description/urdf/TwoDofs.urdf"
    f = tmp_path / "case.toml"
    f.write_text(f"""
[robot]
urdf = "{urdf}"
stiffness = [3.7092, 2.1392]
motor_inertia = [0.0231, 0.0231]

[path]
type = "waypoints"
waypoints = [[-0.8, -0.8], [-0.6, -0.5], [-0.4, -0.3], [-0.2, -0.1], [0.0, 0.1], [0.2, 0.3],
             [0.4, 0.4], [0.6, 0.6], [0.8, 0.8]]

[bounds]
link_velocity = 6.0
link_acceleration = 50.0
motor_angle = 1.75
motor_velocity = 3.0
motor_torque = 3.0
elastic_deflection = 3.14159

[plan]
method = "ed"
grid = 60
""")
    c = load_case_file(f)
    assert c.robot.n == 2 and c.options.grid == 60
    assert main(["plan", str(f)]) == 0


@pytest.mark.parametrize("text,match", [
    ("[robot]\nbuiltin = 'qb-2dof'\ncolour = 'red'\n", "robot.colour"),
    ("[robot]\nbuiltin = 'qb-2dof'\n[bounds]\nmotor_speed = 1.0\n", "bounds.motor_speed"),
    ("[robot]\nbuiltin = 'qb-9dof'\n", "qb-9dof"),
    ("[robot]\nbuiltin = 'qb-2dof'\n[plan]\nmethod = 'fast'\n", "unknown method"),
])
def test_case_file_errors(tmp_path, capsys, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    assert main(["plan", str(f)]) == EXIT_INVALID
    assert match in capsys.readouterr().err


def test_plan_bound_and_global_flags():
    # --bound: the relaxation's certificate in the JSON (R is convex: gap ~ 0, within the
    # LP and IPOPT tolerances of 1e-6, see test_global.CONVEX_EXACT; on the problem before
    # refinement, which a contract of 5 % keeps the plan on)
    r = run("plan", "--robot", "qb-2dof", "--method", "r", "--grid", "20", "--bound",
            "--dense-tolerance", "0.05", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["certificate"]["solver"] == "relaxation"
    assert d["lower_bound"] <= d["duration"] * (1 + 1e-6) and d["gap"] <= 1e-6
    # --solver global with a short limit: SCIP stops at its limit (exit code 4), the plan
    # is the verified local one, with a lower bound below it and a live progress line
    r = run("plan", "--robot", "qb-2dof", "--grid", "8", "--solver", "global",
            "--time-limit", "10", "--json")
    d = json.loads(r.stdout)
    assert r.returncode in (0, 4), r.stderr
    assert d["certificate"]["solver"] == "global" and "global:" in r.stderr
    assert d["status"] in ("optimal", "time_limit")
    assert d["lower_bound"] <= d["duration"] * (1 + 1e-6)
    assert max(d["peaks"][k] for k in d["constrained"]) <= PEAK


@pytest.mark.parametrize("args,key", [
    (("simulate", "--robot", "qb-2dof", "--viscous-friction", "-1"),
     "simulation.viscous_friction"),
    (("reproduce", "--simulate", "--stiffness-error", "-150"), "simulation.stiffness_error")])
def test_bad_simulation_options_are_refused_before_planning(args, key):
    # exit 2 naming the option, and no planning started (its progress line never appears)
    r = run(*args)
    assert r.returncode == EXIT_INVALID, r.stderr
    assert key in r.stderr and "planning" not in r.stderr and "Traceback" not in r.stderr


def test_a_command_run_in_process_counts_its_time_limit_from_its_call(monkeypatch):
    # main() called with arguments long after the module's import (a test suite, an
    # application running commands): its time limit is its own, from the call, not what is
    # left of one counted from the import (that was 0.5 s here, MIN_PLAN_SECONDS, and a
    # qbmove example then ended at its time limit); the command line's process (argv None)
    # still counts its imports
    import time as _time
    from flextopp.app import cli
    seen = []
    real = cli.plan

    def spy(*a, **k):
        seen.append(k["options"].time_limit)
        return real(*a, **k)

    monkeypatch.setattr(cli, "plan", spy)
    monkeypatch.setattr(cli, "_STARTED", _time.perf_counter() - 1000.0)
    assert cli.main(["plan", "--robot", "qb-2dof", "--grid", "20", "--time-limit", "30"]) == 0
    # (what follows the plan, AFTER_PLAN, and the argument parsing come off it)
    assert seen and 29.0 < seen[0] <= 30.0 - cli.AFTER_PLAN, seen
