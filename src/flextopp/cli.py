"""The ``flextopp`` command line: ``plan``, ``reproduce``, ``robots``.

Exit codes: 0 planned (status optimal), 2 invalid input, 3 infeasible, 4 solver failure or
limit, 5 planned but a dense peak exceeds a bound.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path as FsPath
from typing import Any, Sequence

import numpy as np

from .builtins import BUILTIN_NAMES, load_case, load_robot
from .constraints import Bound, Bounds, Method
from .errors import FlexToppError, InvalidInputError
from .path import SplinePath, StraightPath
from .planner import PlanOptions, plan
from .result import Plan, Status
from .robot import Robot

EXIT = {Status.OPTIMAL: 0, Status.INFEASIBLE: 3, Status.ITERATION_LIMIT: 4,
        Status.TIME_LIMIT: 4, Status.SOLVER_FAILURE: 4, Status.BOUND_EXCEEDED: 5}
EXIT_INVALID = 2

PAPER_TABLE_I = {  # T [s], max theta/bar, max theta_dot/bar, max tau_m/bar
    "R": (0.39, 0.43, 83.0, 532.0), "IC": (1.03, 0.45, 0.70, 0.27),
    "ED": (0.70, 0.41, 1.0, 1.0)}


# ---------------------------------------------------------------------- case files
_CASE_KEYS = {"robot", "path", "bounds", "plan", "output"}
_ROBOT_KEYS = {"builtin", "urdf", "stiffness", "motor_inertia", "locked_joints", "gravity",
               "name"}
_PATH_KEYS = {"type", "waypoints", "start", "end", "degree"}
_PLAN_KEYS = {"method", "grid", "extra"}
_OUTPUT_KEYS = {"rate", "csv", "npz", "json"}


def _check_keys(section: str, data: dict[str, Any], allowed: set[str]) -> None:
    if not isinstance(data, dict):
        raise InvalidInputError(section, "expected a table", value=type(data).__name__)
    for k in data:
        if k not in allowed:
            raise InvalidInputError(f"{section}.{k}", f"unknown key; allowed: "
                                    f"{sorted(allowed)}", value=k)


def _bound_from(key: str, val: Any) -> Bound:
    if isinstance(val, dict):
        _check_keys(f"bounds.{key}", val, {"lower", "upper", "s"})
        if "lower" not in val or "upper" not in val:
            raise InvalidInputError(f"bounds.{key}", "a table bound needs lower and upper")
        return Bound(lower=np.asarray(val["lower"], float), upper=np.asarray(val["upper"], float),
                     s_table=None if "s" not in val else np.asarray(val["s"], float))
    if isinstance(val, (int, float, list)):
        return Bound.symmetric(val)
    raise InvalidInputError(f"bounds.{key}", "expected a number, a list or a table",
                            value=val)


def load_case_file(path: str | FsPath) -> dict[str, Any]:
    """Parse a TOML case file into robot, path, bounds, method, grid, extra, output."""
    p = FsPath(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise InvalidInputError("case", "file not found", value=str(p)) from None
    except tomllib.TOMLDecodeError as exc:
        raise InvalidInputError("case", f"not valid TOML: {exc}", value=str(p)) from None
    _check_keys("case", data, _CASE_KEYS)
    rob = data.get("robot", {})
    _check_keys("robot", rob, _ROBOT_KEYS)
    case = None
    if "builtin" in rob:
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
    kind = pth.get("type", "builtin")
    if kind == "builtin":
        if case is None:
            raise InvalidInputError("path.type", "a builtin path needs a builtin robot",
                                    value=kind)
        path = case.path
    elif kind == "straight":
        path = StraightPath(np.asarray(pth.get("start"), float), np.asarray(pth.get("end"), float))
    elif kind == "waypoints":
        path = SplinePath(np.asarray(pth.get("waypoints"), float), degree=int(pth.get("degree", 7)))
    else:
        raise InvalidInputError("path.type", "use builtin, straight or waypoints", value=kind)
    bnd = data.get("bounds", {})
    if not isinstance(bnd, dict):
        raise InvalidInputError("bounds", "expected a table")
    if case is not None and not bnd:
        bounds = case.bounds
    else:
        base = {} if case is None else {k: getattr(case.bounds, k)
                                        for k in Bounds.__dataclass_fields__
                                        if getattr(case.bounds, k) is not None}
        base.update({k: _bound_from(k, v) for k, v in bnd.items()})
        bounds = Bounds.from_mapping(base)
    pl = data.get("plan", {})
    _check_keys("plan", pl, _PLAN_KEYS)
    out = data.get("output", {})
    _check_keys("output", out, _OUTPUT_KEYS)
    return {"robot": robot, "path": path, "bounds": bounds,
            "method": Method.parse(pl.get("method", "ed")), "grid": int(pl.get("grid", 150)),
            "extra": list(pl.get("extra", [])), "output": out}


# ---------------------------------------------------------------------- commands
def _write_outputs(p: Plan, rate: float, csv: str | None, npz: str | None,
                   js: str | None) -> None:
    if p.b is None:
        return
    if csv or npz:
        tr = p.sample(rate)
        if csv:
            tr.to_csv(csv)
        if npz:
            tr.to_npz(npz)
    if js:
        p.to_json(js)


def cmd_plan(args: argparse.Namespace) -> int:
    if args.case:
        c = load_case_file(args.case)
        robot, path, bounds = c["robot"], c["path"], c["bounds"]
        method = Method.parse(args.method) if args.method else c["method"]
        grid = args.grid or c["grid"]
        extra = c["extra"]
        out = c["output"]
        rate = float(args.rate or out.get("rate", 1000.0))
        csv, npz, js = args.out or out.get("csv"), args.npz or out.get("npz"), out.get("json")
    else:
        case = load_case(args.robot)
        robot, path, bounds = case.robot, case.path, case.bounds
        method = Method.parse(args.method or "ed")
        grid = args.grid or case.grid
        extra, rate, csv, npz, js = [], float(args.rate or 1000.0), args.out, args.npz, None
    t0 = time.perf_counter()
    p = plan(robot, path, bounds, method, extra=extra, options=PlanOptions(grid=grid))
    wall = time.perf_counter() - t0
    _write_outputs(p, rate, csv, npz, js)
    if args.json:
        d = p.summary_dict()
        d["wall_seconds"] = wall
        print(json.dumps(d, indent=2))
    else:
        print(p.summary())
        if csv:
            print(f"  trajectory at {rate:g} Hz written to {csv}")
    return EXIT[p.status]


def reproduce_table(grid: int = 150) -> tuple[str, dict[str, Plan]]:
    case = load_case("qb-2dof")
    plans = {m.name: plan(case.robot, case.path, case.bounds, m,
                          options=PlanOptions(grid=grid)) for m in (Method.R, Method.IC,
                                                                   Method.ED)}
    head = (f"{'method':<7}{'T [s]':>9}{'paper':>8}  {'max th/th_':>11}{'paper':>7}  "
            f"{'max thd/thd_':>13}{'paper':>7}  {'max tau/tau_':>13}{'paper':>7}  status")
    lines = ["Table I on qb-2dof (planned; peaks of |x|/bound on a dense resampling)", head]
    for name, p in plans.items():
        v = p.verification
        pt = PAPER_TABLE_I[name]
        if v is None:
            lines.append(f"{name:<7}{'-':>9}  status {p.status.value}")
            continue
        lines.append(f"{name:<7}{p.duration:>9.4f}{pt[0]:>8.2f}  {v.peak('motor_angle'):>11.3f}"
                     f"{pt[1]:>7.2f}  {v.peak('motor_velocity'):>13.3f}{pt[2]:>7.2f}  "
                     f"{v.peak('motor_torque'):>13.3f}{pt[3]:>7.2f}  {p.status.value}")
    lines.append("The paper's link masses are unknown; this uses the example-robot-data 2R "
                 "model (reference-robots.md).")
    return "\n".join(lines), plans


def cmd_reproduce(args: argparse.Namespace) -> int:
    text, plans = reproduce_table(args.grid)
    print(text)
    return max(EXIT[p.status] for p in plans.values())


def cmd_robots(args: argparse.Namespace) -> int:
    for name in BUILTIN_NAMES:
        r = load_robot(name)
        print(r.summary())
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="flextopp", description="Time-optimal motion of "
                                 "flexible-joint robots along a path.")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan one case (built-in robot or TOML case file)")
    p.add_argument("case", nargs="?", help="TOML case file")
    p.add_argument("--robot", default="qb-2dof", choices=BUILTIN_NAMES,
                   help="built-in robot with its default path and bounds")
    p.add_argument("--method", choices=["r", "ic", "ed"], help="planning method (default ed)")
    p.add_argument("--grid", type=int, help="grid intervals N (default 150)")
    p.add_argument("--rate", type=float, help="output sampling rate, Hz (default 1000)")
    p.add_argument("--out", help="write the sampled trajectory as CSV")
    p.add_argument("--npz", help="write the sampled trajectory as NPZ")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_plan)
    r = sub.add_parser("reproduce", help="the paper's Table I for R, IC and ED on qb-2dof")
    r.add_argument("--grid", type=int, default=150)
    r.set_defaults(func=cmd_reproduce)
    b = sub.add_parser("robots", help="list the built-in robots")
    b.set_defaults(func=cmd_robots)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except FlexToppError as exc:
        print(f"flextopp: error: {exc}", file=sys.stderr)
        return EXIT_INVALID


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
