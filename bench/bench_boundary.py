"""Boundary states in motion side by side with the peers (alternating, medians, BLAS pinned
to one thread): R with link velocity and acceleration bounds from a start speed to an end
speed against toppra's boundary velocities (sd_start, sd_end) at equal N, and a
jerk-limited straight move from a moving state against Ruckig.  Writes
docs/bench/boundary.md.

    python bench/bench_boundary.py [REPEAT]      (default 5)
"""

from __future__ import annotations

import sys

import numpy as np
from threadpoolctl import threadpool_limits

import flextopp as ft
from bench_planners import alternate, toppra_kinematic
from common import write_section


def main(repeat: int = 5) -> None:
    lines = ["# Boundary states in motion against the peers", "",
             f"`python bench/bench_boundary.py {repeat}`: each pair runs alternately, "
             f"{repeat} times after a warm-up, in one process with BLAS pinned to one thread; "
             "figures are medians. flextopp's times are whole `plan()` calls (checks, solve, "
             "refinement, dense verification; no accuracy estimate).", "",
             "## R (link velocity and acceleration) from s_dot0 to s_dot1, against toppra", "",
             "| case | N | s_dot0, s_dot1 [1/s] | flextopp T [s] | toppra T [s] | T difference | "
             "flextopp [s] | toppra [s] | flextopp / toppra |",
             "|---|---|---|---|---|---|---|---|---|"]
    with threadpool_limits(1):
        for name in ("qb-2dof-vertical", "panda-sea"):
            c = ft.load_case(name)
            kin = ft.Bounds(link_velocity=c.bounds.link_velocity,
                            link_acceleration=c.bounds.link_acceleration)
            for sd0, sd1 in ((1.0, 0.8), (2.0, 0.0)):
                for N in (150, 1000):
                    o = ft.PlanOptions(grid=N, accuracy=False)
                    st, en = ft.PathState(sd0), ft.PathState(sd1)

                    def f() -> ft.Plan:
                        return ft.plan(c.robot, c.path, kin, "r", options=o, start=st, end=en)

                    res = alternate({"f": f, "t": lambda: toppra_kinematic(c.path, kin, N, sd0,
                                                                           sd1)}, repeat)
                    p = f()
                    T_t = toppra_kinematic(c.path, kin, N, sd0, sd1)
                    lines.append(f"| {name} | {N} | {sd0:g}, {sd1:g} | {p.duration:.6f} | "
                                 f"{T_t:.6f} | {(p.duration - T_t) / T_t:+.2e} | "
                                 f"{res['f']:.4f} | {res['t']:.4f} | {res['f'] / res['t']:.1f} |")

        from ruckig import InputParameter, Result, Ruckig, Trajectory
        lines += ["", "## Jerk-limited straight move from a moving state, against Ruckig", "",
                  "qb-2dof joint 1 from -pi/4 to pi/4 (joint 2 held), velocity 6, "
                  "acceleration 50, jerk 400; flextopp `method=\"bounds\"`, N = 150.", "",
                  "| v0 [rad/s], a0 [rad/s^2] | flextopp T [s] | Ruckig T [s] | T difference | "
                  "flextopp [s] | Ruckig [s] | flextopp / Ruckig |",
                  "|---|---|---|---|---|---|---|"]
        c = ft.load_case("qb-2dof")
        D = np.pi / 2
        path = ft.StraightPath(np.array([-np.pi / 4, 0.1]), np.array([np.pi / 4, 0.1]))
        jb = ft.Bounds(link_velocity=ft.Bound.symmetric(6.0),
                       link_acceleration=ft.Bound.symmetric(50.0),
                       link_jerk=ft.Bound.symmetric(400.0))
        for v0, a0 in ((2.0, 10.0), (4.0, 20.0)):
            inp = InputParameter(1)
            inp.current_position, inp.target_position = [-np.pi / 4], [np.pi / 4]
            inp.current_velocity, inp.current_acceleration = [v0], [a0]
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = [6.0], [50.0], [400.0]

            def ruck() -> float:
                traj = Trajectory(1)
                assert Ruckig(1).calculate(inp, traj) == Result.Working
                return float(traj.duration)

            o = ft.PlanOptions(accuracy=False)
            st = ft.PathState(v0 / D, a0 / D)

            def fj() -> ft.Plan:
                return ft.plan(c.robot, path, jb, "bounds", options=o, start=st)

            res = alternate({"f": fj, "r": ruck}, repeat)
            pj, Tr = fj(), ruck()
            lines.append(f"| {v0:g}, {a0:g} | {pj.duration:.6f} | {Tr:.6f} | "
                         f"{(pj.duration - Tr) / Tr:+.2e} | {res['f']:.4f} | {res['r']:.6f} | "
                         f"{res['f'] / res['r']:.0f} |")
    write_section("boundary", lines)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
