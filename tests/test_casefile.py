"""The case-file schema alone (TOML -> typed, frozen case; errors with key, joint, value and
line), its line locator, and a few malformed files through the real command line."""

import dataclasses
import shutil
import subprocess
import sys
import typing
from pathlib import Path

import numpy as np
import pytest

import flextopp as ft
from flextopp.app import casefile, schema
from flextopp.app.casefile import CaseFile, Output, load_case_file, load_case_text, parse_spec
from flextopp.core.constraints import Bound, Bounds, Method
from flextopp.errors import InvalidInputError
from flextopp.model.robot import Robot, example_robot_data_dir
from flextopp.options import PlanOptions

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
R = "[robot]\nbuiltin = 'qb-2dof'\n"          # two lines; what follows starts at line 3
URDF = example_robot_data_dir() / "asr_twodof_description/urdf/TwoDofs.urdf"


def error_of(text: str) -> InvalidInputError:
    with pytest.raises(InvalidInputError) as info:
        load_case_text(text)
    return info.value


# ------------------------------------------------------------------- schema vs library
def test_plan_table_is_plan_options_plus_method_and_extra():
    names = {f.name for f in dataclasses.fields(PlanOptions)}
    assert set(schema.PlanSpec.model_fields) == names | {"method", "extra"}
    assert set(schema.PLAN_KEYS) == names | {"method", "extra"}
    defaults = schema.PlanSpec()
    for f in dataclasses.fields(PlanOptions):
        assert getattr(defaults, f.name) == getattr(PlanOptions(), f.name), f.name


def test_bounds_table_is_bounds_and_output_table_is_output():
    assert set(schema.BoundsSpec.model_fields) == {f.name for f in dataclasses.fields(Bounds)}
    assert set(schema.OUTPUT_KEYS) == {f.name for f in dataclasses.fields(Output)}


def test_literals_match_the_library():
    method = typing.get_args(typing.get_args(schema.MethodName)[0])
    assert set(method) == {m.value for m in Method}
    solver = typing.get_args(typing.get_args(schema.SolverName)[0])
    assert set(solver) == {"banded", "ipopt", "local", "global"}
    assert not hasattr(casefile, "_TEXT")          # no module-global text of the last file


def test_every_plan_option_settable_from_a_file():
    c = load_case_text(R + """
[plan]
method = "IC"                # any case
extra = ["elastic_torque"]
grid = 40
end_intervals = 3
end_points = 4
refinements = 1
midpoints = false
ipopt = { tol = 1e-7, mu_strategy = "adaptive", max_iter = 500 }
solver = "Global"
bound = true
time_limit = 5               # an int where a float is expected is fine
gap = 0.01
progress = true
""")
    assert c.options == PlanOptions(grid=40, end_intervals=3, end_points=4, refinements=1,
                                    midpoints=False, ipopt={"tol": 1e-7, "mu_strategy":
                                                            "adaptive", "max_iter": 500},
                                    solver="global", bound=True, time_limit=5.0, gap=0.01,
                                    progress=True)
    assert c.method is Method.IC and c.extra == (ft.Quantity.ELASTIC_TORQUE,)


@pytest.mark.parametrize("solver", ["banded", "ipopt", "local", "global", "LOCAL"])
def test_solver_literals_accepted_by_the_schema(solver):
    assert parse_spec(R + f"[plan]\nsolver = '{solver}'\n").plan.solver == solver.lower()


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.toml")))
def test_every_example_loads_to_a_typed_frozen_case(name):
    c = load_case_file(EXAMPLES / name)
    assert isinstance(c, CaseFile) and isinstance(c.robot, Robot)
    assert isinstance(c.bounds, Bounds) and isinstance(c.method, Method)
    assert isinstance(c.options, PlanOptions) and isinstance(c.output, Output)
    assert isinstance(c.extra, tuple) and c.path.n == c.robot.n
    assert c.source == EXAMPLES / name
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.method = Method.R  # type: ignore[misc]


def test_example_values_arrive():
    c = load_case_file(EXAMPLES / "qb-2dof-vertical.toml")
    mv = c.bounds.motor_velocity
    assert mv is not None and mv.s_table is not None
    np.testing.assert_allclose(mv.s_table, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(mv.upper[1], [2.5, 2.5])
    np.testing.assert_allclose(c.bounds.motor_angle.upper, [1.75, 1.75])
    assert c.bounds.link_jerk is not None          # the built-in defaults stay underneath
    assert c.output == Output(yaml="qb-2dof-vertical-motor.yaml")
    c = load_case_file(EXAMPLES / "qb-2dof.toml")
    assert c.output == Output(rate=1000.0, csv="qb-2dof-ed.csv", json="qb-2dof-ed.json")
    assert c.options.grid == 150 and c.method is Method.ED


def test_path_types_and_bound_forms():
    c = load_case_text(R + """
[path]
type = "spline"
degree = 5
waypoints = [[0, 0], [0.1, 0.2], [0.2, 0.3], [0.3, 0.5], [0.4, 0.6], [0.5, 0.8]]
[bounds]
link_velocity = [5, 6]
motor_torque = { lower = [-2, -3], upper = 3, s_table = [0, 1] }
""")
    assert isinstance(c.path, ft.SplinePath) and c.path.degree == 5
    np.testing.assert_allclose(c.bounds.link_velocity.lower, [-5, -6])
    assert c.bounds.motor_torque.s_table is not None
    c = load_case_text(R + "[path]\ntype = 'straight'\nstart = [0, 0]\nend = [1, 0.5]\n")
    assert isinstance(c.path, ft.StraightPath)
    np.testing.assert_allclose(c.path.q_end, [1, 0.5])


def test_relative_urdf_is_read_from_the_case_files_folder(tmp_path):
    sub = tmp_path / "robots"
    sub.mkdir()
    shutil.copy(example_robot_data_dir() / "asr_twodof_description/urdf/TwoDofs.urdf",
                sub / "arm.urdf")
    f = sub / "case.toml"
    f.write_text("""[robot]
urdf = "arm.urdf"
stiffness = [3.7, 2.1]
motor_inertia = 0.02
gravity = [0, -9.81, 0]
name = "mine"
[path]
type = "straight"
start = [0, 0]
end = [1, 1]
[bounds]
motor_torque = 3
""")
    c = load_case_file(f)
    assert c.robot.name == "mine" and c.robot.n == 2
    np.testing.assert_allclose(c.robot.motor_inertia, [0.02, 0.02])
    np.testing.assert_allclose(c.robot.gravity, [0, -9.81, 0])
    f.write_text(f.read_text().replace("arm.urdf", "nope.urdf"))
    with pytest.raises(InvalidInputError, match=r"robot.urdf \(line 2\): file not found"):
        load_case_file(f)


# ------------------------------------------------------------------- malformed inputs
# (text, "key (line n)" expected in the message, message fragment, value shown or None)
BAD = [
    # unknown keys, with the line and a hint; dotted keys and sub-tables
    (R + "[plan]\nmethod = 'ed'\ngird = 100\n", "plan.gird (line 5)",
     "did you mean 'grid'?", "100"),
    ("plan.gird = 100\n" + R, "plan.gird (line 1)", "did you mean 'grid'?", "100"),
    (R + "plan.grid = 100\n", "robot.plan (line 3)", "did you mean the table [plan]", None),
    (R + "[outputs]\nrate = 3\n", "outputs (line 3)", "did you mean 'output'?", None),
    (R + "[bounds]\nmotor_speed = 1.0\n", "bounds.motor_speed (line 4)", "unknown key", "1.0"),
    (R + "[bounds.motor_torque]\nlower = -3\nupper = 3\nupperr = 4\n",
     "bounds.motor_torque.upperr (line 6)", "did you mean 'upper'?", "4"),
    (R + "[robot.extra]\nx = 1\n", "robot.extra (line 3)", "unknown key", None),
    (R + "stiffness = [1, 2]\n", "robot.stiffness (line 3)", "not used with robot.builtin",
     "[1, 2]"),
    (R + "[path]\ntype = 'straight'\nstart = [0, 0]\nend = [1, 1]\ndegree = 5\n",
     "path.degree (line 7)", "not used with path.type = 'straight'", "5"),
    # wrong types
    (R + "[plan]\ngrid = 'many'\n", "plan.grid (line 4)", "expected int", "'many'"),
    (R + "[plan]\ngrid = 100.0\n", "plan.grid (line 4)", "expected int", "100.0"),
    (R + "[plan]\nmidpoints = 1\n", "plan.midpoints (line 4)", "expected bool", "1"),
    (R + "[plan]\nmethod = 'fast'\n", "plan.method (line 4)", "unknown method", "'fast'"),
    (R + "[plan]\nsolver = 'quick'\n", "plan.solver (line 4)", "unknown solver", "'quick'"),
    (R + "[plan]\nextra = ['link_jerk', 'link_jrek']\n", "plan.extra (line 4)",
     "did you mean 'link_jerk'?", "'link_jrek'"),
    (R + "[plan.ipopt]\ntol = 1e-8\nprint_level = [5]\n", "plan.ipopt.print_level (line 5)",
     "number or a string", "[5]"),
    (R + "[plan]\ngrid = 3\n", "plan.grid (line 4)", ">= 8", "3"),
    (R + "[output]\njson = 3\n", "output.json (line 4)", "expected str", "3"),
    ("robot = 'qb-2dof'\n", "robot (line 1)", "expected table", "'qb-2dof'"),
    (R + "[path]\ntype = 5\n", "path.type (line 4)", "unknown path type", "5"),
    (R + "[path]\ntype = 'wavy'\n", "path.type (line 4)", "straight, spline", "'wavy'"),
    (R + "[bounds]\nmotor_torque = 'x'\n", "bounds.motor_torque (line 4)", "expected numbers",
     "'x'"),
    # missing keys: the line of their table
    ("[robot]\nurdf = 'x.urdf'\nmotor_inertia = 1\n", "robot.stiffness (line 1)",
     "required with robot.urdf", None),
    (R + "\n[path]\ntype = 'straight'\nstart = [0, 0]\n", "path.end (line 4)",
     "required with path.type = 'straight'", None),
    (R + "[bounds.motor_torque]\nlower = -3\n", "bounds.motor_torque.upper (line 3)",
     "needs lower and upper", None),
    ("[plan]\ngrid = 10\n", "robot", "required: a [robot] table", None),
    # ragged arrays, also on their own line of a multi-line array
    (R + "[path]\ntype = 'waypoints'\nwaypoints = [[0,0],[0.5],[1,1]]\n",
     "path.waypoints (line 5)", "ragged array: row 1 has 1 value, row 0 has 2 values",
     "[0.5]"),
    (R + "[path]\ntype = 'waypoints'\nwaypoints = [\n  [0, 0],\n  [0.5],\n  [1, 1],\n]\n",
     "path.waypoints (line 7)", "ragged array", "[0.5]"),
    (R + "[bounds]\nmotor_torque = [[3,3],[3]]\n", "bounds.motor_torque (line 4)",
     "ragged array", "[3]"),
    # elements: the joint (index) and the element's line
    (R + "[bounds.motor_torque]\nlower = -3\nupper = [3,\n  'a']\n",
     "bounds.motor_torque.upper (line 6) (joint index 1)", "expected numbers", "'a'"),
    (R + "[bounds]\nmotor_torque = [3, true]\n", "bounds.motor_torque (line 4) (joint index 1)",
     "expected numbers", "True"),
    (R + "[path]\ntype = 'waypoints'\nwaypoints = [[0, 0],\n  [0.5, 'x']]\n",
     "path.waypoints (line 6) (joint index 1)", "at row 1", "'x'"),
    # inline tables
    (R + "[bounds]\nmotor_torque = { lower = -3, upper = 3, s = [0, 'x'] }\n",
     "bounds.motor_torque.s (line 4)", "expected numbers", "'x'"),
    (R + "[bounds]\nmotor_torque = { lower = -3, upper = 3, sss = [0, 1] }\n",
     "bounds.motor_torque.sss (line 4)", "unknown key", None),
    # values the library checks, with the case file's key and line
    (R + "[bounds]\nmotor_torque = [3, 3, 3]\n", "bounds.motor_torque (line 4)",
     "expected 2 values", "[3.0, 3.0, 3.0]"),
    (R + "[bounds]\n\nmotor_torque = [3, nan]\n", "bounds.motor_torque (line 5) (joint J2)",
     "NaN", "nan"),
    (R + "[bounds]\nmotor_torque = [3, -1]\n", "bounds.motor_torque (line 4) (joint J2)",
     "needs x > 0", "-1.0"),
    (R + "[bounds]\nmotor_torque = { lower = -3, upper = 3, s = [0, 0.5] }\n",
     "bounds.motor_torque.s_table (line 4)", "from 0 to 1", None),
    (R + "[path]\ntype = 'straight'\nstart = [0, 0, 0]\nend = [1, 1, 1]\n",
     "path.start (line 5)", "the path has 3 joints, the robot 2", None),
    (R + "[path]\ntype = 'straight'\nstart = [0, 0]\nend = [0, 0]\n", "path.end (line 6)",
     "coincide", None),
    (f"[robot]\nurdf = '{URDF}'\nstiffness = 1\nmotor_inertia = 1\n[path]\ntype = 'builtin'\n",
     "path.type (line 6)", "needs a builtin robot", "'builtin'"),
    # output.rate > 0 always, even when only JSON is written
    (R + "[output]\nrate = -5\njson = 'a.json'\n", "output.rate (line 4)", "must be > 0", "-5"),
    (R + "[output]\nrate = 0\n", "output.rate (line 4)", "must be > 0", "0"),
    (R + "[output]\nrate = inf\n", "output.rate (line 4)", "finite", "inf"),
    # comments and strings with brackets, '#' and '=' do not move the lines
    (R + "# [plan]\n[output]\ncsv = \"\"\"\n[plan]\ngrid = 1 # \"\"\"\n[plan] # [x]\ngird = 1\n",
     "plan.gird (line 9)", "did you mean 'grid'?", "1"),
    (R + "[plan] # [x] = 1\n# grid = 3\nsolver = \"local\" # ]]\nmethod = 'e[d'\n",
     "plan.method (line 6)", "unknown method", "'e[d'"),
    # [robot.spring]: a joint it names, the law's parameters, a monotone characteristic
    (R + "[robot.spring.J3]\nlaw = 'sinh'\ngain = 0.2\nrate = 9\n", "robot.spring (line 3)",
     "'J3' is no joint of the robot", "'J3'"),
    (R + "[robot.spring]\nlaw = 'sinh'\ngain = -0.2\nrate = 9\n",
     "robot.spring.gain (line 5)", "positive finite", "-0.2"),
    (R + "[robot.spring.J2]\nlaw = 'polynomial'\ncoefficients = [2.0, 0.0, -1.0]\n",
     "robot.spring.J2.coefficients (line 5) (joint J2)", "must increase on all of R", None),
    (R + "[robot.spring]\nlaw = 'qbmove'\nk = 0.0019\na = 9\n", "robot.spring (line 3)",
     "missing ['preset']", None),
    (R + "[robot.spring.J1]\nlaw = 'vsa'\nk = 0.0019\na = 9\npreset = -0.1\n",
     "robot.spring.J1.preset (line 7) (joint J1)", "non-negative", "-0.1"),
    (R + "[robot.spring]\nlaw = 'pair'\nspring = {law = 'vsa', k = 1, a = 1, preset = 0}\n"
     "preset = 0.2\n", "robot.spring.spring (line 5)", "one spring of the pair", None),
]


@pytest.mark.parametrize("text,where,fragment,value", BAD)
def test_malformed_input_names_key_line_and_value(text, where, fragment, value):
    err = error_of(text)
    msg = str(err)
    assert msg.startswith(where + ":"), msg
    assert fragment in msg, msg
    if value is not None:
        assert msg.endswith(f"[got {value}]"), msg


def test_spring_tables_arrive_and_scale():
    from flextopp.model.springs import LinearSpring, PolynomialSpring, SinhSpring
    text = (R + "stiffness_scale = [1.0, 2.0]\n[robot.spring.J2]\nlaw = 'polynomial'\n"
            "coefficients = [2.0, 0.0, 30.0]\n")
    r = load_case_text(text).robot
    assert r.springs[0] == LinearSpring(3.7092 * 1.0)          # J1 keeps its linear K
    assert r.springs[1] == PolynomialSpring((4.0, 0.0, 60.0))  # scaled torques
    assert list(r.stiffness) == [3.7092, 4.0]
    every = load_case_text(R + "[robot.spring]\nlaw = 'qbmove'\nk = 0.0019\na = 8.9992\n"
                           "preset = 0.5\n").robot
    assert every.springs == (SinhSpring.antagonistic(0.0019, 8.9992, 0.5),) * 2
    # the pair with its two motors, its springs' torques scaled (the preset kept)
    from flextopp.model.pairs import AntagonisticPair
    vsa = load_case_text(R + "stiffness_scale = 2.0\n[robot.spring]\nlaw = 'vsa'\n"
                         "k = 0.0019\na = 8.9992\npreset = 0.5\n").robot
    assert vsa.springs == (AntagonisticPair(SinhSpring(0.0038, 8.9992), 0.5),) * 2
    assert vsa.motor_names == ["J1.m1", "J1.m2", "J2.m1", "J2.m2"]


def test_errors_are_typed_with_field_and_value():
    err = error_of(R + "[plan]\ngird = 100\n")
    assert err.field == "plan.gird (line 4)" and err.value == 100
    err = error_of(R + "[bounds]\nmotor_torque = [3, true]\n")
    assert err.joint == "index 1" and err.value is True


def test_first_problem_by_line_is_reported():
    err = error_of(R + "[output]\nrate = 0\n[plan]\ngrid = 'x'\n")
    assert str(err).startswith("output.rate (line 4)")
    err = error_of("[plan]\ngrid = 'x'\n[output]\nrate = 0\n" + R)
    assert str(err).startswith("plan.grid (line 2)")


# ------------------------------------------------------------------- files
def test_file_problems(tmp_path):
    with pytest.raises(InvalidInputError, match="is a folder"):
        load_case_file(tmp_path)
    with pytest.raises(InvalidInputError, match="file not found"):
        load_case_file(tmp_path / "nope.toml")
    f = tmp_path / "latin1.toml"
    f.write_bytes(b"[robot]\nbuiltin = 'qb-2dof'\nname = 'Jos\xe9'\n")
    with pytest.raises(InvalidInputError, match=r"case \(line 3\): not UTF-8 text"):
        load_case_file(f)
    f = tmp_path / "bad.toml"
    f.write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\ngrid = = 3\n")
    with pytest.raises(InvalidInputError, match=r"case \(line 4\): not valid TOML"):
        load_case_file(f)
    f.write_text("[robot]\nbuiltin = 'qb-2dof'\n[robot]\n")
    with pytest.raises(InvalidInputError, match=r"case \(line 3\): not valid TOML"):
        load_case_file(f)
    f.write_text(R + "[bounds]\nmotor_torque = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(InvalidInputError, match="nested too deeply"):
        load_case_file(f)
    f.write_text("\ufeff" + R)                      # a byte-order mark is fine
    assert load_case_file(f).robot.name == "qb-2dof"


# ------------------------------------------------------------------- the real command line
def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "flextopp", "plan", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("name,content,expect", [
    ("dir", None, "is a folder"),
    ("latin1.toml", b"[robot]\nbuiltin = 'qb-2dof'\nname = '\xe9'\n", "case (line 3)"),
    ("bad.toml", b"[robot]\nbuiltin = 'qb-2dof'\n[plan\n", "not valid TOML"),
    ("ragged.toml", R.encode() + b"[path]\ntype = 'waypoints'\n"
     b"waypoints = [[0,0],[0.5],[1,1]]\n", "path.waypoints (line 5): ragged array"),
    ("rate.toml", R.encode() + b"[output]\nrate = -1\njson = 'x.json'\n",
     "output.rate (line 4)"),
    ("gird.toml", R.encode() + b"plan.gird = 100\n", "robot.plan (line 3)"),
])
def test_cli_malformed_case_exit_2_without_traceback(tmp_path, name, content, expect):
    if content is None:
        target = "."
    else:
        (tmp_path / name).write_bytes(content)
        target = name
    r = run_cli(target, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    err = r.stderr.strip()
    assert err.count("\n") == 0 and err.startswith("flextopp: error:"), err
    assert expect in err, err
    assert not list(tmp_path.glob("*.json"))
