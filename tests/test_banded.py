"""The banded interior-point solver (flextopp.solvers.banded) against IPOPT on the same NLP.

IPOPT (CasADi, exact Hessians, tol 1e-9) is the independent reference: a different
formulation of the same problem (piecewise-quartic node states with continuity equalities
and the lifted sigma = sqrt(b), against B-spline coefficients and sqrt(b) directly), a
different code and a different linear algebra.  Row violations are recomputed here from the
returned z with flextopp's signal evaluator, not taken from the solver.
"""

from dataclasses import replace

import numpy as np
import pytest
from threadpoolctl import threadpool_info

import flextopp as ft
from flextopp.core.constraints import Bound, CanonicalConstraint
from flextopp.core.quantities import Quantity, evaluate
from flextopp.errors import InvalidInputError
from flextopp.solvers.banded import BandedSolver
from flextopp.solvers.base import SolveOutcome
from flextopp.solvers.ipopt import solver_for
from flextopp.transcription import Grid, PiecewiseQuartic, continuity_matrix, transcribe
from flextopp.verify import normalised

REFERENCE = [("qb-2dof", "r"), ("qb-2dof", "ic"), ("qb-2dof", "ed"),
             ("qb-2dof-vertical", "ed"), ("panda-sea", "ed")]

#: T of banded vs IPOPT.  Both stop at a scaled KKT error of 1e-9, and the barrier leaves a
#: bias in T of the order of the final complementarity (~1e-9 per active row): measured
#: <= 4e-11 on the reference cases but qb-2dof ED, 5.8e-8 there (its solve ends in the
#: monotone mode at mu ~ 2e-10, docs/method.md §9).  1e-6 is the contract of issue 11; a
#: solver that stops early or at another point is off by >= 1e-5 (tol 1e-7 gives ~1e-6
#: already).
T_REL = 1e-6

#: largest normalised row violation of the returned plan at the evaluation points.  Both
#: solvers relax every row by 1e-8 * max(1, |bound|) (IPOPT's bound_relax_factor) and stop
#: with primal infeasibility <= 1e-9; rows are scaled to half-width 1, so the violation is
#: <= ~1e-8 (measured <= 9.8e-9, IPOPT's own solutions the same).  1e-7 leaves a factor 10.
VIOLATION = 1e-7


def _problem(name, method, N=150):
    c = ft.load_case(name)
    tr = transcribe(c.robot, c.path, c.bounds, method, options=ft.PlanOptions(grid=N))
    return tr, tr.constant_guess()


def _max_violation(grid, u, canon, z):
    st = PiecewiseQuartic(grid, z).states(u)
    assert np.all(st[0] > 0)
    return max(float(np.max(normalised(evaluate(c.form, *st), c.lower, c.upper) - 1.0))
               for c in canon)


@pytest.fixture(scope="module")
def solved():
    """Every reference case solved by IPOPT and by the banded solver (once per module)."""
    out = {}
    for name, method in REFERENCE:
        tr, z0 = _problem(name, method)
        ip = solver_for(tr.grid, tr.u, tr.canon).solve(tr.canon, z0)
        bd = BandedSolver(tr.grid, tr.u).solve(tr.canon, z0)
        out[name, method] = (tr, ip, bd)
    return out


@pytest.mark.parametrize("name,method", REFERENCE)
def test_matches_ipopt_on_reference_cases(solved, name, method):
    tr, ip, bd = solved[name, method]
    assert ip.outcome is SolveOutcome.OPTIMAL
    assert bd.outcome is SolveOutcome.OPTIMAL, bd.message
    assert abs(bd.objective - ip.objective) <= T_REL * ip.objective, \
        (bd.objective, ip.objective)
    assert _max_violation(tr.grid, tr.u, tr.canon, bd.z) <= VIOLATION
    # the reported objective is the 4-point Gauss T of the returned z (round-off only)
    ug, wg = tr.grid.gauss()
    b = PiecewiseQuartic(tr.grid, bd.z).states(ug)[0]
    assert float(np.sum(wg / np.sqrt(b))) == pytest.approx(bd.objective, rel=1e-12)


def test_solution_is_a_c3_piecewise_quartic(solved):
    # z is in IPOPT's layout and satisfies its continuity equalities: the node states are
    # ~1, ~1e2, ~1e5, ~1e8 (u-derivatives on h = 1/150), so 1e-9 of the largest is
    # round-off of the B-spline evaluation, while a wrong map is off by O(1)
    tr, _, bd = solved["qb-2dof", "ed"]
    assert bd.z.shape == (tr.grid.n_z,)
    res = continuity_matrix(tr.grid) @ bd.z
    assert float(np.max(np.abs(res))) <= 1e-9 * float(np.max(np.abs(bd.z)))


def test_fewer_iterations_than_a_limit_of_ipopts(solved):
    # the banded method follows IPOPT's algorithm; measured 20-38 iterations where IPOPT
    # takes 17-40.  Twice IPOPT's count catches a broken globalisation or mu rule.
    for _, ip, bd in solved.values():
        assert bd.iterations <= 2 * ip.iterations + 10


def test_infeasible_velocity_floor():
    # joint 1 of qb-2dof moves pi/2 along the straight path and its acceleration is bounded
    # by 50 rad/s^2; a link-velocity *lower* bound of 5 rad/s from s = 0.05 on needs
    # 5^2 / (2 * 50) = 0.25 rad of run-up, but only 0.05 * pi/2 = 0.079 rad are available:
    # no motion exists (IPOPT also reports Infeasible_Problem_Detected, after ~1000
    # iterations, too slow for this file).
    c = ft.load_case("qb-2dof")
    st = np.array([0, 0.04, 0.05, 0.95, 0.96, 1.0])
    lo = -6.0 * np.ones((6, 2))
    hi = 6.0 * np.ones((6, 2))
    lo[2:4, 0] = 5.0
    bounds = replace(c.bounds, link_velocity=Bound(lower=lo, upper=hi, s_table=st))
    tr = transcribe(c.robot, c.path, bounds, "ed", options=ft.PlanOptions(grid=150))
    sol = BandedSolver(tr.grid, tr.u).solve(tr.canon, tr.constant_guess())
    assert sol.outcome is SolveOutcome.INFEASIBLE, sol.message
    # the last point is finite and has b > 0, so the planner can name the worst bound
    assert np.all(np.isfinite(sol.z))
    assert np.all(PiecewiseQuartic(tr.grid, sol.z).states(tr.u)[0] > 0)


def test_iteration_and_time_limits():
    tr, z0 = _problem("qb-2dof", "ed", N=40)
    it = BandedSolver(tr.grid, tr.u, {"max_iter": 3}).solve(tr.canon, z0)
    assert it.outcome is SolveOutcome.ITERATION_LIMIT
    assert it.iterations <= 4 and np.all(np.isfinite(it.z))
    tl = BandedSolver(tr.grid, tr.u, {"max_wall_time": 0.0}).solve(tr.canon, z0)
    assert tl.outcome is SolveOutcome.TIME_LIMIT


def test_unknown_option_is_an_input_error():
    tr, _ = _problem("qb-2dof", "r", N=20)
    with pytest.raises(InvalidInputError):
        BandedSolver(tr.grid, tr.u, {"max_iterations": 3})


def test_equal_bounds(solved):
    # rows with lower == upper (which CanonicalConstraint.scaled() cannot scale): the link
    # velocity of joint 1 pinned at 4 points to 0.9 of its value at the IPOPT optimum.
    # Reference: IPOPT with the same rows as intervals of width 2e-7 (measured T 4e-8
    # apart, the width of the interval); the pinned values hold to the 1e-8 relative
    # relaxation of every row (measured 3e-8 rad/s on values of ~5 rad/s).
    tr, ip, _ = solved["qb-2dof", "ed"]
    lv = next(c for c in tr.canon if c.quantity is Quantity.LINK_VELOCITY)
    idx = [60, 120, 180, 240]
    val = evaluate(lv.form, *PiecewiseQuartic(tr.grid, ip.z).states(tr.u))
    target = 0.9 * val[idx, 0]
    lo = np.full(val.shape, -np.inf)
    hi = np.full(val.shape, np.inf)
    lo[idx, 0] = hi[idx, 0] = target
    canon = tr.canon + [CanonicalConstraint(lv.form, lo, hi)]
    z0 = tr.constant_guess()
    bd = BandedSolver(tr.grid, tr.u).solve(canon, z0)
    assert bd.outcome is SolveOutcome.OPTIMAL, bd.message
    got = evaluate(lv.form, *PiecewiseQuartic(tr.grid, bd.z).states(tr.u))[idx, 0]
    assert np.max(np.abs(got - target)) <= 1e-7 * np.max(np.abs(target))
    w = 1e-7
    narrow = tr.canon + [CanonicalConstraint(lv.form, np.where(np.isfinite(lo), lo - w, lo),
                                             np.where(np.isfinite(hi), hi + w, hi))]
    ref = solver_for(tr.grid, tr.u, narrow).solve(narrow, z0)
    assert ref.outcome is SolveOutcome.OPTIMAL
    assert abs(bd.objective - ref.objective) <= T_REL * ref.objective


def test_non_uniform_grid():
    # nodes clustered towards both ends (cosine spacing, h from 6.9e-4 to 2.6e-2 at
    # N = 60): the B-spline maps of the banded solver are built on the actual knots
    c = ft.load_case("qb-2dof")
    tr = transcribe(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=60))
    g = Grid(0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, 61)))
    tr = replace(tr, grid=g).resample(None)
    z0 = tr.constant_guess()
    ip = solver_for(tr.grid, tr.u, tr.canon).solve(tr.canon, z0)
    bd = BandedSolver(tr.grid, tr.u).solve(tr.canon, z0)
    assert ip.outcome is SolveOutcome.OPTIMAL and bd.outcome is SolveOutcome.OPTIMAL
    assert abs(bd.objective - ip.objective) <= T_REL * ip.objective
    assert _max_violation(tr.grid, tr.u, tr.canon, bd.z) <= VIOLATION


def test_blas_threads_restored():
    # the solve pins BLAS to one thread (threadpoolctl) and leaves the caller's setting
    before = {(i["filepath"], i["num_threads"]) for i in threadpool_info()}
    tr, z0 = _problem("qb-2dof", "r", N=20)
    BandedSolver(tr.grid, tr.u).solve(tr.canon, z0)
    assert {(i["filepath"], i["num_threads"]) for i in threadpool_info()} == before


def test_planner_uses_banded_and_falls_back_to_ipopt(monkeypatch):
    c = ft.load_case("qb-2dof")
    # one NLP for both solvers (no refinement); the dense peak of that coarse grid between
    # its points is 1.0043 of the motor-torque bound, so the contract is widened to 1 %
    opts = ft.PlanOptions(grid=20, refinements=0, accuracy=False, dense_tolerance=0.01)
    p = ft.plan(c.robot, c.path, c.bounds, "ed", options=opts)
    assert p.status is ft.Status.OPTIMAL and p.solver == "banded"
    assert p.summary_dict()["solver"] == "banded" and "banded iterations" in p.summary()
    ref = ft.plan(c.robot, c.path, c.bounds, "ed", options=replace(opts, solver="local"))
    assert ref.solver == "ipopt" and "IPOPT iterations" in ref.summary()
    assert abs(p.objective - ref.objective) <= T_REL * ref.objective
    # a banded solve that gives up (here: its iteration limit) hands over to IPOPT
    from flextopp.solvers import banded
    monkeypatch.setitem(banded.DEFAULT_OPTIONS, "max_iter", 2)
    fb = ft.plan(c.robot, c.path, c.bounds, "ed", options=opts)
    assert fb.status is ft.Status.OPTIMAL and fb.solver == "ipopt"
    assert "banded solver's iteration_limit" in fb.message
    assert abs(fb.objective - ref.objective) <= T_REL * ref.objective


def _bench_case(index):
    """Case ``index`` of bench/bench_robustness.py's seeded sequence: (case, method, grid,
    path, bounds); the generator draws every earlier case first, as the benchmark does."""
    import importlib
    import sys
    from pathlib import Path
    bench = str(Path(__file__).resolve().parent.parent / "bench")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    mod = importlib.import_module("bench_robustness")
    rng = np.random.default_rng(mod.SEED)
    cases = {name: ft.load_case(name) for name in mod.METHODS}
    for _ in range(index + 1):
        name, method, grid, path, bounds, _ = mod.random_case(rng, cases)
    return cases[name], method, grid, path, bounds


def _static_torque_over(c, path, bounds, sf: np.ndarray) -> np.ndarray:
    """The points of ``sf`` where J1's static motor torque, the gravity torque G(q(s)) from
    Pinocchio directly, is outside its bound."""
    import pinocchio as pin
    data = c.robot.model.createData()
    zero = np.zeros(c.robot.n)
    g1 = np.array([pin.rnea(c.robot.model, data, q, zero, zero)[0] for q in path(sf)])
    lo, hi = bounds.motor_torque.lower[0], bounds.motor_torque.upper[0]
    return sf[(g1 < lo) | (g1 > hi)]


def test_phase_1_stationary_at_a_violation_is_infeasible_without_ipopt():
    # benchmark case 229 (qb-2dof-vertical ED, N = 50): no constant b meets the bounds (the
    # static motor torque of J1 exceeds its bound on s in [0.25, 0.92]); phase 1 used to end
    # in a failed line search next to its optimum, and IPOPT then took 424 iterations to
    # say "infeasible".  Now phase 1's stationary point at a violation of 0.16 is the
    # verdict.  IPOPT, an independent solver, confirms the problem is infeasible.
    c, method, grid, path, bounds = _bench_case(229)
    p = ft.plan(c.robot, path, bounds, method, options=ft.PlanOptions(grid=grid))
    assert p.status is ft.Status.INFEASIBLE and p.solver == "banded", p.message
    assert "stationary point" in p.message
    # the bound that cannot hold, named where it fails: J1's motor torque, inside the range
    # of s where its static value alone exceeds the bound.  That range from Pinocchio
    # directly: at rest the motor torque is the gravity torque G(q(s)) (s in [0.244,
    # 0.925]; the plan named [0.252, 0.5]); one grid interval of slack at each end,
    # the rows being sampled on the grid
    inf = p.infeasibility
    assert inf is not None and inf.quantity == "motor_torque"
    assert inf.joint == c.robot.joint_names[0]
    over = _static_torque_over(c, path, bounds, np.linspace(0, 1, 2001))
    h = 1.0 / grid
    assert inf.s_end is not None and over.min() - h <= inf.s < inf.s_end <= over.max() + h
    # measured 97 iterations; 300 is a third of what the old path (phase 1 failure, then
    # IPOPT) took
    assert p.iterations < 300
    ip = ft.plan(c.robot, path, bounds, method,
                 options=ft.PlanOptions(grid=grid, solver="ipopt"))
    assert ip.status is ft.Status.INFEASIBLE


def test_infeasible_replan_names_its_range_in_s_of_the_path_given():
    # the case above from rest at s = 0.1: the remainder [0.1, 1] is planned in its own
    # coordinate, and the failing range, the point of the worst value in it and the message
    # are reported in s of the path given (the message gave the worst point in the part's
    # coordinate).  Where the static motor torque exceeds its bound, from Pinocchio as above;
    # one grid interval of the part (0.9 / N in s) of slack at each end
    c, method, grid, path, bounds = _bench_case(229)
    p = ft.plan(c.robot, path, bounds, method, options=ft.PlanOptions(grid=grid),
                start=ft.PathState(s=0.1))
    assert p.status is ft.Status.INFEASIBLE and p.span == (0.1, 1.0)
    inf = p.infeasibility
    assert inf is not None and inf.quantity == "motor_torque" and inf.s_end is not None
    assert inf.s_worst is not None
    over = _static_torque_over(c, path, bounds, np.linspace(0.1, 1, 1801))
    h = 0.9 / grid
    assert inf.joint == c.robot.joint_names[0]
    assert over.min() - h <= inf.s <= inf.s_worst <= inf.s_end <= over.max() + h
    # the same problem posed on the part itself (its own coordinate sigma, s = 0.1 + 0.9
    # sigma): the same solve, so the same points, mapped (to round-off)
    sub = ft.plan(c.robot, ft.SubPath(path, 0.1), bounds, method,
                  options=ft.PlanOptions(grid=grid)).infeasibility
    assert sub is not None and sub.s_end is not None and sub.s_worst is not None
    for full, part in ((inf.s, sub.s), (inf.s_end, sub.s_end), (inf.s_worst, sub.s_worst)):
        assert full == pytest.approx(0.1 + 0.9 * part, abs=1e-12)
    assert f"for s in [{inf.s:.4g}, {inf.s_end:.4g}]" in str(inf)
    assert f"worst at s = {inf.s_worst:.4g}" in str(inf)
    d = p.summary_dict()["infeasibility"]
    assert (d["s"], d["s_end"], d["s_worst"]) == (inf.s, inf.s_end, inf.s_worst)


def test_bound_continuation_where_phase_1_fails():
    # benchmark case 204 (qb-2dof-vertical ED): no constant b is feasible (the static motor
    # angle of J2 exceeds its bound by up to 3 % on s in [0.12, 0.15]).  Phase 2 from the
    # constant start sits at the edge of what the method resolves: depending on round-off
    # (the factorisation's summation order) it converges in ~450 iterations or fails and
    # phase 1 fails after it, and the bound continuation (every bound widened by t, t
    # shrunk to 0) takes over.  Both routes are checked: the solve, and the continuation
    # forced on the same NLP.  IPOPT alone ran into the 60 s time limit on this NLP, so the
    # check is that IPOPT started at the banded point (options that keep a start) stays at
    # the same T: a KKT point of IPOPT's own NLP
    from flextopp.solvers import _banded_kernels, banded_nlp
    c, method, _, path, bounds = _bench_case(204)
    tr = transcribe(c.robot, path, bounds, method, options=ft.PlanOptions(grid=150))
    assert tr.kappa() == 0.0                       # no constant start is feasible
    solver = BandedSolver(tr.grid, tr.u)
    bd = solver.solve(tr.canon, tr.constant_guess())
    assert bd.outcome is SolveOutcome.OPTIMAL, bd.message
    main = banded_nlp.MainNLP(solver._st, banded_nlp.Rows(solver._st, tr.canon))
    solver._iters, solver._deadline = 0, float("inf")
    with _banded_kernels.blas_single_thread():
        outcome, cc, msg = solver._continuation(main, "forced by the test")
    assert outcome is SolveOutcome.OPTIMAL and "bound continuation" in msg, msg
    keep = dict(mu_init=1e-9, mu_strategy="monotone", bound_push=1e-12, bound_frac=1e-12,
                slack_bound_push=1e-12, slack_bound_frac=1e-12)
    for z in (bd.z, solver.z_of(cc)):
        assert _max_violation(tr.grid, tr.u, tr.canon, z) <= VIOLATION
        ug, wg = tr.grid.gauss()
        mine = float(np.sum(wg / np.sqrt(PiecewiseQuartic(tr.grid, z).states(ug)[0])))
        again = solver_for(tr.grid, tr.u, tr.canon, ipopt_options=keep).solve(tr.canon, z)
        assert again.outcome is SolveOutcome.OPTIMAL
        assert abs(again.objective - mine) <= T_REL * mine


def test_warm_start_of_a_refined_nlp():
    # the planner's refinement adds rows at new evaluation points and re-solves; the banded
    # solver starts that re-solve from its own final iterate (multipliers, slacks) where the
    # rows match.  Reference: IPOPT on the refined NLP from the previous z (T_REL, VIOLATION
    # as above).  qb-2dof R at N = 150: the dense check of the first solution finds 8 peaks
    # above the tolerance (the planner's first refinement of this case)
    from flextopp.transcription.quartic import PiecewiseQuartic as PQ
    from flextopp.verify import PEAK_TOLERANCE, resample_dense
    tr, z0 = _problem("qb-2dof", "r")
    first = BandedSolver(tr.grid, tr.u).solve(tr.canon, z0)
    assert first.outcome is SolveOutcome.OPTIMAL and first.warm is not None
    dense = resample_dense(PQ(tr.grid, first.z), tr.robot, tr.path, tr.bounds,
                           tuple(c.quantity for c in tr.constraints))
    ud, worst = dense.u, dense.worst
    bad = worst > 1.0 + PEAK_TOLERANCE / 2
    assert bad.any()
    ref_tr = tr.resample(ud[bad])
    warm = BandedSolver(ref_tr.grid, ref_tr.u).solve(ref_tr.canon, first.z,
                                                     warm=first.warm)
    assert warm.outcome is SolveOutcome.OPTIMAL and "warm start" in warm.message
    ip = solver_for(ref_tr.grid, ref_tr.u, ref_tr.canon).solve(ref_tr.canon, first.z)
    assert ip.outcome is SolveOutcome.OPTIMAL
    assert abs(warm.objective - ip.objective) <= T_REL * ip.objective
    assert _max_violation(ref_tr.grid, ref_tr.u, ref_tr.canon, warm.z) <= VIOLATION
    # measured 22 iterations warm against 24 cold; a warm start that made it worse than
    # a cold start would be a regression of the method (not a timing)
    cold = BandedSolver(ref_tr.grid, ref_tr.u).solve(ref_tr.canon, first.z)
    assert warm.iterations <= cold.iterations
    # a warm start of another grid does not match and is ignored (a cold solve)
    other, z_other = _problem("qb-2dof", "r", N=100)
    sol = BandedSolver(other.grid, other.u).solve(other.canon, z_other,
                                                  warm=first.warm)
    assert sol.outcome is SolveOutcome.OPTIMAL and "warm start" not in sol.message


@pytest.mark.parametrize("name, method, N", [("qb-2dof", "r", 150), ("qb-2dof", "ic", 150),
                                             ("qb-2dof", "ed", 150),
                                             ("qb-2dof-vertical", "ed", 60),
                                             ("panda-sea", "ed", 40),
                                             ("qbmove-2dof", "ed", 40)])
def test_compiled_iteration_is_the_python_loop_to_the_last_bit(monkeypatch, name, method, N):
    # the main NLP runs its iterations as one compiled call (ipm._compiled_loop,
    # _banded_kernels.main_iteration), with the rows of nonlinear springs whose laws have
    # closed forms (qbmove-2dof's sinh pairs); the Python loop of ipm (kept for phase 1 and
    # the springs without closed forms) is the reference implementation of the same steps.  A whole default plan (first solve, the refinement's warm re-solve, the
    # accuracy estimate's coarse grid) must be the same to the last bit: iterations, T,
    # every coefficient of b(u), the estimate.  Strict IEEE arithmetic in both (no
    # fast-math flags, see _banded_kernels._FAST) is what makes exact equality the check
    from flextopp.solvers import ipm
    from flextopp.solvers.banded_nlp import MainNLP
    c = ft.load_case(name)
    opts = ft.PlanOptions(grid=N)
    calls = []
    loop = ipm._compiled_loop

    def counted(*a, **k):
        calls.append(1)
        return loop(*a, **k)

    monkeypatch.setattr(ipm, "_compiled_loop", counted)
    compiled = ft.plan(c.robot, c.path, c.bounds, method, options=opts)
    assert calls, "the compiled loop did not run"
    monkeypatch.setattr(MainNLP, "compiled_rows", lambda self: None)
    n = len(calls)
    python = ft.plan(c.robot, c.path, c.bounds, method, options=opts)
    assert len(calls) == n                         # the Python loop alone this time
    assert compiled.status is python.status is ft.Status.OPTIMAL
    assert compiled.iterations == python.iterations
    assert compiled.duration == python.duration
    assert compiled.duration_error == python.duration_error
    assert compiled.b is not None and python.b is not None
    np.testing.assert_array_equal(compiled.b.z, python.b.z)


def test_compiled_iteration_reports_its_limits_and_verbose_lines(capsys):
    # the budget stays in Python: an iteration limit ends the compiled loop as it ends the
    # Python one (the point that began the last iteration), and verbose prints a line per
    # iteration with the step taken
    tr, z0 = _problem("qb-2dof", "ed")
    lim = BandedSolver(tr.grid, tr.u, {"max_iter": 5}).solve(tr.canon, z0)
    assert lim.outcome is SolveOutcome.ITERATION_LIMIT and lim.iterations == 6
    full = BandedSolver(tr.grid, tr.u, {"verbose": True}).solve(tr.canon, z0)
    out = capsys.readouterr().out.splitlines()
    assert full.outcome is SolveOutcome.OPTIMAL
    steps = [ln for ln in out if ln.lstrip().startswith("alpha=")]
    heads = [ln for ln in out if "mu=" in ln and " f=" in ln]
    # one head line per iteration, a step line for each but the last (the optimal exit)
    assert len(heads) == full.iterations and len(steps) == full.iterations - 1


@pytest.mark.parametrize("name", ["qb-2dof", "qbmove-2dof", "panda-sea"])
def test_the_constant_start_is_the_largest_constant_b_that_holds_every_bound(get_case, name):
    # independent of the search's own arithmetic: every row (linear and spring, each form's
    # own evaluation) at b = kappa, a = 0 within its bounds, and some row outside them at
    # kappa (1 + 1e-9): the search bisects to 1e-12 and tests a row that failed before
    # first (qbmove-2dof: a spring row, the motor velocity, sets kappa)
    from flextopp.core.elastic import evaluate_any
    c = get_case(name)
    tr = transcribe(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=60))
    k = tr.kappa()
    assert 0.0 < k < 1e6

    def holds(k: float) -> bool:
        rows = tr.bound_rows
        n = rows[0].lower.shape[0]
        b, zero = np.full(n, k), np.zeros(n)
        vals = evaluate_any([r.form for r in rows], b, zero, zero, zero)
        # rounding of the two evaluations: 1e-12 of each bound's magnitude (the search's
        # own tests are exact, the forms' evaluation another order of operations)
        return all(np.all(v >= r.lower - 1e-12 * np.abs(r.lower))
                   and np.all(v <= r.upper + 1e-12 * np.abs(r.upper))
                   for v, r in zip(vals, rows))

    assert holds(k) and not holds(k * (1 + 1e-9))


@pytest.mark.parametrize("name", ["qb-2dof", "qbmove-2dof"])
def test_a_row_that_is_not_a_number_is_never_satisfied_by_the_constant_start(get_case, name):
    # a value that is not a number (e.g. a Newton inverse that did not converge) fails its
    # bounds whatever k, so no constant start exists: kappa 0, not the search's upper end
    from flextopp.transcription.problem import _constant_guess
    c = get_case(name)
    tr = transcribe(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=20))
    rows = tr.bound_rows
    for i in (0, len(rows) - 1):            # a linear row, then (qbmove-2dof) a spring row
        bad = [replace(r, lower=r.lower.copy()) for r in rows]
        bad[i].lower[3, 0] = np.nan
        assert _constant_guess(bad, tr.u) == 0.0
