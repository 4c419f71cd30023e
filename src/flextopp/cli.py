"""The ``flextopp`` command line: ``plan``, ``simulate``, ``reproduce``, ``robots``.

Exit codes: 0 planned (status optimal), 2 invalid input, 3 infeasible, 4 solver failure or
limit, 5 planned but a dense peak exceeds a bound.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path as FsPath
from typing import Any, Sequence

import numpy as np

from .builtins import BUILTIN_NAMES, load_case
from .constraints import Bound, Bounds, Method
from .errors import FlexToppError, InvalidInputError, SolverError
from .path import CartesianPath, SplinePath, StraightPath
from .planner import PlanOptions, plan
from .result import Plan, Status
from .simulate import SimulationOptions, simulate
from .robot import Robot

EXIT = {Status.OPTIMAL: 0, Status.INFEASIBLE: 3, Status.ITERATION_LIMIT: 4,
        Status.TIME_LIMIT: 4, Status.SOLVER_FAILURE: 4, Status.BOUND_EXCEEDED: 5}
EXIT_INVALID = 2
EXIT_SOLVER = 4

PAPER_TABLE_I = {  # T [s], max theta/bar, max theta_dot/bar, max tau_m/bar
    "R": (0.39, 0.43, 83.0, 532.0), "IC": (1.03, 0.45, 0.70, 0.27),
    "ED": (0.70, 0.41, 1.0, 1.0)}


# ---------------------------------------------------------------------- case files
_CASE_KEYS = {"robot", "path", "bounds", "plan", "output"}
_ROBOT_KEYS = {"builtin", "urdf", "stiffness", "motor_inertia", "locked_joints", "gravity",
               "name"}
_PATH_KEYS = {"type", "waypoints", "start", "end", "degree", "frame", "points", "q_init",
              "axes"}
_PLAN_KEYS = {"method", "grid", "extra", "refinements", "ipopt", "solver", "bound",
              "time_limit", "gap"}
_OUTPUT_KEYS = {"rate", "csv", "npz", "json", "yaml", "plot"}


_TEXT: list[str] = []   # lines of the case file being read, for error messages


_HEADER = re.compile(r"^\[\s*([A-Za-z0-9_.\-]+)\s*\]$")
_KEY = re.compile(r"^([A-Za-z0-9_\-]+|\"[^\"]*\"|'[^']*')\s*=")


def _code_lines(lines: list[str]) -> list[str]:
    """The case file's lines with string contents blanked and comments removed, so that
    brackets, '#' and '=' inside strings or comments do not confuse :func:`_line_of`;
    multi-line strings become empty lines."""
    out, quote = [], None            # quote: the open delimiter of a multi-line string
    for line in lines:
        buf, i = [], 0
        while i < len(line):
            if quote is not None:
                if line.startswith(quote, i):
                    buf.append('""')
                    i += len(quote)
                    quote = None
                else:
                    i += 2 if line[i] == "\\" and quote.startswith('"') else 1
                continue
            ch = line[i]
            if ch == "#":
                break
            if line.startswith('"""', i) or line.startswith("'''", i):
                quote = line[i:i + 3]
                i += 3
            elif ch in "\"'":
                quote = ch
                i += 1
            else:
                buf.append(ch)
                i += 1
        if quote in ('"', "'"):       # a basic string cannot span lines (invalid TOML)
            quote = None
        out.append("".join(buf).strip())
    return out


def _line_of(section: str, key: str) -> int | None:
    """1-based line of ``key`` in table ``section`` (or of table ``key`` at the top level)
    of the current case file; lines inside multi-line arrays and strings are skipped."""
    current = "case"
    depth = 0                                   # bracket depth of an open multi-line value
    for i, t in enumerate(_code_lines(_TEXT), 1):
        if depth == 0:
            m = _HEADER.match(t)
            if m:
                current = m.group(1)
                if section == "case" and current == key:
                    return i
                continue
            k = _KEY.match(t)
            if k and k.group(1).strip("\"'") == key and current == section:
                return i
        depth = max(depth + t.count("[") + t.count("{") - t.count("]") - t.count("}"), 0)
    return None


def _where(section: str, key: str) -> str:
    line = _line_of(section, key)
    return f"{section}.{key}" + (f" (line {line})" if line else "")


def _check_keys(section: str, data: dict[str, Any], allowed: set[str]) -> None:
    if not isinstance(data, dict):
        raise InvalidInputError(section, "expected a table", value=type(data).__name__)
    for k in data:
        if k not in allowed:
            raise InvalidInputError(_where(section, k), f"unknown key; allowed: "
                                    f"{sorted(allowed)}", value=k)


def _typed(section: str, data: dict[str, Any], key: str, types: tuple[type, ...],
           default: Any = None) -> Any:
    """data[key] if it has one of ``types`` (bool is not a number here)."""
    if key not in data:
        return default
    v = data[key]
    if isinstance(v, bool) and bool not in types:
        ok = False
    else:
        ok = isinstance(v, types)
    if not ok:
        raise InvalidInputError(_where(section, key), f"expected "
                                f"{' or '.join(t.__name__ for t in types)}", value=v)
    return v


def _bound_from(key: str, val: Any) -> Bound:
    if isinstance(val, bool):
        raise InvalidInputError(_where("bounds", key), "expected a number, a list or a table",
                                value=val)
    if isinstance(val, dict):
        _check_keys(f"bounds.{key}", val, {"lower", "upper", "s"})
        if "lower" not in val or "upper" not in val:
            raise InvalidInputError(_where("bounds", key), "a table bound needs lower and upper")
        return Bound(lower=_floats("bounds", key, val["lower"]),
                     upper=_floats("bounds", key, val["upper"]),
                     s_table=None if "s" not in val else _floats("bounds", key, val["s"]))
    if isinstance(val, (int, float, list)):
        return Bound.symmetric(_floats("bounds", key, val))
    raise InvalidInputError(_where("bounds", key), "expected a number, a list or a table",
                            value=val)


def _floats(section: str, key: str, val: Any) -> np.ndarray:
    """A numeric array from a case-file value, or a typed error with the key's line."""
    if isinstance(val, bool) or (isinstance(val, list) and any(isinstance(x, bool)
                                                                for x in np.ravel(val))):
        raise InvalidInputError(_where(section, key), "expected numbers", value=val)
    try:
        return np.asarray(val, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(_where(section, key), "expected numbers (a number or a "
                                "rectangular array)", value=val) from None


def load_case_file(path: str | FsPath) -> dict[str, Any]:
    """Parse a TOML case file into robot, path, bounds, method, grid, extra, output."""
    p = FsPath(path)
    try:
        text = p.read_text()
        _TEXT[:] = text.splitlines()
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise InvalidInputError("case", "file not found", value=str(p)) from None
    except tomllib.TOMLDecodeError as exc:
        raise InvalidInputError("case", f"not valid TOML: {exc}", value=str(p)) from None
    _check_keys("case", data, _CASE_KEYS)
    rob = data.get("robot", {})
    _check_keys("robot", rob, _ROBOT_KEYS)
    for k, tp in (("builtin", (str,)), ("urdf", (str,)), ("stiffness", (list, int, float)),
                  ("motor_inertia", (list, int, float)), ("locked_joints", (list,)),
                  ("gravity", (list,)), ("name", (str,))):
        _typed("robot", rob, k, tp)
    case = None
    if "builtin" in rob:
        for k in rob:
            if k != "builtin":
                raise InvalidInputError(_where("robot", k), "not used with robot.builtin "
                                        "(give robot.urdf with stiffness and motor_inertia "
                                        "for a custom robot)", value=k)
        case = load_case(str(rob["builtin"]))
        robot: Robot = case.robot
    elif "urdf" in rob:
        for k in ("stiffness", "motor_inertia"):
            if k not in rob:
                raise InvalidInputError(f"robot.{k}", "required with robot.urdf")
        urdf = FsPath(rob["urdf"])
        if not urdf.is_absolute():
            urdf = p.parent / urdf
        robot = Robot.from_urdf(urdf, rob["stiffness"], rob["motor_inertia"],
                                locked_joints=rob.get("locked_joints", ()),
                                gravity=rob.get("gravity"), name=rob.get("name"))
    else:
        raise InvalidInputError("robot", "give robot.builtin or robot.urdf")
    pth = data.get("path", {"type": "builtin"})
    _check_keys("path", pth, _PATH_KEYS)
    kind = _typed("path", pth, "type", (str,), "builtin")
    applies = {"builtin": {"type"}, "straight": {"type", "start", "end"},
               "waypoints": {"type", "waypoints", "degree"},
               "cartesian": {"type", "frame", "points", "q_init", "axes", "degree"}}
    for k in pth:
        if kind in applies and k not in applies[kind]:
            raise InvalidInputError(_where("path", k), f"not used with path.type = {kind!r}",
                                    value=k)
    if kind == "builtin":
        if case is None:
            raise InvalidInputError("path.type", "a builtin path needs a builtin robot",
                                    value=kind)
        path = case.path
    elif kind == "straight":
        for k in ("start", "end"):
            if k not in pth:
                raise InvalidInputError(f"path.{k}", "required with path.type = 'straight'")
        path = StraightPath(_floats("path", "start", pth["start"]),
                            _floats("path", "end", pth["end"]))
    elif kind == "waypoints":
        path = SplinePath(_floats("path", "waypoints",
                                  _typed("path", pth, "waypoints", (list,))),
                          degree=_typed("path", pth, "degree", (int,), 7))
    elif kind == "cartesian":
        q_init = _typed("path", pth, "q_init", (list,))
        axes = _typed("path", pth, "axes", (list,), [0, 1, 2])
        if not all(isinstance(a, int) and not isinstance(a, bool) for a in axes):
            raise InvalidInputError(_where("path", "axes"), "expected integers 0, 1, 2",
                                    value=axes)
        path = CartesianPath(robot, _typed("path", pth, "frame", (str,)),
                             points=_floats("path", "points",
                                            _typed("path", pth, "points", (list,))),
                             q_init=None if q_init is None else _floats("path", "q_init", q_init),
                             axes=tuple(axes), degree=_typed("path", pth, "degree", (int,), 7))
    else:
        raise InvalidInputError(_where("path", "type"), "use builtin, straight, waypoints or "
                                "cartesian", value=kind)
    bnd = data.get("bounds", {})
    if not isinstance(bnd, dict):
        raise InvalidInputError("bounds", "expected a table")
    if case is not None and not bnd:
        bounds = case.bounds
    else:
        base = {} if case is None else {k: getattr(case.bounds, k)
                                        for k in Bounds.__dataclass_fields__
                                        if getattr(case.bounds, k) is not None}
        for k in bnd:
            if k not in Bounds.__dataclass_fields__:
                raise InvalidInputError(_where("bounds", k), "unknown quantity; known: "
                                        f"{sorted(Bounds.__dataclass_fields__)}", value=k)
        for k, v in bnd.items():
            b = _bound_from(k, v)
            try:                      # shapes, NaN, inf, order: checked here for the line
                b.validated(f"bounds.{k}", robot.joint_names)
            except InvalidInputError as exc:
                line = _line_of("bounds", k)
                if line is None:
                    raise
                raise InvalidInputError(f"{exc.field} (line {line})", exc.message,
                                        joint=exc.joint, value=exc.value) from None
            base[k] = b
        bounds = Bounds.from_mapping(base)
    pl = data.get("plan", {})
    _check_keys("plan", pl, _PLAN_KEYS)
    out = data.get("output", {})
    _check_keys("output", out, _OUTPUT_KEYS)
    ipopt = _typed("plan", pl, "ipopt", (dict,), {})
    for k, v in ipopt.items():
        if isinstance(v, (list, dict)):
            raise InvalidInputError(_where("plan", "ipopt"), f"option {k} must be a number "
                                    "or a string", value=v)
    options = PlanOptions(grid=_typed("plan", pl, "grid", (int,), 150),
                          refinements=_typed("plan", pl, "refinements", (int,), 3),
                          ipopt=ipopt,
                          solver=_typed("plan", pl, "solver", (str,), "local"),
                          bound=_typed("plan", pl, "bound", (bool,), False),
                          time_limit=float(_typed("plan", pl, "time_limit", (int, float),
                                                  60.0)),
                          gap=float(_typed("plan", pl, "gap", (int, float), 1e-3)))
    for k, tp in (("rate", (int, float)), ("csv", (str,)), ("npz", (str,)), ("json", (str,)),
                  ("yaml", (str,)), ("plot", (str,))):
        _typed("output", out, k, tp)
    return {"robot": robot, "path": path, "bounds": bounds,
            "method": Method.parse(_typed("plan", pl, "method", (str,), "ed")),
            "grid": options.grid, "options": options,
            "extra": list(_typed("plan", pl, "extra", (list,), [])), "output": out}


# ---------------------------------------------------------------------- commands
def _progress(msg: str) -> None:
    """One progress line on stderr (stdout stays clean for --json)."""
    print(f"[flextopp] {msg}", file=sys.stderr, flush=True)


def _resolve(args: argparse.Namespace) -> dict[str, Any]:
    """Robot, path, bounds, method, options and outputs from a case file or --robot."""
    if getattr(args, "case", None):
        c = load_case_file(args.case)
        out = dict(c["output"])
    else:
        case = load_case(args.robot)
        c = {"robot": case.robot, "path": case.path, "bounds": case.bounds,
             "method": Method.ED, "options": PlanOptions(grid=case.grid), "extra": []}
        out = {}
    if getattr(args, "method", None):
        c["method"] = Method.parse(args.method)
    if getattr(args, "grid", None):
        c["options"] = replace(c["options"], grid=args.grid)
    for key in ("solver", "time_limit", "gap"):
        if getattr(args, key, None) is not None:
            c["options"] = replace(c["options"], **{key: getattr(args, key)})
    if getattr(args, "bound", False):
        c["options"] = replace(c["options"], bound=True)
    if c["options"].solver == "global":
        c["options"] = replace(c["options"], progress=True)
    for key in ("rate", "csv", "npz", "yaml", "plot"):
        v = getattr(args, "out" if key == "csv" else key, None)
        if v is not None:
            out[key] = v
    c["output"] = out
    return c


def _write_outputs(p: Plan, out: dict[str, Any]) -> list[str]:
    written = []
    if p.b is None:
        return written
    rate = float(out.get("rate", 1000.0))
    if any(out.get(k) for k in ("csv", "npz", "yaml")):
        tr = p.sample(rate)
        for key, fn in (("csv", tr.to_csv), ("npz", tr.to_npz),
                        ("yaml", tr.to_joint_trajectory_yaml)):
            if out.get(key):
                fn(out[key])
                written.append(f"{key} at {rate:g} Hz: {out[key]}")
    if out.get("json"):
        p.to_json(out["json"])
        written.append(f"json: {out['json']}")
    if out.get("plot"):
        from .plots import plot_plan
        plot_plan(p, out["plot"])
        written.append(f"plot: {out['plot']}")
    return written


def _plan_from(c: dict[str, Any]) -> tuple[Plan, float]:
    _progress(f"planning {c['method'].name} on {c['robot'].name}, N = {c['options'].grid} ...")
    t0 = time.perf_counter()
    p = plan(c["robot"], c["path"], c["bounds"], c["method"], extra=c["extra"],
             options=c["options"])
    wall = time.perf_counter() - t0
    _progress(f"done in {wall:.2f} s: {p.status.value}, T = {p.duration:.4f} s")
    return p, wall


def cmd_plan(args: argparse.Namespace) -> int:
    c = _resolve(args)
    p, wall = _plan_from(c)
    written = _write_outputs(p, c["output"])
    if args.json:
        d = p.summary_dict()
        d["wall_seconds"] = wall
        print(json.dumps(d, indent=2))
    else:
        print(p.summary())
        for w in written:
            print(f"  wrote {w}")
    return EXIT[p.status]


def _sim_options(args: argparse.Namespace) -> SimulationOptions:
    return SimulationOptions(viscous_friction=args.viscous_friction,
                             coulomb_friction=args.coulomb_friction,
                             stiffness_error=args.stiffness_error / 100.0,
                             inertia_error=args.inertia_error / 100.0,
                             torque_limit=args.torque_limit)


def cmd_simulate(args: argparse.Namespace) -> int:
    c = _resolve(args)
    p, _ = _plan_from(c)
    print(p.summary())
    if p.b is None:
        return EXIT[p.status]
    _progress("simulating execution on the elastic robot ...")
    r = simulate(p, _sim_options(args))
    print(r.summary())
    if args.plot:
        from .plots import plot_executed
        plot_executed(p, r.signals, r.t, args.plot)
        print(f"  wrote plot: {args.plot}")
    return EXIT[p.status]


def reproduce_table(grid: int = 150) -> tuple[str, dict[str, Plan]]:
    case = load_case("qb-2dof")
    plans = {}
    for m in (Method.R, Method.IC, Method.ED):
        _progress(f"Table I: planning {m.name} ...")
        plans[m.name] = plan(case.robot, case.path, case.bounds, m,
                             options=PlanOptions(grid=grid))
    lines = ["Table I on qb-2dof (planned; peaks of |x|/bound on a dense resampling)",
             _table_head()]
    for name, p in plans.items():
        v = p.verification
        if v is None:
            lines.append(f"{name:<7}{'-':>9}  status {p.status.value}")
            continue
        lines.append(_table_row(name, p.duration, v.peak("motor_angle"),
                                v.peak("motor_velocity"), v.peak("motor_torque"),
                                PAPER_TABLE_I[name], p.status.value))
    lines.append("The paper's link masses are unknown; this uses the example-robot-data 2R "
                 "model (reference-robots.md).")
    return "\n".join(lines), plans


PAPER_TABLE_II = {"R": (0.39, 0.45, 2.25, 2.42), "IC": (1.03, 0.45, 0.76, 0.38),
                  "ED": (0.70, 0.45, 0.99, 0.98)}


def _table_head() -> str:
    return (f"{'method':<7}{'T [s]':>9}{'paper':>8}  {'max th/th_':>11}{'paper':>7}  "
            f"{'max thd/thd_':>13}{'paper':>7}  {'max tau/tau_':>13}{'paper':>7}  status")


def _table_row(name: str, T: float, a: float, v: float, t: float,
               paper: tuple[float, float, float, float], status: str) -> str:
    Ts = f"{T:>9.4f}" if T >= 0 else f"{'>' + format(-T, '.2f'):>9}"   # T < 0: not settled
    return (f"{name:<7}{Ts}{paper[0]:>8.2f}  {a:>11.3f}{paper[1]:>7.2f}  "
            f"{v:>13.3f}{paper[2]:>7.2f}  {t:>13.3f}{paper[3]:>7.2f}  {status}")


def reproduce_simulated(plans: dict[str, Plan], opts: SimulationOptions) -> str:
    lines = ["Table II on qb-2dof (executed on the simulated elastic robot: PD on the motor "
             "angles + torque feed-forward; T '>x': the link has not settled within 1 mrad "
             "of the goal by t = x)", _table_head() + "  link err [rad]"]
    for name, p in plans.items():
        if p.b is None:
            continue
        _progress(f"Table II: simulating {name} ...")
        r = simulate(p, opts)
        lines.append(_table_row(name, r.duration if r.settled else -r.t[-1],
                                r.peaks["motor_angle"],
                                r.peaks["motor_velocity"], r.peaks["motor_torque"],
                                PAPER_TABLE_II[name], "executed")
                     + f"  {r.tracking_error:.2e}")
    return "\n".join(lines)


def cmd_reproduce(args: argparse.Namespace) -> int:
    text, plans = reproduce_table(args.grid)
    print(text)
    if args.simulate:
        print()
        print(reproduce_simulated(plans, _sim_options(args)))
    if args.plot:
        from .plots import plot_comparison
        plot_comparison(plans, args.plot)
        print(f"wrote plot: {args.plot}")
    return max(EXIT[p.status] for p in plans.values())


def cmd_robots(args: argparse.Namespace) -> int:
    for name in BUILTIN_NAMES:
        case = load_case(name)
        print(f"{name}: {case.description}")
        print(case.robot.summary())
        b = case.bounds
        for f in Bounds.__dataclass_fields__:
            bound = getattr(b, f)
            if bound is not None:
                print(f"  default bound {f}: [{', '.join(f'{x:g}' for x in bound.lower)}] .. "
                      f"[{', '.join(f'{x:g}' for x in bound.upper)}]")
        print()
    return 0


def _add_sim_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("simulated execution (model mismatch)")
    g.add_argument("--viscous-friction", type=float, default=0.0, metavar="NMS",
                   help="viscous motor friction, N*m*s/rad")
    g.add_argument("--coulomb-friction", type=float, default=0.0, metavar="NM",
                   help="Coulomb motor friction, N*m")
    g.add_argument("--stiffness-error", type=float, default=0.0, metavar="PERCENT",
                   help="true stiffness = planned * (1 + PERCENT/100)")
    g.add_argument("--inertia-error", type=float, default=0.0, metavar="PERCENT",
                   help="true motor inertia = planned * (1 + PERCENT/100)")
    g.add_argument("--torque-limit", type=float, default=None, metavar="NM",
                   help="saturate the commanded motor torque at this value, N*m")


def _add_case_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("case", nargs="?", help="TOML case file (see examples/)")
    p.add_argument("--robot", default="qb-2dof", choices=BUILTIN_NAMES,
                   help="built-in robot with its default path and bounds (default qb-2dof)")
    p.add_argument("--method", choices=["r", "ic", "ed"], help="planning method (default ed)")
    p.add_argument("--grid", type=int, help="grid intervals N (default 150)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="flextopp", description="Time-optimal motion of flexible-joint robots along a "
        "path.", epilog="Exit codes: 0 planned; 2 invalid input; 3 infeasible; 4 solver "
        "failure or limit; 5 planned but a dense peak exceeds a bound.")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan one case (built-in robot or TOML case file)")
    _add_case_args(p)
    p.add_argument("--rate", type=float, help="output sampling rate, Hz (default 1000)")
    p.add_argument("--out", help="write the sampled trajectory as CSV")
    p.add_argument("--npz", help="write the sampled trajectory as NPZ")
    p.add_argument("--yaml", help="write the motor references as a JointTrajectory YAML")
    p.add_argument("--plot", help="write the paper's Fig. 3 for this plan (PNG)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    g = p.add_argument_group("global optimality (SCIP)")
    g.add_argument("--solver", choices=["local", "global"], help="local: IPOPT (default); "
                   "global: IPOPT, then SCIP's spatial branch-and-bound from that incumbent")
    g.add_argument("--bound", action="store_true", help="also certify a lower bound on T "
                   "by the convex relaxation (no branching) and report the gap")
    g.add_argument("--time-limit", dest="time_limit", type=float, metavar="S",
                   help="SCIP's time limit with --solver global (default 60)")
    g.add_argument("--gap", type=float, help="relative gap at which SCIP stops "
                   "(default 0.001)")
    p.set_defaults(func=cmd_plan)
    sm = sub.add_parser("simulate", help="plan, then execute on the simulated elastic robot")
    _add_case_args(sm)
    sm.add_argument("--plot", help="planned vs executed figure (PNG)")
    _add_sim_args(sm)
    sm.set_defaults(func=cmd_simulate)
    r = sub.add_parser("reproduce", help="the paper's Table I (and II) for R, IC, ED on qb-2dof")
    r.add_argument("--grid", type=int, default=150)
    r.add_argument("--simulate", action="store_true", help="also Table II, executed on the "
                   "simulated robot")
    r.add_argument("--plot", help="the paper's Fig. 3 a-c (PNG)")
    _add_sim_args(r)
    r.set_defaults(func=cmd_reproduce)
    b = sub.add_parser("robots", help="list the built-in robots with their parameters")
    b.set_defaults(func=cmd_robots)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except SolverError as exc:
        print(f"flextopp: solver failure: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    except FlexToppError as exc:
        print(f"flextopp: error: {exc}", file=sys.stderr)
        return EXIT_INVALID


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
