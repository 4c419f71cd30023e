"""The exact presolve of the canonical rows (flextopp.transcription.presolve): a bound of the
elastic-torque family implied by another at every point is dropped.

Independent references: the rows built without the presolve (each bound's own canonical
form, as the transcription builds it), solved by IPOPT (another formulation and code), and
the dropped bound evaluated at the presolved optimum from its own row (built without the
presolve).
"""

import dataclasses

import numpy as np
import pytest

import flextopp as ft
from flextopp.core.constraints import Bound
from flextopp.core.elastic import evaluate_any
from flextopp.core.quantities import Quantity, evaluate
from flextopp.solvers.ipopt import solver_for
from flextopp.transcription import transcribe
from flextopp.transcription.presolve import drop_implied
from flextopp.transcription.quartic import PiecewiseQuartic

#: T of the same NLP with and without the implied rows: both stop at a KKT error of 1e-9,
#: the rows dropped only change the barrier's bias (~1e-9 per row; measured with IPOPT at
#: N = 40: 5.3e-10 on qb-2dof ED, 2.4e-11 on panda-sea ED); a dropped row that was not
#: implied moves T by far more than 1e-6
SAME_T = 1e-6


def _rows(tr):
    """The bound rows of ``tr`` as each bound's own canonical form (no presolve)."""
    from flextopp.core.dynamics import project_dynamics
    pd = project_dynamics(tr.robot, tr.path, tr.u)
    return [c.canonical(pd, tr.robot, tr.s) for c in tr.constraints]


def _free(c):
    return ~np.isfinite(c.lower).any(axis=0) & ~np.isfinite(c.upper).any(axis=0)


@pytest.mark.parametrize("name,dropped", [("qb-2dof", Quantity.ELASTIC_DEFLECTION),
                                          ("panda-sea", Quantity.MOTOR_ANGLE),
                                          ("qbmove-2dof", Quantity.MOTOR_ANGLE)])
def test_the_implied_family_is_dropped_and_the_optimum_unchanged(get_case, name, dropped):
    # qb-2dof: the deflection bound (+-pi) is implied by the motor angle bound (+-1.75 rad
    # with |q| <= 0.79); panda-sea: every motor angle bound by the deflection bound (0.05 rad);
    # qbmove-2dof: each motor's angle (+-1.75 rad, theta_i = q + x +- p) by its spring's
    # deflection (+-0.8 rad: the pair's x = theta_eq - q within +-(0.8 - p))
    c = get_case(name)
    tr = transcribe(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=40))
    by_q = {r.quantity: r for r in tr.canon}
    assert _free(by_q[dropped]).all()
    kept = (Quantity.MOTOR_ANGLE if dropped is Quantity.ELASTIC_DEFLECTION
            else Quantity.ELASTIC_DEFLECTION)
    assert not _free(by_q[kept]).any()
    full = _rows(tr)
    assert [r.quantity for r in full] == [r.quantity for r in tr.canon]
    z0 = tr.constant_guess()
    a = solver_for(tr.grid, tr.u, tr.canon).solve(tr.canon, z0)
    b = solver_for(tr.grid, tr.u, full).solve(full, z0)
    assert a.outcome is b.outcome is ft.solvers.base.SolveOutcome.OPTIMAL
    assert a.objective == pytest.approx(b.objective, rel=SAME_T)
    # the dropped bound holds at the presolved optimum, evaluated from the bound's own row;
    # 1e-7 of its half-width: the kept row holds to IPOPT's bound relaxation (1e-8 of the
    # bound) and theta = q - delta carries it over, times K delta / theta's scale <= 10
    x = PiecewiseQuartic(tr.grid, a.z).states(tr.u)
    r = next(f for f in full if f.quantity is dropped)
    v = evaluate_any([r.form], *x)[0]
    half = 0.5 * (r.upper - r.lower)
    assert np.all(v >= r.lower - 1e-7 * half) and np.all(v <= r.upper + 1e-7 * half)


def test_neither_is_dropped_where_neither_contains_the_other(get_case):
    # deflection 0.3 rad and a motor angle range that comes within 0.1 rad of the path's
    # extreme (|q| <= 0.79): the deflection interval is narrower at most points, the angle
    # interval near the ends of the motion; neither contains the other at every point
    c = get_case("qb-2dof")
    b = dataclasses.replace(c.bounds, elastic_deflection=Bound.symmetric([0.3, 0.3]),
                            motor_angle=Bound.symmetric([0.89, 0.89]))
    tr = transcribe(c.robot, c.path, b, "ed", options=ft.PlanOptions(grid=40))
    for r in tr.canon:
        if r.quantity in (Quantity.MOTOR_ANGLE, Quantity.ELASTIC_DEFLECTION):
            assert not _free(r).any(), r.quantity
    p = ft.plan(c.robot, c.path, b, "ed", options=ft.PlanOptions(grid=40))
    assert p.ok


def test_equal_intervals_keep_the_first_and_elastic_torque_joins_the_family(get_case):
    c = get_case("qb-2dof")
    K = c.robot.stiffness
    # elastic torque bound = K times the deflection bound: the same interval of tau_e
    b = dataclasses.replace(c.bounds, elastic_torque=Bound.symmetric(0.3 * K),
                            elastic_deflection=Bound.symmetric([0.3, 0.3]),
                            motor_angle=Bound.symmetric([10.0, 10.0]))
    tr = transcribe(c.robot, c.path, b, "bounds", options=ft.PlanOptions(grid=20))
    free = {r.quantity: _free(r) for r in tr.canon}
    assert free[Quantity.MOTOR_ANGLE].all()               # implied by either
    kept = [q for q in (Quantity.ELASTIC_TORQUE, Quantity.ELASTIC_DEFLECTION)
            if not free[q].any()]
    assert len(kept) == 1                                  # one of the equal two
    first = [r.quantity for r in tr.canon if r.quantity in
             (Quantity.ELASTIC_TORQUE, Quantity.ELASTIC_DEFLECTION)][0]
    assert kept == [first]
    # drop_implied itself never touches other quantities or boundary rows
    rows = _rows(tr)
    out = drop_implied(rows, np.zeros((tr.u.size, 2)), c.robot.springs)
    for r0, r1 in zip(rows, out):
        if r0.quantity not in (Quantity.ELASTIC_TORQUE, Quantity.ELASTIC_DEFLECTION,
                               Quantity.MOTOR_ANGLE):
            assert r1 is r0


def test_an_infeasible_kept_bound_is_named(get_case):
    # a deflection bound too tight to hold the arm still (panda-sea under gravity): the
    # presolve drops the motor angle rows and the infeasibility names the deflection bound
    c = get_case("panda-sea")
    b = dataclasses.replace(c.bounds,
                            elastic_deflection=Bound.symmetric(np.full(c.robot.n, 1e-4)))
    p = ft.plan(c.robot, c.path, b, "ed", options=ft.PlanOptions(grid=30))
    assert p.status is ft.Status.INFEASIBLE
    assert p.infeasibility is not None
    assert p.infeasibility.quantity == "elastic_deflection", p.message


def test_a_pairs_motor_angle_is_kept_where_the_deflection_does_not_imply_it(get_case):
    # qbmove-2dof with a motor angle range of 1.2 rad: motor 1 of joint 1 reaches
    # q + p + (0.8 - p) = 0.79 + 0.8 > 1.2 within its deflection bound at the path's end
    # (q = 0.79), so the angle bound is not implied there; joint 2 likewise (p = 0.54)
    c = get_case("qbmove-2dof")
    b = dataclasses.replace(c.bounds, motor_angle=Bound.symmetric([1.2, 1.2]))
    tr = transcribe(c.robot, c.path, b, "ed", options=ft.PlanOptions(grid=40))
    by_q = {r.quantity: r for r in tr.canon}
    assert not _free(by_q[Quantity.MOTOR_ANGLE]).any()
    assert not _free(by_q[Quantity.ELASTIC_DEFLECTION]).any()
    # and with the deflection's own range wide (+-3 rad), the deflection is the one implied
    b = dataclasses.replace(c.bounds, elastic_deflection=Bound.symmetric([3.0, 3.0]))
    tr = transcribe(c.robot, c.path, b, "ed", options=ft.PlanOptions(grid=40))
    by_q = {r.quantity: r for r in tr.canon}
    assert _free(by_q[Quantity.ELASTIC_DEFLECTION]).all()
    assert not _free(by_q[Quantity.MOTOR_ANGLE]).any()


def test_a_pairs_dropped_bound_holds_wherever_the_kept_one_does(get_case):
    # soundness, independent of the intervals' algebra: qbmove-2dof with asymmetric bounds
    # (a sign error in q, the presets' offsets or the deflection's map would show), the
    # rows without the presolve evaluated at random point states (the elastic torque over
    # its whole range): wherever every motor's deflection row holds, so does every motor's
    # angle row (the one the presolve dropped); 1e-12: the two rows' round-off
    c = get_case("qbmove-2dof")
    b = dataclasses.replace(c.bounds, motor_angle=ft.Bound([-1.0, -0.95], [1.55, 1.7]),
                            elastic_deflection=ft.Bound([-0.8, -0.75], [0.7, 0.8]))
    # a path not symmetric about 0 (q from -0.2 to 0.7 rad): joint 1's angles (p = 0.60)
    # are implied (its pair's x within [-0.10, 0.20], the angles' x within
    # [-1.0 - q + p, 1.55 - q - p] for both motors); with q's sign wrong they would not be
    # (-1.0 + q + p > -0.10 at q = 0.7); joint 2's (p = 0.54) are not: -0.95 - q + p is
    # above -0.26 at q = -0.2
    path = ft.StraightPath(np.array([-0.2, -0.2]), np.array([0.7, 0.7]))
    tr = transcribe(c.robot, path, b, "ed", options=ft.PlanOptions(grid=40))
    dropped = _free({r.quantity: r for r in tr.canon}[Quantity.MOTOR_ANGLE])
    assert list(dropped) == [True, True, False, False]
    full = {r.quantity: r for r in _rows(tr)}
    ang, dfl = full[Quantity.MOTOR_ANGLE], full[Quantity.ELASTIC_DEFLECTION]
    rng = np.random.default_rng(4)
    n = tr.u.size
    held = 0
    for _ in range(40):
        x = (rng.uniform(0.01, 4.0, n), rng.uniform(-60, 60, n), rng.uniform(-500, 500, n),
             rng.uniform(-5e3, 5e3, n))
        va, vd = evaluate_any([ang.form, dfl.form], *x)
        j1 = slice(0, 2)                     # (joint 1's two motors)
        ok_d = np.all((vd[:, j1] >= dfl.lower[:, j1]) & (vd[:, j1] <= dfl.upper[:, j1]),
                      axis=1)
        tol = 1e-12 * np.maximum(1.0, np.abs(ang.upper[:, j1]))
        ok_a = np.all((va[:, j1] >= ang.lower[:, j1] - tol)
                      & (va[:, j1] <= ang.upper[:, j1] + tol), axis=1)
        assert np.all(ok_a[ok_d])
        held += int(ok_d.sum())
    assert held > 100                     # (the test saw states inside the kept bound)
