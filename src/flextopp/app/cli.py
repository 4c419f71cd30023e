"""The ``flextopp`` command line: ``plan``, ``simulate``, ``reproduce``, ``robots``, ``batch``.

Exit codes: 0 planned (status optimal), 1 internal error, 2 invalid input, 3 infeasible,
4 solver failure or limit, 5 planned but a dense peak exceeds a bound, 130 interrupted;
``batch``: 0 every case optimal, 6 the batch ran but some cases are not (docs/batch.md).
Output files are checked before solving and written atomically, for optimal plans only
unless --write-failed.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time

#: when this command began (before the planner's imports, ~0.9 s): a time limit is the
#: whole command's.  :func:`main` called with arguments (a process that runs commands in
#: it, a test suite, long after this import) starts the clock at the call
_STARTED = time.perf_counter()

from contextlib import contextmanager  # noqa: E402 - after the clock starts
from dataclasses import replace
from typing import Any, Iterator, Sequence

from ..cases import BUILTIN_NAMES, load_case
from ..core.constraints import Bounds, Method
from ..errors import FlexToppError, InvalidInputError, SolverError
from ..io.waypoints import read_waypoints
from ..parametrize import waypoint_path
from ..path.states import PathState
from ..planner import plan
from ..progress import logger
from ..result import Plan, Status
from .case import CaseFile, Output
from .outputs import check_outputs, targets, with_out, write_outputs
from .reproduce import progress, reproduce_simulated, reproduce_table
from ..simulation import SimulationOptions, simulate

EXIT = {Status.OPTIMAL: 0, Status.INFEASIBLE: 3, Status.ITERATION_LIMIT: 4,
        Status.TIME_LIMIT: 4, Status.SOLVER_FAILURE: 4, Status.BOUND_EXCEEDED: 5}
EXIT_INVALID = 2
EXIT_SOLVER = 4
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130
EXIT_OK = 0                 #: also when the reader of stdout closed it early (a broken pipe)
#: s of a command's time limit kept for what follows the plan (summary, output files), and
#: the least a plan gets however long the start took
AFTER_PLAN, MIN_PLAN_SECONDS = 0.2, 0.5


# ---------------------------------------------------------------------- commands

def _resolve(args: argparse.Namespace) -> CaseFile:
    """Robot, path, bounds, method, options and outputs from a case file or --robot; the
    command line's options override the file's."""
    if getattr(args, "case", None):
        from .casefile import load_case_file     # (the schema: pydantic, for files only)
        c = load_case_file(args.case)
    else:
        c = CaseFile.from_builtin(args.robot)
    method = Method.parse(args.method) if getattr(args, "method", None) else c.method
    opts: dict[str, Any] = {key: getattr(args, key) for key in ("grid", "solver", "time_limit",
                                                                 "gap", "dense_tolerance",
                                                                 "preset", "preset_rate")
                            if getattr(args, key, None) is not None}
    if getattr(args, "preset_bounds", None) is not None:
        opts["preset_bounds"] = tuple(args.preset_bounds)
    if getattr(args, "bound", False):
        opts["bound"] = True
    options = replace(c.options, **opts).validated()
    if options.solver == "global":
        options = replace(options, progress=True)
    rate = getattr(args, "rate", None)
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise InvalidInputError("--rate", "sampling rate must be a positive number of Hz",
                                value=rate)
    out = {key: getattr(args, key, None) for key in ("rate", "npz", "yaml", "goal", "plot",
                                                     "motor_suffix", "plot_x")}
    if getattr(args, "ros1", False):
        out["ros1"] = True
    output = replace(c.output, **{k: v for k, v in out.items() if v is not None})
    if getattr(args, "out", None) is not None:
        output = with_out(output, args.out)
    check_outputs(output)
    states: dict[str, PathState | None] = {"start": c.start, "end": c.end}
    for which in ("start", "end"):
        speed = getattr(args, f"{which}_speed", None)
        if speed is not None:
            old = states[which] or PathState()
            try:
                states[which] = replace(old, s_dot=speed).validated(which)
            except InvalidInputError as exc:
                raise InvalidInputError(f"--{which}-speed", exc.message,
                                        value=speed) from None
    return replace(c, method=method, options=options, output=output, start=states["start"],
                   end=states["end"])


def _plan_from(c: CaseFile) -> tuple[Plan, float]:
    progress(f"planning {c.method.name} on {c.robot.name}, N = {c.options.grid} ...")
    t0 = time.perf_counter()
    # the time limit counts from the start of the command (its imports, the robot's load),
    # less what follows the plan; a plan gets at least MIN_PLAN_SECONDS of it
    left = c.options.time_limit - (t0 - _STARTED) - AFTER_PLAN
    opts = replace(c.options, time_limit=max(left, min(c.options.time_limit,
                                                       MIN_PLAN_SECONDS)))
    p = plan(c.robot, c.path, c.bounds, c.method, extra=c.extra, options=opts,
             start=c.start, end=c.end, constraints=c.constraints)
    wall = time.perf_counter() - t0
    progress(f"done in {wall:.2f} s: {p.status.value}"
             + ("" if p.b is None else f", T = {p.duration:.4f} s"))
    return p, wall


def cmd_plan(args: argparse.Namespace) -> int:
    return _plan_and_write(args, _resolve(args))


def cmd_retime(args: argparse.Namespace) -> int:
    """A joint trajectory's waypoints (YAML, bag, CSV) re-timed on the case's robot with its
    bounds: the path through them replaces the case's (read and checked before solving)."""
    args.case = args.case_file
    c = _resolve(args)
    names, waypoints = read_waypoints(args.trajectory, topic=args.topic)
    return _plan_and_write(args, replace(c, path=waypoint_path(c.robot, names, waypoints)))


def _plan_and_write(args: argparse.Namespace, c: CaseFile) -> int:
    p, wall = _plan_from(c)
    written: list[str] = []
    if p.b is not None and (p.status is Status.OPTIMAL or args.write_failed):
        written = write_outputs(p, c.output)
    elif targets(c.output):
        progress(f"no file written: the plan is {p.status.value} (--write-failed writes it "
                  f"anyway)")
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
                             torque_limit=args.torque_limit,
                             replan_rate=getattr(args, "replan", None),
                             replan_margin=getattr(args, "replan_margin", 0.0) / 100.0,
                             replan_handover=getattr(args, "handover", "bumpless"),
                             replan_latency=getattr(args, "replan_latency", 0.0) / 1000.0)


def cmd_simulate(args: argparse.Namespace) -> int:
    c = _resolve(args)
    if args.plot:
        check_outputs(Output(plot=args.plot))
    sim = _sim_options(args).validated()          # bad simulation options before planning
    if c.end is not None and not c.end.is_rest:
        raise InvalidInputError("end", "the simulation runs a plan to rest; a plan that ends "
                                "in motion hands over to another one", value=c.end.derivatives())
    p, _ = _plan_from(c)
    print(p.summary())
    if p.b is None:
        return EXIT[p.status]
    progress("simulating execution on the elastic robot ...")
    r = simulate(p, sim)
    print(r.summary())
    if args.plot:
        from ..io.plots import plot_executed
        plot_executed(p, r.signals, r.t, args.plot, executed_joints=r.motor_joints)
        print(f"  wrote plot: {args.plot}")
    if r.exceeded and p.status is Status.OPTIMAL:
        # the plan holds its bounds, the execution on the mismatched robot does not
        worst = max(r.exceeded, key=lambda k: r.exceeded[k])
        progress(f"the executed {worst} peaks at {r.exceeded[worst]:.4f} of its bound")
        return EXIT[Status.BOUND_EXCEEDED]
    return EXIT[p.status]


def cmd_reproduce(args: argparse.Namespace) -> int:
    if args.plot:
        check_outputs(Output(plot=args.plot))
    sim = _sim_options(args).validated() if args.simulate else None
    text, plans = reproduce_table(args.grid)
    print(text)
    if sim is not None:
        print()
        print(reproduce_simulated(plans, sim))
    if args.plot:
        from ..io.plots import plot_comparison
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
    g.add_argument("--replan", type=float, default=None, metavar="HZ",
                   help="re-plan the rest of the motion from the measured state HZ times a "
                   "second (flextopp.replan; default: open loop)")
    g.add_argument("--replan-margin", type=float, default=0.0, metavar="PERCENT",
                   help="each re-plan keeps PERCENT of the motor torque and velocity bounds "
                   "free for the PD loop (default 0)")
    g.add_argument("--replan-latency", type=float, default=0.0, metavar="MS",
                   help="each re-plan takes over MS milliseconds after its measurement, "
                   "planned from the state predicted that far (default 0: at once)")
    g.add_argument("--handover", choices=("bumpless", "at_once"), default="bumpless",
                   help="how a re-plan's references take over: offset to start where the "
                   "references in force are (bumpless, default) or with a step (at_once)")


def _grid_arg(text: str) -> int | str:
    """``--grid``: a number of intervals or ``auto``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of intervals or 'auto', got "
                                         f"{text!r}") from None


def _add_case_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("case", nargs="?", help="TOML case file (`flextopp examples --copy .` "
                   "gives the examples)")
    p.add_argument("--robot", default="qb-2dof", choices=BUILTIN_NAMES,
                   help="built-in robot with its default path and bounds (default qb-2dof)")
    p.add_argument("--method", choices=["r", "ic", "ed", "bounds"], help="planning method "
                   "(default ed; bounds: exactly the bounds given)")
    p.add_argument("--grid", type=_grid_arg, help="grid intervals N (default 150), or "
                   "auto: doubled from 50 until the accuracy estimate is below 0.1 %%")
    p.add_argument("--dense-tolerance", dest="dense_tolerance", type=float, metavar="X",
                   help="an optimal plan's dense peaks are within 1 + X of every bound "
                   "(default 0.001; 1e-5 to 0.05)")


def _add_output_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", help="write the sampled trajectory; the format is the "
                   "extension's: .csv, .npz, .json (summary), .yaml (ROS 2 JointTrajectory), "
                   ".mcap or .db3 (a rosbag2 folder of that name without the extension)")
    p.add_argument("--npz", help="write the sampled trajectory as NPZ")
    p.add_argument("--yaml", help="write the motor references as a ROS 2 JointTrajectory YAML")
    p.add_argument("--goal", help="write a control_msgs/action/FollowJointTrajectory goal "
                   "(YAML) of the motor references, for ros2 action send_goal")
    p.add_argument("--motor-suffix", dest="motor_suffix", metavar="SUFFIX",
                   help="ROS messages name each motor <joint>SUFFIX (default _motor; a "
                   "pair's motors SUFFIX1, SUFFIX2)")
    p.add_argument("--ros1", action="store_true", help="the JointTrajectory YAML in ROS 1's "
                   "fields (secs/nsecs, a header seq)")
    p.add_argument("--plot", help="write the paper's Fig. 3 for this plan (PNG)")
    p.add_argument("--plot-x", dest="plot_x", choices=("s", "t"), help="the figure's "
                   "horizontal axis: path coordinate s (default) or time t")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--write-failed", action="store_true", help="write the output files "
                   "also for a plan that is not optimal (by default only optimal plans are "
                   "written)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="flextopp", description="Time-optimal motion of flexible-joint robots along a "
        "path.", epilog="Exit codes: 0 planned; 2 invalid input; 3 infeasible; 4 solver "
        "failure or limit; 5 planned but a dense peak exceeds a bound; 6 (batch) some cases "
        "not optimal; 130 interrupted.")
    ap.add_argument("--debug", action="store_true", help="show the Python traceback of an "
                    "internal error")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan one case (built-in robot or TOML case file)")
    _add_case_args(p)
    p.add_argument("--rate", type=float, help="output sampling rate, Hz (default 1000)")
    p.add_argument("--start-speed", dest="start_speed", type=float, metavar="S_DOT",
                   help="path speed ds/dt at the start, 1/s (default: the case file's "
                   "[start], else rest)")
    p.add_argument("--end-speed", dest="end_speed", type=float, metavar="S_DOT",
                   help="path speed ds/dt at the end, 1/s (default: [end], else rest)")
    _add_output_args(p)
    v = p.add_argument_group("variable-stiffness actuators (antagonistic pairs)")
    v.add_argument("--preset", choices=["fixed", "planned"], help="fixed: the robot's "
                   "presets (default); planned: each joint's preset p(s) chosen with the "
                   "motion to minimise T (every joint a sinh pair, e.g. qbmove-2dof)")
    v.add_argument("--preset-bounds", dest="preset_bounds", type=float, nargs=2,
                   metavar=("LO", "HI"), help="rad, the range of a planned preset "
                   "(default: 0 to the deflection bound)")
    v.add_argument("--preset-rate", dest="preset_rate", type=float, metavar="RAD_S",
                   help="rad/s, the bound on |dp/dt| of a planned preset (default: none)")
    g = p.add_argument_group("solver and global optimality (SCIP)")
    g.add_argument("--solver", choices=["banded", "ipopt", "local", "global"],
                   metavar="{banded,ipopt,global}", help="banded: flextopp's banded "
                   "interior-point solver, IPOPT if it gives up (default); ipopt: IPOPT alone "
                   "('local' is an alias); global: IPOPT, then SCIP's spatial "
                   "branch-and-bound from that incumbent")
    g.add_argument("--bound", action="store_true", help="also certify a lower bound on T "
                   "by the convex relaxation (no branching) and report the gap")
    g.add_argument("--time-limit", dest="time_limit", type=float, metavar="S",
                   help="time limit of every solver, s (default 60)")
    g.add_argument("--gap", type=float, help="relative gap at which SCIP stops "
                   "(default 0.001)")
    p.set_defaults(func=cmd_plan)
    rt = sub.add_parser("retime", help="time-parametrize an existing joint trajectory "
                        "(its waypoints from a JointTrajectory YAML, a rosbag2 or a CSV)")
    rt.add_argument("trajectory", help="JointTrajectory .yaml (or a FollowJointTrajectory "
                    "goal), a rosbag2 (.mcap, .db3 or its folder) or a .csv whose header names "
                    "the joints")
    rt.add_argument("--topic", help="the bag's JointTrajectory topic (default: its only one)")
    rt.add_argument("--case", dest="case_file", help="TOML case file for the robot, bounds "
                    "and options (its path is replaced by the waypoints')")
    rt.add_argument("--robot", default="qb-2dof", choices=BUILTIN_NAMES,
                    help="built-in robot with its default bounds (default qb-2dof)")
    rt.add_argument("--method", choices=["r", "ic", "ed", "bounds"],
                    help="planning method (default ed)")
    rt.add_argument("--grid", type=_grid_arg, help="grid intervals N (default 150) or auto")
    rt.add_argument("--dense-tolerance", dest="dense_tolerance", type=float, metavar="X",
                    help="dense contract 1 + X (default 0.001)")
    rt.add_argument("--rate", type=float, help="output sampling rate, Hz (default 1000)")
    _add_output_args(rt)
    rt.set_defaults(func=cmd_retime)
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
    from .examples import cmd_examples
    ex = sub.add_parser("examples", help="list the example case files and scripts shipped "
                        "with flextopp, or copy them (--copy DIR)")
    ex.add_argument("--copy", metavar="DIR", help="copy the case files and scripts into DIR "
                    "(created if missing; nothing is copied if one exists there already)")
    ex.set_defaults(func=cmd_examples)
    _add_batch_parser(sub)
    return ap


def cmd_batch(args: argparse.Namespace) -> int:
    from .batch_cli import main_batch
    return main_batch(args)


def _add_batch_parser(sub: Any) -> None:
    bt = sub.add_parser("batch", help="plan many cases (case files, sweeps) on a Dask "
                        "cluster, local or remote, into a Parquet table (docs/batch.md)",
                        epilog="Exit codes: 0 every case optimal; 2 invalid input (nothing "
                        "ran); 6 the batch ran, some cases are not optimal (see the status "
                        "column); 130 interrupted (the finished rows are written; the same "
                        "command resumes).")
    bt.add_argument("cases", nargs="*", metavar="CASES", help="TOML case files; a [sweep] "
                    "table in one expands it into many cases")
    bt.add_argument("--sweep", metavar="SWEEP.toml", help="a [sweep] table applied to every "
                    "CASES, or, without CASES, a sweep file with its own base case")
    bt.add_argument("--out", default="results.parquet", help="the results table (default "
                    "results.parquet); its rows of this batch are kept and not run again")
    bt.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. "
                    "tcp://host:8786 (default: a local cluster)")
    bt.add_argument("--workers", type=int, metavar="N", help="local cluster of N worker "
                    "processes; 0: in this process, without Dask (default: in this process "
                    "for at most 16 cases to run, else one worker per CPU)")
    bt.add_argument("--trajectories", metavar="DIR", help="write each planned case's "
                    "trajectory as DIR/<id>.npz (a folder the workers can reach)")
    bt.add_argument("--time-limit", dest="time_limit", type=float, metavar="S",
                    help="per-case wall-time limit; a case past it is a time_limit row")
    bt.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    bt.add_argument("--flush-seconds", dest="flush_seconds", type=float, metavar="S",
                    help="rewrite the output every S seconds while the batch runs (default "
                    "2; what a crash can lose)")
    bt.add_argument("--plot", metavar="FIG.png", help="T and the peak motor torque and "
                    "velocity against the swept stiffness scale (or the first numeric "
                    "swept key), one line per method")
    bt.set_defaults(func=cmd_batch)


class _NotProgress(logging.Filter):
    """Drops the log records that copy a progress line (the line itself is on stderr)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not getattr(record, "flextopp_progress", False)


@contextmanager
def _log_to_stderr() -> Iterator[None]:
    """The ``flextopp`` logger's INFO records on stderr, as "[flextopp] ..." lines, for the
    duration of one command."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("[flextopp] %(message)s"))
    handler.addFilter(_NotProgress())
    previous = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(previous)


def main(argv: Sequence[str] | None = None) -> int:
    global _STARTED
    if argv is not None:
        # (the command line of this process, argv None, counts from the import above)
        _STARTED = time.perf_counter()
    args = build_parser().parse_args(argv)
    with _log_to_stderr():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args))
    except SolverError as exc:
        print(f"flextopp: solver failure: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    except FlexToppError as exc:
        print(f"flextopp: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except KeyboardInterrupt:
        print("flextopp: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader of stdout went away (`flextopp robots | head`): stop quietly, as
        # POSIX tools do; stdout is pointed at /dev/null so the exit flush cannot fail
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except MemoryError:
        if args.debug:
            raise
        print("flextopp: out of memory; use a smaller --grid", file=sys.stderr)
        return EXIT_INTERNAL
    except Exception as exc:  # noqa: BLE001 - the last resort: one line, never a traceback
        if args.debug:
            raise
        print(f"flextopp: internal error: {type(exc).__name__}: {exc} (rerun with --debug "
              f"for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
