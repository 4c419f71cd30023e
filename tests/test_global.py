"""Global optimality: the convex relaxation's bound and SCIP's branch-and-bound.

Independent references: for R the transcribed problem is convex, so its relaxation (an LP
with tangent cuts, HiGHS) is exact and must reproduce the IPOPT optimum; for ED the bound
must lie below every feasible plan, and SCIP's certified optimum must equal the best of
many local starts.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

import flextopp as ft
from flextopp.core.constraints import Bound
from flextopp.errors import InvalidInputError
from flextopp.solvers.scip import IPOPT_OPTIONS, solve_global
from flextopp.solvers.lifted import lift
from flextopp.transcription.quartic import quartic_basis
from flextopp.transcription import transcribe
from flextopp.solvers.relaxation import linear_boxes, lower_bound
from flextopp.solvers.base import SolveOutcome
from flextopp.solvers.ipopt import solver_for
from flextopp.transcription.quartic import Grid, continuity_matrix

#: IPOPT's tol is 1e-9 and HiGHS's feasibility tolerance 1e-7 (relative, rows scaled to
#: bound half-width 1); Kelley's tangent loop stops when the LP value and the true
#: objective of its iterate agree to 1e-7: 1e-6 relative covers the three
CONVEX_EXACT = 1e-6
#: a lower bound may exceed a feasible T only by the LP's tolerances (see above)
BOUND_SLACK = 1e-6


def test_quartic_basis_spans_the_continuous_quartics():
    # every column of the B-spline basis satisfies the C^3 continuity equalities, and the
    # basis has the dimension of their null space (N + 4)
    g = Grid.uniform(11)
    Z = quartic_basis(g).toarray()
    A = continuity_matrix(g).toarray()
    assert np.abs(A @ Z).max() < 1e-9 * np.abs(Z).max()
    null_dim = g.n_z - np.linalg.matrix_rank(A)
    assert Z.shape[1] == null_dim == g.N + 4
    assert np.linalg.matrix_rank(Z) == g.N + 4


def test_relaxation_is_exact_for_the_convex_rigid_problem(qb):
    # R is convex in (b, a1): no products, so the relaxation's bound equals the optimum of
    # the problem it relaxes.  The relaxation is of the transcription before refinement
    # (flextopp.certify.certify), so the plan is kept on it: no refinement, and a contract of 1 %
    # for the peaks between its points (measured 1.0024 at N = 30)
    p = ft.plan(qb.robot, qb.path, qb.bounds, "r",
                options=ft.PlanOptions(grid=30, bound=True, refinements=0,
                                       dense_tolerance=0.01))
    assert p.ok and p.certificate is not None
    assert abs(p.lower_bound - p.objective) <= CONVEX_EXACT * p.objective
    assert p.gap <= CONVEX_EXACT


@pytest.mark.parametrize("method", ["ed", "ic"])
def test_relaxation_bound_lies_below_the_plan(qb, method):
    p = ft.plan(qb.robot, qb.path, qb.bounds, method,
                options=ft.PlanOptions(grid=16, bound=True))
    assert p.ok
    lb = p.lower_bound
    assert np.isfinite(lb) and lb <= p.objective * (1 + BOUND_SLACK)
    # the relaxation keeps the link velocity and acceleration rows exactly (they are
    # linear), so its bound is at least the optimum of those two alone: R with its torque
    # row inactive (1e6 N m).  The two are transcribed on different re-timed paths (end
    # contact order 2 vs 4); 1e-3 covers their discretisation errors at N = 16
    va = dataclasses.replace(qb.bounds, motor_torque=Bound.symmetric([1e6, 1e6]))
    r = ft.plan(qb.robot, qb.path, va, "r", options=ft.PlanOptions(grid=16))
    assert r.ok and lb >= r.objective * (1 - 1e-3)
    js = p.summary_dict()
    assert js["lower_bound"] == lb and js["gap"] == p.gap and "certificate" in js


def _best_local(tr, starts: int, seed: int = 0) -> float:
    solver = solver_for(tr.grid, tr.u, tr.canon)
    rng = np.random.default_rng(seed)
    kappa = tr.kappa()
    best = np.inf
    for k in range(starts):
        if k == 0:
            z = tr.constant_guess()
        else:
            amp = rng.uniform(0.2, 3.0)
            modes = rng.normal(size=4)
            shape = 1 + 0.5 * sum(a * np.sin((i + 1) * np.pi * tr.grid.u)
                                  for i, a in enumerate(modes))
            z = np.zeros(tr.grid.n_z)
            z[: tr.grid.N + 1] = amp * kappa * np.maximum(shape, 0.1)
        sol = solver.solve(tr.canon, z)
        if sol.outcome is SolveOutcome.OPTIMAL:
            best = min(best, sol.objective)
    return best


@pytest.mark.slow      # ~35 s of SCIP branch-and-bound: run by .ci/run, not by make test
def test_branch_and_bound_escapes_a_poorer_local_minimum(qb_vertical):
    # qb-2dof-vertical ED at N = 10 has two local minima: IPOPT from the default start
    # ends at T = 0.77756, from some random starts at 0.77694 (0.08 % lower).  From the
    # poorer one as incumbent, SCIP must reach the better within its time limit, and its
    # bound must stay below it
    c = qb_vertical
    tr = transcribe(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=10))
    best = _best_local(tr, starts=12)
    sol = solver_for(tr.grid, tr.u, tr.canon).solve(tr.canon, tr.constant_guess())
    assert sol.objective > best * (1 + 5e-4)                # the case is what it claims
    prog = lift(tr.grid, tr.u, tr.canon)
    boxes = linear_boxes(prog, sol.objective * (1 + 1e-6), prog.coefficients(sol.z))
    assert boxes.contains(prog.states(prog.coefficients(sol.z)))
    root = lower_bound(prog, boxes)[0]
    seen = {}

    def record(m):
        path = m.getParam("nlpi/ipopt/optfile")
        with open(path) as fh:
            seen[path] = fh.read()

    # SCIP stops once its incumbent is within 1e-6 of the best local T (``limits/primal``;
    # 7 s here, measured); the time limit leaves room for a slower, loaded machine
    g = solve_global(prog, boxes, sol.z, time_limit=120, gap=1e-4,
                     scip_params={"limits/primal": best * (1 + 1e-6)}, on_model=record)
    assert g.start_accepted and g.z is not None
    # SCIP's own IPOPT gets the options that keep MUMPS off METIS (the heap-corruption
    # abort at N = 150); the file is removed after the solve
    (path, text), = seen.items()
    assert text == IPOPT_OPTIONS and not os.path.exists(path)
    # SCIP's incumbent is feasible to its tolerances (1e-6 on rows scaled to 1): the same
    # point as the best local one to 1e-6
    assert abs(g.objective - best) <= 1e-6 * best
    # both bounds are valid; neither dominates the other (SCIP's dual bound when it stops at
    # ``limits/primal`` can be below the root bound of flextopp's relaxation: the plan
    # reports the larger of the two)
    assert root <= best * (1 + BOUND_SLACK)
    assert g.lower_bound <= best * (1 + BOUND_SLACK)


def test_global_options_are_validated():
    with pytest.raises(InvalidInputError) as e:
        ft.PlanOptions(solver="branch").validated()
    assert e.value.field == "solver"
    with pytest.raises(InvalidInputError) as e:
        ft.PlanOptions(gap=1.5).validated()
    assert e.value.field == "gap"
    with pytest.raises(InvalidInputError) as e:
        ft.PlanOptions(time_limit=0).validated()
    assert e.value.field == "time_limit"


@pytest.mark.slow      # ~40 s: SCIP in a child process, then the local polish
def test_plan_global_returns_the_better_minimum_verified(qb_vertical):
    # end to end on the two-minimum case: plan(solver="global") starts from the local solver's
    # poorer minimum and runs SCIP in a child process for 40 s.  Whether SCIP's search meets
    # the better point in that time depends on its node order (seen in 7 s and not in 40 s on
    # models that differ by round-off in the boxes); when it does, the local solver polishes
    # it and the plan is the better minimum, verified.  Either way the plan is no worse
    # than the local one and its bound lies below it
    c = qb_vertical
    opts = ft.PlanOptions(grid=10, refinements=0, solver="global", time_limit=40)
    p = ft.plan(c.robot, c.path, c.bounds, "ed", options=opts)
    local = ft.plan(c.robot, c.path, c.bounds, "ed",
                    options=ft.PlanOptions(grid=10, refinements=0, solver="ipopt"))
    assert p.status in (ft.Status.TIME_LIMIT, ft.Status.OPTIMAL), p.message
    assert p.b is not None and p.verification is not None
    assert p.objective <= local.objective * (1 + 1e-9)
    assert p.lower_bound <= p.objective * (1 + BOUND_SLACK)
    if "improved by branch-and-bound" in p.message:
        # the 0.08 % better minimum (see the test above), to the solvers' tolerance
        assert p.objective < local.objective * (1 - 5e-4)


@pytest.mark.slow      # ~10 s: a script, SCIP in its child process for a few seconds
def test_global_mode_runs_from_a_script_without_main_guard(tmp_path):
    # the SCIP child is a fresh interpreter on flextopp's own module: a user script without
    # ``if __name__ == "__main__"`` must not be re-imported by it (multiprocessing's spawn
    # did, and hung)
    import subprocess
    import sys
    script = tmp_path / "user.py"
    script.write_text("import flextopp as ft\n"
                      "c = ft.load_case('qb-2dof')\n"
                      "p = ft.plan(c.robot, c.path, c.bounds, 'r', options=ft.PlanOptions("
                      "grid=8, refinements=0, solver='global', time_limit=5))\n"
                      "print('STATUS', p.status.value, p.certificate.solver)\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "STATUS" in r.stdout and "global" in r.stdout
    assert r.stdout.count("STATUS") == 1            # the script ran once, not in the child


def test_boxes_given_a_box_on_b_hold_the_optimum_and_are_tighter(qb):
    # the OBBT boxes of a node of a branching on b: given a box on b that contains the
    # local optimum's b, they must still contain every state of that optimum (the optimum
    # satisfies every row they are computed from), and they are no wider than without it
    tr = transcribe(qb.robot, qb.path, qb.bounds, "ed", options=ft.PlanOptions(grid=8))
    sol = solver_for(tr.grid, tr.u, tr.canon).solve(tr.canon, tr.constant_guess())
    assert sol.outcome is SolveOutcome.OPTIMAL
    prog = lift(tr.grid, tr.u, tr.canon)
    c = prog.coefficients(sol.z)
    st = prog.states(c)
    cut = sol.objective * (1 + 1e-6)
    free = linear_boxes(prog, cut, c)
    node = linear_boxes(prog, cut, c, b_box=(st[0] / 1.1, st[0] * 1.1))
    # containment to the LP's feasibility tolerance (Boxes.contains: 1e-7 relative)
    assert node.contains(st)
    # no wider: a node's LPs are the free ones with more rows; the margin (1e-9 relative
    # and absolute) is HiGHS's round-off on box ends of order 1-100 (measured: every node
    # box narrower, the median width 0.04-0.065 of the free one for b and a1..a3)
    assert np.all(node.hi - node.lo <= (free.hi - free.lo) * (1 + 1e-9) + 1e-9)
    # tighter: measured 0.065 for a1; a node that ignored b's box would give 1
    assert np.median((node.hi[1] - node.lo[1]) / (free.hi[1] - free.lo[1])) < 0.9


#: 30 randomized cases of tests/test_randomized.py's kind with a non-convex method (IC, ED
#: or exactly the bounds given: 11 panda-sea ED, 7 qb-2dof-vertical ED, 5 qb-2dof-vertical
#: IC, 3 qb-2dof ED, 3 qb-2dof IC, 1 qb-2dof bounds): the first 30 seeds from 300 on whose
#: case the checks admit at N = 12 and whose local plan is optimal there (R is convex: its
#: bound equals its optimum, test_relaxation_is_exact_for_the_convex_rigid_problem)
BOUND_SEEDS = [300, 301, 312, 321, 334, 343, 345, 360, 379, 381, 382, 390, 405, 408, 415,
               419, 427, 432, 433, 435, 447, 459, 463, 480, 481, 489, 491, 499, 501, 508]


def _bound_below_best(p: ft.Plan) -> None:
    assert p.status is ft.Status.OPTIMAL, p.message
    lb = p.lower_bound
    assert np.isfinite(lb) and 0 < lb <= p.objective * (1 + BOUND_SLACK), (lb, p.objective)


@pytest.mark.slow      # ~1 min: 30 relaxation bounds (OBBT boxes, HiGHS) at N = 12
@pytest.mark.parametrize("seed", BOUND_SEEDS)
def test_bound_is_valid_on_random_cases(get_case, seed):
    # every certificate is a lower bound: below the best T known for the same transcribed
    # problem (the local plan's, an upper bound on its global optimum)
    from test_randomized import _random_case
    c, method, _, path, bounds = _random_case(get_case, seed)
    assert method != "r"
    _bound_below_best(ft.plan(c.robot, path, bounds, method,
                              options=ft.PlanOptions(grid=12, bound=True)))


@pytest.mark.slow      # ~30 s: the reference cases' bounds at N = 12
@pytest.mark.parametrize("name,method", [("qb-2dof", "ed"), ("qb-2dof", "ic"),
                                         ("qb-2dof-vertical", "ed"), ("panda-sea", "ed")])
def test_bound_is_valid_on_the_reference_cases(get_case, name, method):
    c = get_case(name)
    _bound_below_best(ft.plan(c.robot, c.path, c.bounds, method,
                              options=ft.PlanOptions(grid=12, bound=True)))


def test_a_failed_relaxation_never_reports_a_bound_above_the_plan(qb, monkeypatch):
    # an LP that HiGHS declares infeasible although the local optimum lies in it (seen once
    # on a randomized panda-sea case at N = 12, with rows later made accurate) is a
    # numerical failure: the certificate falls back to the rows linear in the states, and
    # says so, instead of reporting T >= inf.  The failure is injected here: the first
    # relaxation solve returns an infinite value
    import flextopp.solvers.relaxation as rel
    real = rel.lower_bound
    calls = []

    def failing(prog, boxes):
        calls.append(1)
        return (np.inf, None) if len(calls) == 1 else real(prog, boxes)

    monkeypatch.setattr(rel, "lower_bound", failing)
    p = ft.plan(qb.robot, qb.path, qb.bounds, "ed", options=ft.PlanOptions(grid=8, bound=True))
    assert p.ok and len(calls) == 2
    assert p.certificate is not None and p.certificate.status == "relaxation LP failed"
    # valid, and not the trivial 0: the link velocity rows alone bound T from below
    assert 0 < p.lower_bound <= p.objective * (1 + BOUND_SLACK)
