"""Path-projected dynamics and every signal of formulation.md §3 against independent
computations: a closed-form 2R model differentiated by CasADi's AD, and a time-domain
computation with Pinocchio's RNEA and its analytic derivatives."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import flextopp as ft
from flextopp.core.dynamics import project_dynamics
from flextopp.path import evaluate_jet
from flextopp.core.quantities import Quantity, evaluate_signals
from oracles import closed_form_2r_terms as closed_form_2r
from oracles import link_motion_in_time
from tolerances import PROJECTED_REL, SIGNAL_REL, SIGNAL_REL_SECOND

def reference_projection(jet_j, gy):
    """m, c, g and their first two s-derivatives at one point, by AD of the closed form
    composed with the path's Taylor polynomial."""
    e = ca.SX.sym("e")
    fact = [1, 1, 2, 6, 24]
    Q = sum(jet_j[k] * e**k / fact[k] for k in range(5))
    Q1 = ca.jacobian(Q, e)
    Q2 = ca.jacobian(Q1, e)
    ma, _, g = closed_form_2r(Q, ca.DM.zeros(2), Q1, gy)
    mq2, cv, _ = closed_form_2r(Q, Q1, Q2, gy)
    m = ma
    c = mq2 + cv
    out = []
    for f in (m, c, g):
        d1 = ca.jacobian(f, e)
        d2 = ca.jacobian(d1, e)
        fun = ca.Function("f", [e], [f, d1, d2])
        out.extend(np.array(x).ravel() for x in fun(0.0))
    return out


@pytest.mark.parametrize("name,gy", [("qb-2dof", 0.0), ("qb-2dof-vertical", -9.81)])
@pytest.mark.parametrize("path_kind", ["straight", "spline"])
def test_projected_dynamics_vs_closed_form_2r(get_case, name, gy, path_kind):
    c = get_case(name)
    if path_kind == "straight":
        path = c.path
    else:
        u = np.linspace(0, 1, 9)
        path = ft.SplinePath(np.column_stack([-0.8 + 1.6 * u + 0.3 * np.sin(3 * u),
                                              0.5 * np.cos(2 * u) - 0.2 * u]))
    s = np.linspace(0, 1, 13)
    pd = project_dynamics(c.robot, path, s)
    jet = evaluate_jet(path, s)
    names = ["m", "m1", "m2", "c", "c1", "c2", "g", "g1", "g2"]
    for j in range(s.size):
        ref = reference_projection([jet[k][j] for k in range(5)], gy)
        for nm, r in zip(names, ref):
            got = getattr(pd, nm)[j]
            scale = max(np.abs(r).max(), 1e-3 if gy else 1e-6)
            assert np.abs(got - r).max() <= PROJECTED_REL * scale, (nm, j, got, r)


def test_first_derivatives_vs_analytic_pinocchio(get_case):
    """m', c', g' against Pinocchio's analytic RNEA/gravity derivatives (panda-sea)."""
    c = get_case("panda-sea")
    model, data = c.robot.model, c.robot.model.createData()
    s = np.linspace(0, 1, 7)
    pd = project_dynamics(c.robot, c.path, s)
    for j in range(s.size):
        q, q1, q2, q3 = pd.q[j], pd.q1[j], pd.q2[j], pd.q3[j]
        dg = pin.computeGeneralizedGravityDerivatives(model, data, q)
        g1 = dg @ q1
        pin.computeRNEADerivatives(model, data, q, 0 * q1, q1)
        m1 = data.dtau_dq @ q1 + data.M @ q2 - g1
        pin.computeRNEADerivatives(model, data, q, q1, q2)
        c1 = data.dtau_dq @ q1 + data.dtau_dv @ q2 + data.M @ q3 - g1
        for nm, ref in (("g1", g1), ("m1", m1), ("c1", c1)):
            got = getattr(pd, nm)[j]
            assert np.abs(got - ref).max() <= PROJECTED_REL * max(np.abs(ref).max(), 1.0), nm


def _time_domain_reference(robot, path, t):
    """Every signal along s(t) = polynomial, computed in time without b or alpha."""
    cs = np.array([0.1, 0.5, 0.2, 0.1, -0.05])            # s(t) = sum cs_k t^k
    P = np.polynomial.Polynomial(cs)
    sd = [P.deriv(k)(t) if k else P(t) for k in range(5)]
    return sd, link_motion_in_time(robot, path, *sd)


def _taudd(robot, path, t):
    """d^2 tau_e / dt^2: Richardson-extrapolated central difference of the analytic rate."""
    def rate(tt):
        return _time_domain_reference(robot, path, tt)[1]["taud"]
    h = 1e-3
    d_h = (rate(t + h) - rate(t - h)) / (2 * h)
    d_2h = (rate(t + 2 * h) - rate(t - 2 * h)) / (4 * h)
    return (4 * d_h - d_2h) / 3


@pytest.mark.parametrize("name", ["qb-2dof-vertical", "panda-sea"])
def test_signals_vs_time_domain(get_case, name):
    c = get_case(name)
    robot, path = c.robot, c.path
    t = np.linspace(0.05, 0.95, 9)
    sd, ref = _time_domain_reference(robot, path, t)
    # the change of variables, formulation.md §2
    b = sd[1] ** 2
    a1 = 2 * sd[2]
    a2 = 2 * sd[3] / sd[1]
    a3 = 2 * (sd[4] * sd[1] - sd[2] * sd[3]) / sd[1] ** 3
    pd = project_dynamics(robot, path, sd[0])
    sig = evaluate_signals(pd, robot.stiffness, robot.motor_inertia, b, a1, a2, a3)
    K, B = robot.stiffness, robot.motor_inertia
    taudd = _taudd(robot, path, t)
    expected = {
        Quantity.LINK_VELOCITY: ref["qd"], Quantity.LINK_ACCELERATION: ref["qdd"],
        Quantity.LINK_JERK: ref["qddd"], Quantity.LINK_SNAP: ref["qdddd"],
        Quantity.ELASTIC_TORQUE: ref["tau"], Quantity.ELASTIC_DEFLECTION: -ref["tau"] / K,
        Quantity.MOTOR_ANGLE: ref["q"] + ref["tau"] / K,
        Quantity.MOTOR_VELOCITY: ref["qd"] + ref["taud"] / K,
        Quantity.RIGID_TORQUE: ref["tau"] + B * ref["qdd"],
    }
    for qty, exp in expected.items():
        err = np.abs(sig[qty] - exp).max() / max(np.abs(exp).max(), 1e-9)
        assert err <= SIGNAL_REL, (qty, err)
    thdd = ref["qdd"] + taudd / K
    for qty, exp in ((Quantity.MOTOR_ACCELERATION, thdd),
                     (Quantity.MOTOR_TORQUE, B * thdd + ref["tau"])):
        err = np.abs(sig[qty] - exp).max() / np.abs(exp).max()
        assert err <= SIGNAL_REL_SECOND, (qty, err)


def test_gravity_is_zero_for_horizontal_arm(get_case):
    c = get_case("qb-2dof")
    pd = project_dynamics(c.robot, c.path, np.linspace(0, 1, 5))
    # exactly zero up to round-off: both joint axes are parallel to gravity
    assert np.abs(pd.g).max() < 1e-12 and np.abs(pd.g2).max() < 1e-9
