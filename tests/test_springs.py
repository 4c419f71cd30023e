"""Nonlinear springs: the characteristics and their inverses against closed forms, the
spring rows against the linear model they reduce to and against finite differences, the
compiled kernel against the NumPy derivation, and plans against IPOPT on the same NLP, an
independent time-domain optimal control and a time-domain recomputation."""

from __future__ import annotations

import numpy as np
import pytest

import flextopp as ft
from flextopp.core.dynamics import project_dynamics
from flextopp.core.elastic import SPRING_QUANTITIES, SpringRows, signal_form, spring_form
from flextopp.core.quantities import evaluate_forms, linear_form
from flextopp.errors import InvalidInputError
from flextopp.model.pairs import AntagonisticPair
from flextopp.model.spring_specs import spring_from_spec
from flextopp.model.springs import (LinearSpring, PolynomialSpring, SinhSpring,
                                    TabulatedSpring, inverse_jet)
from flextopp.path import EndClusteredPath

from oracles import elastic_time_domain_ocp, time_domain_signals

#: the qbmove's springs (docs/reference-robots.md): torque k sinh(a x) each
QB_K, QB_A = 0.0019, 8.9992


def qb_presets(K):
    """The presets p with 2 k a cosh(a p) = K: the paper's stiffness at rest."""
    return [float(np.arccosh(k / (2 * QB_K * QB_A)) / QB_A) for k in K]


@pytest.fixture(scope="module")
def case():
    return ft.load_case("qb-2dof")


@pytest.fixture(scope="module")
def qbmove_robot(case):
    return case.robot.with_springs([SinhSpring.antagonistic(QB_K, QB_A, p)
                                    for p in qb_presets(case.robot.stiffness)])


# ------------------------------------------------------------------ the characteristics
def test_sinh_inverse_and_its_derivatives_match_the_closed_form():
    g, a = 0.42, 9.0
    s = SinhSpring(g, a)
    tau = np.linspace(-5, 5, 41)
    r = g * g + tau * tau
    closed = [np.arcsinh(tau / g) / a, 1 / (a * np.sqrt(r)), -tau / (a * r ** 1.5),
              (2 * tau ** 2 - g * g) / (a * r ** 2.5), (9 * g * g * tau - 6 * tau ** 3) / (a * r ** 3.5)]
    # the spring's own closed form, and the generic inverse-function rule from psi's
    # derivatives (what the polynomial and tabulated laws use): round-off only (a few
    # operations on terms of one sign, ~1e-15 relative)
    for jet in (s.jet(tau), inverse_jet(s, tau)):
        for k in range(5):
            np.testing.assert_allclose(jet[k], closed[k], rtol=1e-12,
                                       atol=1e-15 * np.abs(closed[k]).max())


@pytest.mark.parametrize("spring", [
    PolynomialSpring((2.0, 0.0, 30.0)),
    PolynomialSpring((1.5, 0.3, 4.0, 0.0, 20.0)),
    TabulatedSpring(tuple(np.linspace(-0.6, 0.6, 25)),
                    tuple(2 * np.linspace(-0.6, 0.6, 25) + 8 * np.linspace(-0.6, 0.6, 25) ** 3)),
], ids=["cubic", "quintic", "table"])
def test_newton_inverse_and_derivatives_against_root_finding_and_differences(spring):
    tau = np.linspace(-3, 3, 13)
    x = spring.inverse(tau)
    np.testing.assert_allclose(spring.psi(x), tau, rtol=0, atol=1e-14 * 3)   # to round-off
    if isinstance(spring, PolynomialSpring):
        # independent: the real root of psi(x) - tau by numpy's companion matrix
        for t, xi in zip(tau, x):
            roots = np.roots(list(spring.coefficients[::-1]) + [-t])
            real = roots[np.abs(roots.imag) < 1e-9].real
            assert real.size == 1 and abs(real[0] - xi) < 1e-12
    jet = spring.jet(tau)
    e = 1e-4                         # central differences: O(e^2) ~ 1e-8 relative
    for k in range(1, 5):
        fd = (spring.jet(tau + e)[k - 1] - spring.jet(tau - e)[k - 1]) / (2 * e)
        np.testing.assert_allclose(jet[k], fd, rtol=2e-6, atol=2e-6 * np.abs(jet[k]).max())


def test_table_reproduces_the_law_it_samples_and_extends_linearly():
    law = SinhSpring(0.3, 6.0)
    x = np.linspace(-0.5, 0.5, 41)
    tab = TabulatedSpring(tuple(x), tuple(law.psi(x)))
    xs = np.linspace(-0.5, 0.5, 1001)
    # quintic interpolation on h = 0.025: error ~ h^6 |psi^(6)| / 720 = 5e-8 N*m inside,
    # a few times more in the end intervals (not-a-knot ends): 2e-7 of the range
    assert np.max(np.abs(tab.psi(xs) - law.psi(xs))) < 2e-7 * np.max(np.abs(law.psi(xs)))
    assert np.max(np.abs(tab.psi(xs, 1) - law.psi(xs, 1))) < 1e-5 * law.psi(np.array([0.5]), 1)[0]
    out = np.array([0.7])
    slope = tab.psi(np.array([0.5]), 1)[0]
    assert tab.psi(out)[0] == pytest.approx(tab.psi(np.array([0.5]))[0] + 0.2 * slope, rel=1e-12)


@pytest.mark.parametrize("spring", [LinearSpring(3.0), PolynomialSpring((2.0, 0.0, 30.0)),
                                    SinhSpring(0.4, 9.0),
                                    TabulatedSpring(tuple(np.linspace(-1, 1, 9)),
                                                    tuple(np.linspace(-1, 1, 9) * 3))])
def test_energy_is_the_integral_of_the_torque(spring):
    x = np.linspace(-0.8, 1.2, 9)
    e = 1e-5
    fd = (spring.energy(x + e) - spring.energy(x - e)) / (2 * e)
    np.testing.assert_allclose(fd, spring.psi(x), rtol=1e-7, atol=1e-9)
    assert spring.energy(np.zeros(1))[0] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("spec, fragment", [
    ({"law": "polynomial", "coefficients": [2.0, 0.0, -5.0]}, "must increase on all of R"),
    ({"law": "polynomial", "coefficients": [2.0, 1.0]}, "must increase on all of R"),
    ({"law": "polynomial", "coefficients": [-1.0]}, "stiffness at rest c1 must be positive"),
    # psi' = 3 (x^2 - 1)^2: a quintic whose psi' touches 0 at x = +-1 (h' infinite)
    ({"law": "polynomial", "coefficients": [3.0, 0.0, -2.0, 0.0, 0.6]},
     "must increase on all of R"),
    ({"law": "sinh", "gain": 0.4}, "missing ['rate']"),
    ({"law": "sinh", "gain": 0.4, "rate": -2}, "must be a positive finite number"),
    ({"law": "spiral"}, "unknown spring law"),
    ({"law": "table", "deflection": [0, 1, 2, 3, 4, 5], "torque": [0, 1, 1, 2, 3, 4]},
     "must increase strictly (point 2 to 3)"),
    ({"law": "table", "deflection": [0, 1, 2], "torque": [0, 1, 2]}, "at least 6 points"),
])
def test_bad_springs_are_typed_errors_naming_field_and_joint(spec, fragment):
    with pytest.raises(InvalidInputError) as e:
        spring_from_spec(spec, joint="J2")
    assert fragment in str(e.value) and "J2" in str(e.value), str(e.value)
    assert e.value.field.startswith("robot.spring")


def test_qbmove_preset_gives_the_paper_stiffness(case):
    # docs/reference-robots.md: p = 0.598 and 0.537 rad reproduce K1, K2 at rest
    p = qb_presets(case.robot.stiffness)
    assert p == pytest.approx([0.5978, 0.5366], abs=1e-4)
    s = spring_from_spec({"law": "qbmove", "k": QB_K, "a": QB_A, "preset": p[0]})
    assert s.rest_stiffness == pytest.approx(3.7092, rel=1e-12)


# ------------------------------------------------------------------ the rows
@pytest.fixture(scope="module")
def dynamics(case):
    u = np.linspace(0.03, 0.97, 11)
    return project_dynamics(case.robot, EndClusteredPath(case.path, 4), u)


def _states(P, seed=3):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.3, 2.0, P), rng.normal(size=P), rng.normal(size=P),
                            rng.normal(size=P)])


def test_spring_rows_with_linear_springs_are_the_linear_forms(case, dynamics):
    # h(E) = E / K: theta = q + E / K ... exactly docs/formulation.md §3's forms
    X = _states(dynamics.s.size)
    for q in SPRING_QUANTITIES:
        a = spring_form(q, dynamics, case.robot).evaluate(*X.T)
        b = evaluate_forms([linear_form(q, dynamics, case.robot.stiffness,
                                        case.robot.motor_inertia)], *X.T)[0]
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * np.abs(b).max())


def _rows(robot, dynamics):
    forms = [(f, j) for f in (signal_form(q, dynamics, robot) for q in sorted(SPRING_QUANTITIES))
             for j in range(f.width)]
    return SpringRows(forms), forms


#: springs whose rows' derivatives are checked: two laws, and two antagonistic pairs (a
#: closed-form and a Newton inverse, each motor's torque phi(h(E) +- p) in its w0 term)
ROW_SPRINGS = {"sinh-poly": [SinhSpring(0.4, 9.0), PolynomialSpring((2.0, 0.0, 30.0))],
               "pairs": [AntagonisticPair(SinhSpring(0.2, 9.0), 0.3),
                         AntagonisticPair(PolynomialSpring((1.0, 0.0, 15.0)), 0.2)]}


@pytest.mark.parametrize("which", sorted(ROW_SPRINGS))
def test_spring_row_derivatives_match_finite_differences(qbmove_robot, dynamics, which):
    rows, forms = _rows(qbmove_robot.with_springs(ROW_SPRINGS[which]), dynamics)
    X = _states(dynamics.s.size)
    v, g, H = rows.jet(X)
    np.testing.assert_allclose(v, np.column_stack([f.evaluate(*X.T)[:, j] for f, j in forms]),
                               rtol=1e-14, atol=1e-14 * np.abs(v).max())
    e = 1e-6                         # central differences: O(e^2) truncation, 1e-10 round-off
    for d in range(4):
        Xp, Xm = X.copy(), X.copy()
        Xp[:, d] += e
        Xm[:, d] -= e
        (vp, gp, _), (vm, gm, _) = rows.jet(Xp), rows.jet(Xm)
        np.testing.assert_allclose((vp - vm) / (2 * e), g[:, :, d], rtol=1e-6,
                                   atol=1e-7 * np.abs(g).max())
        np.testing.assert_allclose((gp - gm) / (2 * e), H[:, :, d, :], rtol=1e-6,
                                   atol=1e-7 * np.abs(H).max())


@pytest.mark.parametrize("which", ["qbmove", "pairs"])
def test_compiled_spring_kernel_matches_the_numpy_derivation(qbmove_robot, dynamics, which):
    from flextopp.solvers import _banded_kernels as K
    robot = qbmove_robot if which == "qbmove" else qbmove_robot.with_springs(ROW_SPRINGS[which])
    rows, _ = _rows(robot, dynamics)
    X = _states(dynamics.s.size, seed=5)
    v, g, H = rows.jet(X)
    inner = np.empty(X.shape[0] * rows.C.shape[1])
    K.family_values(rows.C, rows.sq, X, inner)
    iv = inner.reshape(X.shape[0], -1)
    h = rows.inverse_jets(iv, 4)
    z = np.ascontiguousarray(rows.zeroth_jets(iv, h))
    kv, kg, iG, iH, coef = K.spring_parts(rows.C, rows.sq, rows.idx, rows.weights, h, z, X)
    # the same sums in another order (fast-math reassociation): round-off only
    for a, b in ((kv, v), (kg, g)):
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-12 * np.abs(b).max())
    # the blocks' contraction: multiplier 1 on one row, 0 elsewhere, gives its Hessian;
    # sigma 1 on one row gives g g'; random ones the sum over the rows (a free row has
    # y = 0: its Hessian, whatever its numbers, counts nowhere)
    P, F = v.shape
    rng = np.random.default_rng(2)
    ys, ss = rng.normal(size=(P, F)), rng.uniform(0.1, 2.0, size=(P, F))
    ys[:, 0] = 0.0
    bad = coef.copy()
    bad[:, 0, :] = np.nan
    A = K.spring_blocks(ys, ss, rows.idx, kg, iG, iH, bad)
    ref = (np.einsum("pf,pfij->pij", ys, H)
           + np.einsum("pf,pfi,pfj->pij", ss, g, g))
    np.testing.assert_allclose(A, ref, rtol=1e-11, atol=1e-12 * np.abs(ref).max())
    for f in range(F):
        one = np.zeros((P, F))
        one[:, f] = 1.0
        A = K.spring_blocks(one, np.zeros((P, F)), rows.idx, kg, iG, iH, coef)
        np.testing.assert_allclose(A, H[:, f], rtol=1e-11, atol=1e-12 * np.abs(H).max())
        A = K.spring_blocks(np.zeros((P, F)), one, rows.idx, kg, iG, iH, coef)
        np.testing.assert_allclose(A, g[:, f, :, None] * g[:, f, None, :], rtol=1e-11,
                                   atol=1e-12 * np.abs(g).max() ** 2)


#: closed-form laws the compiled evaluation covers: sinh and linear springs side by side,
#: and sinh pairs (motor torques k sinh(a (h + p)) in the w0 terms)
CLOSED_SPRINGS = {"sinh-linear": [SinhSpring(0.4, 9.0), LinearSpring(2.0)],
                  "sinh-pairs": [AntagonisticPair(SinhSpring(0.2, 9.0), 0.3),
                                 AntagonisticPair(SinhSpring(0.0019, 8.9992), 0.0)]}


@pytest.mark.parametrize("which", sorted(CLOSED_SPRINGS) + ["scheduled"])
def test_compiled_closed_form_laws_match_the_numpy_springs(case, qbmove_robot, dynamics, which):
    from flextopp.solvers import _banded_kernels as K
    if which == "scheduled":        # (the holding term k cosh(a x~) of a preset p(s))
        robot = qbmove_robot.with_springs([AntagonisticPair.scheduled(
            SinhSpring(0.0019, 8.9992), [0.0, 0.5, 1.0], [0.6, 0.4, 0.5])] * 2)
        dynamics = project_dynamics(robot, EndClusteredPath(case.path, 4), dynamics.s)
    else:
        robot = qbmove_robot.with_springs(CLOSED_SPRINGS[which])
    fast, forms = _rows(robot, dynamics)
    assert fast.closed_forms() is not None
    rows = SpringRows(forms, compiled=False)
    for seed, spread in ((5, 1.0), (6, 30.0)):     # (30: the sinh laws' far tails)
        X = _states(dynamics.s.size, seed=seed) * spread
        inner = np.empty(X.shape[0] * rows.C.shape[1])
        K.family_values(rows.C, rows.sq, X, inner)
        iv = inner.reshape(X.shape[0], -1)
        h = rows.inverse_jets(iv, 4)
        z = rows.zeroth_jets(iv, h)
        kh, kz = fast.jets(iv)
        # the closed forms by other operations (asinh by log1p, sinh and cosh from one
        # exponential): a few ulps of each value, and of the largest one of its kind where
        # two terms cancel (a pair's motor torque's second derivative at p = 0)
        pairs = list(zip(kh, h)) + list(zip(kz, z)) + [(fast.values_from_inner(iv),
                                                        rows.values_from_inner(iv))]
        for a, b in pairs:
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15 * np.abs(b).max())
        # a trial point's values and jets in one pass (the compiled iteration's line
        # search): each to the bit the separate kernels' (the same operations)
        from flextopp.core.spring_kernels import values_jets
        c = fast.compiled
        v1, h1, z1 = values_jets(iv, c.idx, c.W, c.laws.slot, c.laws.law, c.laws.par,
                                 c.laws.fam_pair, c.laws.zcode, c.laws.zpar)
        for a, b in ((v1, fast.values_from_inner(iv)), (h1, kh), (z1, kz)):
            np.testing.assert_array_equal(a, b)


def test_compiled_sinh_inverse_holds_far_out():
    # asinh(t / g) / a and its derivatives against NumPy's arcsinh and the closed forms
    # (docs/formulation.md §7) from 1e-300 to 1e300 N m, both signs: a few ulps, no
    # overflow of t^2 (the far tails: the last derivatives underflow to 0 as NumPy's do)
    from flextopp.core.spring_kernels import _inverse_jet
    g, a = 0.0019, 8.9992
    t = np.concatenate([np.geomspace(1e-300, 1e300, 601), -np.geomspace(1e-300, 1e300, 601),
                        [0.0]])
    out = np.zeros((1, 5))
    got = np.empty((t.size, 5))
    for i, v in enumerate(t):
        _inverse_jet(1, g, a, v, 4, out, 0)
        got[i] = out[0]
    with np.errstate(over="ignore", invalid="ignore"):     # (NumPy's far tails, below)
        ref = SinhSpring(g, a).jet(t, 4)
    np.testing.assert_allclose(got[:, 0], ref[0], rtol=1e-14, atol=0)
    assert np.all(np.isfinite(got[:, :2]))
    # (NumPy's closed forms overflow in t^2 beyond 1e150 N m, and the higher derivatives
    # of both in t^3 beyond 1e100: compared below that, to round-off of the other order
    # of operations)
    small = np.abs(t) < 1e100
    for k in range(1, 5):
        np.testing.assert_allclose(got[small, k], ref[k][small], rtol=1e-13,
                                   atol=1e-15 * np.abs(ref[k][small]).max())


def test_laws_without_a_closed_form_are_left_to_numpy(qbmove_robot, dynamics):
    for springs in ROW_SPRINGS.values():       # (a polynomial law: Newton's inverse)
        rows, forms = _rows(qbmove_robot.with_springs(springs), dynamics)
        assert rows.closed_forms() is None
        iv = _inner_values(rows)
        np.testing.assert_array_equal(rows.values_from_inner(iv), SpringRows(
            forms, compiled=False).values_from_inner(iv))


def _inner_values(rows):
    return np.random.default_rng(4).normal(size=(rows.weights.shape[0], rows.C.shape[1])) * 0.05


# ------------------------------------------------------------------ plans
def test_degree_one_polynomial_spring_plans_like_the_linear_model(case):
    # a PolynomialSpring((K,)) is linear but goes through the nonlinear rows: the same
    # optimum as Spong's linear rows (both solves to tol 1e-9: T within ~1e-8)
    lin = ft.plan(case.robot, case.path, case.bounds, "ed")
    poly = case.robot.with_springs([PolynomialSpring((k,)) for k in case.robot.stiffness])
    assert not poly.linear_springs
    p = ft.plan(poly, case.path, case.bounds, "ed")
    assert p.status is ft.Status.OPTIMAL
    assert p.duration == pytest.approx(lin.duration, rel=1e-7)


def test_linear_springs_given_explicitly_plan_bit_identically(case):
    a = ft.plan(case.robot, case.path, case.bounds, "ed")
    r = case.robot.with_springs([LinearSpring(k) for k in case.robot.stiffness])
    b = ft.plan(r, case.path, case.bounds, "ed")
    assert a.duration == b.duration and np.array_equal(a.b.z, b.b.z)


@pytest.fixture(scope="module")
def qbmove_plan(case, qbmove_robot):
    return ft.plan(qbmove_robot, case.path, case.bounds, "ed")


@pytest.mark.parametrize("one_nlp", [True, False])
def test_banded_and_ipopt_agree_on_the_nonlinear_nlp(case, qbmove_robot, qbmove_plan, one_nlp):
    # the same NLP, two solvers at tol 1e-9 (IPOPT with d = h(E) lifted): ~1e-9.  One NLP
    # on the grid's own points (no refinement, no estimate), and the whole default plan:
    # its refinement adds the same points after either solver (the overshoots it adds
    # beside a bad peak are those above 1 + 1e-4, far above the solvers' round-off)
    opts = dict(refinements=0, accuracy=False) if one_nlp else {}
    ip = ft.plan(qbmove_robot, case.path, case.bounds, "ed",
                 options=ft.PlanOptions(solver="ipopt", **opts))
    bd = ft.plan(qbmove_robot, case.path, case.bounds, "ed",
                 options=ft.PlanOptions(**opts)) if one_nlp else qbmove_plan
    assert bd.status is ip.status and bd.b is not None and ip.b is not None
    assert not one_nlp or bd.status is ft.Status.OPTIMAL or bd.status is ft.Status.BOUND_EXCEEDED
    assert one_nlp or bd.status is ft.Status.OPTIMAL
    assert (bd.solver, ip.solver) == ("banded", "ipopt")
    assert bd.duration == pytest.approx(ip.duration, rel=1e-8)


def test_nonlinear_plan_against_time_domain_optimal_control(case, qbmove_robot, qbmove_plan):
    import casadi as ca
    springs = qbmove_robot.springs
    inv = [lambda t, s=s: ca.asinh(t / s.gain) / s.rate for s in springs]
    bnd = {k: float(np.max(getattr(case.bounds, k).upper)) for k in
           ("link_velocity", "link_acceleration", "motor_angle", "motor_velocity",
            "motor_torque", "elastic_deflection")}
    q0, q1 = case.path(np.array([0.0]), 0)[0], case.path(np.array([1.0]), 0)[0]
    # the time-domain OCP is nonconvex: IPOPT's local optimum depends on its start (from
    # T_guess = 0.7-1.0 s it stops at 0.7056-0.7060 s, from 1.5-2.0 s at 0.70326 s, the
    # lower: measured once for this test, bench_springs.py shows the plan's local optima)
    T = elastic_time_domain_ocp(q0, q1, qbmove_robot.stiffness, qbmove_robot.motor_inertia,
                                0.0, bnd, steps=200, T_guess=2.0, inverse=inv)
    # the target: within 0.1 % (the oracle's piecewise-constant snap on 200 time
    # steps makes its T slightly longer: measured +0.044 %)
    assert qbmove_plan.duration == pytest.approx(T, rel=1e-3)
    assert qbmove_plan.duration <= T * (1 + 1e-5)


def test_nonlinear_plan_holds_its_bounds_densely_and_in_time(case, qbmove_plan):
    v = qbmove_plan.verification
    assert v.ok
    for q in ("motor_velocity", "motor_torque", "link_acceleration"):
        assert v.peak(q) <= 1 + qbmove_plan.dense_tolerance
    sig = time_domain_signals(qbmove_plan, rate=20000.0)
    for q in ("motor_angle", "motor_velocity", "motor_torque", "elastic_deflection"):
        bound = getattr(case.bounds, q)
        peak = np.max(np.abs(sig[q]) / bound.upper)
        # 20 kHz central differences of theta_dot: ~1e-4 relative at the peaks
        assert peak <= 1 + qbmove_plan.dense_tolerance + 2e-3, (q, peak)
    # and the motor torque peak is active: the plan uses its bound
    assert np.max(np.abs(sig["motor_torque"]) / case.bounds.motor_torque.upper) > 0.99


@pytest.mark.slow
def test_moving_start_with_nonlinear_springs_against_time_domain_ocp(case, qbmove_robot):
    import casadi as ca
    x0 = (0.0, 0.5, 1.0, 0.0)
    inv = [lambda t, s=s: ca.asinh(t / s.gain) / s.rate for s in qbmove_robot.springs]
    bnd = {k: float(np.max(getattr(case.bounds, k).upper)) for k in
           ("link_velocity", "link_acceleration", "motor_angle", "motor_velocity",
            "motor_torque", "elastic_deflection")}
    # the better of two starts of the nonconvex OCP (as above)
    T = min(elastic_time_domain_ocp(case.path.q_start, case.path.q_end, qbmove_robot.stiffness,
                                    qbmove_robot.motor_inertia, 0.0, bnd, steps=200,
                                    T_guess=g, x0=x0, inverse=inv) for g in (1.0, 2.0))
    p = ft.plan(qbmove_robot, case.path, case.bounds, "ed", start=ft.PathState(*x0[1:]))
    assert p.status is ft.Status.OPTIMAL
    # within 0.1 % (the OCP's 200 time steps make it the longer one)
    assert p.duration == pytest.approx(T, rel=1e-3) and p.duration <= T * (1 + 1e-5)
    # the start's equality rows to the solvers' row relaxation, as for linear springs
    np.testing.assert_allclose(p.state_at(0.0).derivatives(), x0[1:], rtol=1e-6, atol=1e-6)


def test_measured_robot_state_with_nonlinear_springs(case, qbmove_robot, qbmove_plan):
    # a state sampled from the plan, given as motor and link measurements: the path state
    # it implies is the plan's (theta - q = h(tau_e) inverted through psi)
    t = 0.3
    tr = qbmove_plan.sample(1000.0)
    k = int(np.argmin(np.abs(tr.t - t)))
    sig = tr.signals
    rs = ft.RobotState(q=tr.q[k], q_dot=sig["link_velocity"][k], theta=sig["motor_angle"][k],
                       theta_dot=sig["motor_velocity"][k])
    from flextopp.transcription.boundary import path_state_from_robot
    st = path_state_from_robot(qbmove_robot, case.path, rs)
    ref = qbmove_plan.state_at(float(tr.t[k]))
    # the fit is exact up to the sampled signals' round-off and the closest-point search
    # (1e-9 relative here)
    np.testing.assert_allclose([st.s, *st.derivatives()], [ref.s, *ref.derivatives()],
                               rtol=1e-7, atol=1e-7)


def test_nonlinear_springs_are_refused_where_not_supported(case, qbmove_robot):
    with pytest.raises(InvalidInputError, match="global solver takes linear springs"):
        ft.plan(qbmove_robot, case.path, case.bounds, "ed",
                options=ft.PlanOptions(solver="global", grid=8, time_limit=5))


def test_simulated_nonlinear_actuator_follows_the_nonlinear_plan_only(case, qbmove_robot,
                                                                      qbmove_plan):
    # the paper's Table II experiment on the nonlinear actuator (motors position-controlled
    # on the planned motor angles, torque feed-forward): the linear model's motor
    # references put the link off the path (the springs deflect less than it assumed) and
    # leave it swinging; the plan made with the sinh springs is followed
    lin = ft.plan(case.robot, case.path, case.bounds, "ed")
    on_nl = ft.simulate(lin, ft.SimulationOptions(springs=qbmove_robot.springs))
    own = ft.simulate(qbmove_plan)
    # measured: own 1.1e-5 rad, settled at the planned T; the linear plan 0.063 rad and
    # still outside 1e-3 rad of the goal 0.3 s after its end
    assert own.settled and own.duration == pytest.approx(qbmove_plan.duration, abs=2e-3)
    assert own.tracking_error < 1e-4
    assert not on_nl.settled and on_nl.tracking_error > 0.03
    # the executed peaks of the own plan: within the dense contract and the PD loop's
    # transient (measured 1.000)
    assert not own.exceeded, own.summary()


@pytest.mark.slow
def test_a_preset_sweep_through_batch_plans_each_preset(case, tmp_path):
    # the real command line over "robot.spring.preset": each row is the plan of its preset
    import subprocess
    import sys
    (tmp_path / "sweep.toml").write_text(
        "[robot]\nbuiltin = 'qb-2dof'\n[robot.spring]\nlaw = 'qbmove'\nk = 0.0019\n"
        "a = 8.9992\npreset = 0.6\n[plan]\nmethod = 'ed'\ngrid = 40\n"
        "[sweep]\n'robot.spring.preset' = [0.45, 0.6]\n")
    r = subprocess.run([sys.executable, "-m", "flextopp", "batch", "sweep.toml", "--workers",
                        "0"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    df = ft.read_results(tmp_path / "results.parquet")
    for p, T in zip(df["robot.spring.preset"], df["T"]):
        robot = case.robot.with_springs([SinhSpring.antagonistic(QB_K, QB_A, p)] * 2)
        ref = ft.plan(robot, case.path, case.bounds, "ed", options=ft.PlanOptions(grid=40))
        assert T == pytest.approx(ref.duration, rel=1e-12)        # the same computation
