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
