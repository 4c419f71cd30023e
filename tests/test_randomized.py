"""Seeded randomized checks of invariants on random smooth paths (small grids)."""

import numpy as np
import pytest

import flextopp as ft
from flextopp.verify import normalised
from oracles import time_domain_signals
from tolerances import PEAK, PEAK_TIME_DOMAIN

SEEDS = [11, 12, 13]


def random_path(case, rng):
    n = case.robot.n
    u = np.linspace(0, 1, 9)
    q0, q1 = case.path(np.array([0.0, 1.0]))
    wp = (q0[None] + u[:, None] * (q1 - q0)[None]
          + 0.15 * rng.normal(size=(9, n)) * np.sin(np.pi * u)[:, None])
    return ft.SplinePath(wp)


@pytest.mark.parametrize("seed", SEEDS)
def test_random_paths_plan_within_bounds(get_case, seed):
    rng = np.random.default_rng(seed)
    c = get_case("qb-2dof-vertical")
    path = random_path(c, rng)
    for method in ("r", "ed"):
        p = ft.plan(c.robot, path, c.bounds, method, options=ft.PlanOptions(grid=60))
        assert p.status is ft.Status.OPTIMAL, (method, p.message)
        td = time_domain_signals(p)            # independent of flextopp's signal formulas
        for q in p.verification.constrained:
            lo, hi = p.bounds.get(q).at(td["s"])
            assert float(normalised(td[q], lo, hi).max()) <= PEAK + PEAK_TIME_DOMAIN, q


@pytest.mark.parametrize("seed", SEEDS)
def test_kinematic_time_scaling(get_case, seed):
    """IC is purely kinematic: scaling the velocity, acceleration, jerk and snap bounds by
    l, l^2, l^3, l^4 scales T by exactly 1/l (the scaled b(u) is feasible and optimal on
    the same grid), up to IPOPT's convergence tolerance: measured <= 4e-10 relative; 1e-8
    leaves margin while a transcription that is not scale-consistent is off by >= 1e-4."""
    rng = np.random.default_rng(seed)
    c = get_case("qb-2dof")
    path = random_path(c, rng)
    lam = float(rng.uniform(1.5, 3.0))
    b = c.bounds
    scaled = ft.Bounds(link_velocity=ft.Bound.symmetric(b.link_velocity.upper * lam),
                       link_acceleration=ft.Bound.symmetric(b.link_acceleration.upper * lam**2),
                       link_jerk=ft.Bound.symmetric(b.link_jerk.upper * lam**3),
                       link_snap=ft.Bound.symmetric(b.link_snap.upper * lam**4))
    opts = ft.PlanOptions(grid=60, refinements=0)
    T1 = ft.plan(c.robot, path, b, "ic", options=opts).duration
    T2 = ft.plan(c.robot, path, scaled, "ic", options=opts).duration
    assert T2 * lam == pytest.approx(T1, rel=1e-8)


def _random_bounds(case, rng):
    kw = {}
    for key in ("link_velocity", "link_acceleration", "link_jerk", "link_snap", "motor_angle",
                "motor_velocity", "motor_torque", "elastic_deflection"):
        b = getattr(case.bounds, key)
        if b is not None:
            f = float(np.exp(rng.uniform(np.log(0.3), np.log(3.0))))
            mid, half = 0.5 * (b.lower + b.upper), 0.5 * (b.upper - b.lower)
            kw[key] = ft.Bound(mid - f * half, mid + f * half)
    return ft.Bounds(**kw)


_ROBOTS = {"qb-2dof": ("r", "ic", "ed", "bounds"), "qb-2dof-vertical": ("r", "ic", "ed"),
           "panda-sea": ("r", "ed")}


def _random_case(get_case, seed):
    """The seeded case of the randomized benchmark's kind: robot, method, grid, path, bounds."""
    rng = np.random.default_rng(seed)
    name = str(rng.choice(list(_ROBOTS)))
    c = get_case(name)
    method = str(rng.choice(_ROBOTS[name]))
    grid = int(rng.choice([50, 100]))
    u = np.linspace(0, 1, 9)
    q0, q1 = c.path(np.array([0.0, 1.0]))
    amp = 0.1 if name == "panda-sea" else 0.3
    wp = (q0[None] + u[:, None] * (q1 - q0)[None]
          + amp * rng.normal(size=(9, c.robot.n)) * np.sin(np.pi * u)[:, None])
    return c, method, grid, ft.SplinePath(wp), _random_bounds(c, rng)


@pytest.mark.parametrize("seed", range(100, 124))
def test_random_cases_end_optimal_infeasible_or_rejected(get_case, seed):
    # 24 seeded cases of the randomized benchmark's kind (random path, every bound's
    # half-width scaled by a factor in [0.3, 3], random robot, method and grid): every one
    # is rejected as invalid input before solving, or infeasible with the bound, joint and s
    # named, or optimal with its peaks confirmed by a time-domain recomputation that uses
    # none of flextopp's signal formulas (tolerance as in the test above)
    c, method, grid, path, bounds = _random_case(get_case, seed)
    try:
        p = ft.plan(c.robot, path, bounds, method, options=ft.PlanOptions(grid=grid))
    except ft.InvalidInputError as exc:
        assert exc.field and str(exc)                    # a typed error, field named
        return
    assert p.status in (ft.Status.OPTIMAL, ft.Status.INFEASIBLE), (p.status, p.message)
    if p.status is ft.Status.INFEASIBLE:
        inf = p.infeasibility
        assert inf is not None and inf.joint in c.robot.joint_names and 0 <= inf.s <= 1
        return
    td = time_domain_signals(p)
    for q in p.verification.constrained:
        lo, hi = p.bounds.get(q).at(td["s"])
        assert float(normalised(td[q], lo, hi).max()) <= PEAK + PEAK_TIME_DOMAIN, q


#: IPOPT options that keep a start: no push into the interior, monotone mu from 1e-9 (a
#: point that is a local minimum stays put, in a few iterations)
_KEEP_START = dict(mu_init=1e-9, mu_strategy="monotone", bound_push=1e-12, bound_frac=1e-12,
                   slack_bound_push=1e-12, slack_bound_frac=1e-12)


@pytest.mark.parametrize("seed", range(100, 124))
def test_banded_matches_ipopt_on_random_cases(get_case, seed):
    # the randomized cases above, first NLP of plan(), solved by the banded solver and by
    # IPOPT (another formulation, code and linear algebra) from the same constant start in
    # the same scaled state.  Both stop at a KKT error of 1e-9: at one local minimum T
    # agrees to 1e-6 (issue 11's contract; measured <= 1e-9 on the reference cases).
    # Random paths can have several local minima within 1e-3 of each other (seed 110:
    # 0.41963 and 0.42036); where the two solvers end in different ones, each end point
    # must be a local minimum of the same NLP to IPOPT's own test: IPOPT started there
    # without moving into the interior stays within 1e-6 in T (measured 2.3e-8; and IPOPT's
    # own point, when it stopped at its acceptable level, is polished the same way first)
    from flextopp.solvers.banded import BandedSolver
    from flextopp.solvers.base import SolveOutcome
    from flextopp.solvers.ipopt import solver_for
    from flextopp.transcription import transcribe
    from flextopp.transcription.problem import scaled_constraints
    c, method, grid, path, bounds = _random_case(get_case, seed)
    try:
        tr = transcribe(c.robot, path, bounds, method, options=ft.PlanOptions(grid=grid))
    except ft.InvalidInputError:
        pytest.skip("rejected as invalid input before solving (the test above checks it)")
    if tr.kappa() <= 0:
        pytest.skip("no constant start: infeasible before solving (the test above)")
    k = tr.time_scale()
    canon = scaled_constraints(tr.canon, k)
    z0 = tr.constant_guess() / k
    bd = BandedSolver(tr.grid, tr.u).solve(canon, z0)
    ip = solver_for(tr.grid, tr.u, canon).solve(canon, z0)
    if ip.outcome is not SolveOutcome.OPTIMAL:
        pytest.skip(f"IPOPT ends {ip.outcome.value}: no reference")
    assert bd.outcome is SolveOutcome.OPTIMAL, bd.message
    if abs(bd.objective - ip.objective) <= 1e-6 * ip.objective:
        return
    keep = solver_for(tr.grid, tr.u, canon, ipopt_options=_KEEP_START)
    # IPOPT may stop at its acceptable level (tol 1e-7): its own point polished first
    ref = keep.solve(canon, ip.z)
    assert ref.outcome is SolveOutcome.OPTIMAL
    if abs(bd.objective - ref.objective) <= 1e-6 * ref.objective:
        return
    again = keep.solve(canon, bd.z)
    assert again.outcome is SolveOutcome.OPTIMAL
    assert abs(again.objective - bd.objective) <= 1e-6 * bd.objective, \
        (bd.objective, ref.objective, again.objective)
