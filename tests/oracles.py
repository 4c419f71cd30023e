"""Independent reference solutions for the planner tests.

* :func:`closed_form_2r` - the qb-2dof arm's dynamics written by hand (CasADi symbols);
* :func:`snap_limited_lp` - the 1-D rest-to-rest problem of a straight path with bounds on
  velocity, acceleration, jerk and snap, as a fine time-grid LP (piecewise constant snap,
  exact integration, bisection on T), solved by HiGHS;
* :func:`elastic_time_domain_ocp` - the ED problem in the time domain (states s, s', s'',
  s'''; control s''''; free final time), with the closed-form 2R model and CasADi AD for the
  time derivatives of the elastic torque; no b, alpha or path projection involved;
* :func:`toppra_r` - method R by toppra (rigid torque of (M + B) q'' + C q' + G).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

# the asr_twodof URDF: two 0.55 kg links, 0.089 m apart, COM 0.085 m, izz 0.001 kg m^2;
# the world frame is rotated by -1.57 rad about z, links point along their local y axis
M1 = M2 = 0.55
L1, LC1, LC2, I1, I2 = 0.089, 0.085, 0.085, 0.001, 0.001
PSI = -1.57 + np.pi / 2


def closed_form_2r_terms(q, v, a, gy):
    """(M(q) a, C(q, v) v, G(q)) of a planar 2R arm, by hand; gravity (0, gy, 0)."""
    c2, s2 = ca.cos(q[1]), ca.sin(q[1])
    m11 = I1 + I2 + M1 * LC1**2 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * c2)
    m12 = I2 + M2 * (LC2**2 + L1 * LC2 * c2)
    m22 = I2 + M2 * LC2**2
    h = -M2 * L1 * LC2 * s2
    ma = ca.vertcat(m11 * a[0] + m12 * a[1], m12 * a[0] + m22 * a[1])
    cv = ca.vertcat(h * (2 * v[0] * v[1] + v[1] ** 2), -h * v[0] ** 2)
    phi1 = PSI + q[0]
    # potential -gy * sum m_i y_i
    g = -gy * ca.vertcat((M1 * LC1 + M2 * L1) * ca.cos(phi1) + M2 * LC2 * ca.cos(phi1 + q[1]),
                         M2 * LC2 * ca.cos(phi1 + q[1]))
    return ma, cv, g


def closed_form_2r(q, v, a, gy):
    """(M(q) a + C(q, v) v, G(q))."""
    ma, cv, g = closed_form_2r_terms(q, v, a, gy)
    return ma + cv, g


def _chain_matrices(dt: float) -> tuple[np.ndarray, np.ndarray]:
    A = np.array([[1, dt, dt**2 / 2, dt**3 / 6], [0, 1, dt, dt**2 / 2], [0, 0, 1, dt],
                  [0, 0, 0, 1]])
    B = np.array([dt**4 / 24, dt**3 / 6, dt**2 / 2, dt])
    return A, B


def snap_limited_lp(distance: float, v: float, a: float, j: float, snap: float,
                    steps: int = 1000, rel_tol: float = 1e-6) -> float:
    """Minimum T of a rest-to-rest 1-D move of ``distance`` (bounds at the time nodes)."""
    M = steps

    def feasible(T: float) -> bool:
        A, B = _chain_matrices(T / M)
        nx = 4 * (M + 1)
        rows, cols, vals = [], [], []
        r = 0
        for k in range(M):                     # x_{k+1} - A x_k - B u_k = 0
            for i in range(4):
                rows += [r]; cols += [4 * (k + 1) + i]; vals += [1.0]
                for jj in range(4):
                    if A[i, jj]:
                        rows += [r]; cols += [4 * k + jj]; vals += [-A[i, jj]]
                rows += [r]; cols += [nx + k]; vals += [-B[i]]
                r += 1
        Aeq = sp.csr_matrix((vals, (rows, cols)), shape=(r + 8, nx + M)).tolil()
        beq = np.zeros(r + 8)
        for i in range(4):
            Aeq[r + i, i] = 1.0
            Aeq[r + 4 + i, 4 * M + i] = 1.0
        beq[r + 4] = distance
        lb = np.concatenate([np.tile([-np.inf, -v, -a, -j], M + 1), np.full(M, -snap)])
        ub = np.concatenate([np.tile([np.inf, v, a, j], M + 1), np.full(M, snap)])
        res = linprog(np.zeros(nx + M), A_eq=Aeq.tocsr(), b_eq=beq,
                      bounds=list(zip(lb, ub)), method="highs")
        return res.status == 0

    lo, hi = 0.0, 1.0
    while not feasible(hi):
        lo, hi = hi, 2 * hi
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    return hi


def elastic_time_domain_ocp(q0, q1, K, B, gy, bounds: dict, steps: int = 200,
                            T_guess: float = 2.0, x0=(0.0, 0.0, 0.0, 0.0),
                            x1=(1.0, 0.0, 0.0, 0.0), inverse=None, pairs=None,
                            start_from=None, planned=None) -> float:
    """Minimum time of the ED problem on the straight path q0 -> q1 for the 2R arm.

    Piecewise constant snap on ``steps`` equal time intervals, exact integration, bounds
    at every node (motor torque on both sides of each snap switch).  ``x0``, ``x1``: the
    initial and final state (s, s_dot, s_ddot, s_dddot); rest to rest by default.
    ``inverse``: per joint a function tau -> theta - q of CasADi expressions (a nonlinear
    spring's inverse written out, e.g. asinh); theta's time derivatives then come from
    CasADi's own differentiation of theta = q + h(tau) along the state.  ``pairs``: per
    joint (k, a, p) of a qbmove-like antagonistic pair with two motors, theta_1,2 =
    theta_eq +- p, theta_eq = q + asinh(tau / (2 k cosh(a p))) / a, each motor's torque
    B theta_eq'' + k sinh(a (theta_i - q)) and its spring's deflection q - theta_i bounded
    (every motor with its joint's bounds).  ``start_from``: a plan whose s(t) starts IPOPT,
    kept near it (where the problem has several local optima, as with two motors per joint:
    the OCP then finds the one next to the plan's, a check of its feasibility and local
    optimality in another discretisation).  ``planned``: (lo, hi) with ``pairs``, each
    joint's preset a function of time planned with the motion (the p of ``pairs`` then only
    the start without ``start_from``): states (p, p_dot, p_ddot) per joint driven by a
    piecewise constant p_dddot on the same intervals, integrated exactly with the same dt,
    lo <= p <= hi at every node, p free at both ends; theta_eq = q + asinh(tau /
    (2 k cosh(a p))) / a, theta_1,2 = theta_eq +- p, their velocities and accelerations by
    CasADi's differentiation along the extended state (s's chain and p's), each motor's
    torque B theta_i'' + k sinh(a (theta_i - q)); with ``start_from`` p(t) starts from the
    plan's ``robot.springs[j].schedule`` at its sampled s(t)."""
    if planned is not None and pairs is None:
        raise ValueError("a planned preset needs pairs (k, a, p) per joint")
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    D = q1 - q0
    K = np.asarray(K, float)
    Bm = np.asarray(B, float)
    # symbolic elastic torque and its time derivatives along the straight path
    s, sd, sdd, sddd, sdddd = (ca.SX.sym(n) for n in ("s", "sd", "sdd", "sddd", "sdddd"))
    q = ca.DM(q0) + s * ca.DM(D)
    qd, qdd, qddd, qdddd = (x * ca.DM(D) for x in (sd, sdd, sddd, sdddd))
    mcv, g = closed_form_2r(q, qd, qdd, gy)
    tau = mcv + g
    state = ca.vertcat(s, sd, sdd, sddd)
    rate = ca.vertcat(sd, sdd, sddd, sdddd)
    taud = ca.jtimes(tau, state, rate)
    taudd = ca.jtimes(taud, ca.vertcat(state, sdddd), ca.vertcat(rate, 0))
    if inverse is None:
        theta = q + tau / ca.DM(K)
        thetad = qd + taud / ca.DM(K)
        thetadd = qdd + taudd / ca.DM(K)
    else:
        theta = q + ca.vertcat(*[h(tau[i]) for i, h in enumerate(inverse)])
        thetad = ca.jtimes(theta, state, rate)
        thetadd = ca.jtimes(thetad, ca.vertcat(state, sdddd), ca.vertcat(rate, 0))
    n = len(D)
    if planned is not None:
        # the preset's chain per joint: (p, p_dot, p_ddot), control p_dddot
        pv = ca.SX.sym("p", n)
        pdv = ca.SX.sym("pd", n)
        pddv = ca.SX.sym("pdd", n)
        pdddv = ca.SX.sym("pddd", n)
        xs = ca.vertcat(state, pv, pdv, pddv)
        us = ca.vertcat(sdddd, pdddv)
        xrate = ca.vertcat(rate, pdv, pddv, pdddv)
        theq = q + ca.vertcat(*[ca.asinh(tau[i] / (2 * k * ca.cosh(a * pv[i]))) / a
                                for i, (k, a, _) in enumerate(pairs)])
        motors = [theq + side * pv for side in (1, -1)]
        motord = [ca.jtimes(th, xs, xrate) for th in motors]
        motordd = [ca.jtimes(thd, ca.vertcat(xs, us), ca.vertcat(xrate, ca.DM.zeros(1 + n)))
                   for thd in motord]
        torques = [ca.DM(Bm) * thdd + ca.vertcat(*[k * ca.sinh(a * (th[i] - q[i]))
                                                   for i, (k, a, _) in enumerate(pairs)])
                   for th, thdd in zip(motors, motordd)]
        sig = ca.Function("sig", [xs, us], [ca.vertcat(
            qd, qdd, *motors, *motord, *torques, *[q - th for th in motors])])
        keys = ("link_velocity", "link_acceleration", "motor_angle", "motor_angle",
                "motor_velocity", "motor_velocity", "motor_torque", "motor_torque",
                "elastic_deflection", "elastic_deflection")
    elif pairs is not None:
        inverse = [lambda t, k=k, a=a, p=p: ca.asinh(t / (2 * k * np.cosh(a * p))) / a
                   for k, a, p in pairs]
        theta = q + ca.vertcat(*[h(tau[i]) for i, h in enumerate(inverse)])
        thetad = ca.jtimes(theta, state, rate)
        thetadd = ca.jtimes(thetad, ca.vertcat(state, sdddd), ca.vertcat(rate, 0))
        motors = [theta + ca.DM([side * p for _, _, p in pairs]) for side in (1, -1)]
        torques = [ca.DM(Bm) * thetadd + ca.vertcat(*[k * ca.sinh(a * (th[i] - q[i]))
                                                      for i, (k, a, _) in enumerate(pairs)])
                   for th in motors]
        sig = ca.Function("sig", [state, sdddd], [ca.vertcat(
            qd, qdd, *motors, thetad, *torques, *[q - th for th in motors])])
        keys = ("link_velocity", "link_acceleration", "motor_angle", "motor_angle",
                "motor_velocity", "motor_torque", "motor_torque", "elastic_deflection",
                "elastic_deflection")
    else:
        taum = ca.DM(Bm) * thetadd + tau
        sig = ca.Function("sig", [state, sdddd],
                          [ca.vertcat(qd, qdd, theta, thetad, taum, q - theta)])
        keys = ("link_velocity", "link_acceleration", "motor_angle",
                "motor_velocity", "motor_torque", "elastic_deflection")
    lim = np.concatenate([np.full(2, bounds[k]) for k in keys])
    M = steps
    opti = ca.Opti()
    T = opti.variable()
    X = opti.variable(4, M + 1)
    U = opti.variable(1, M)
    dt = T / M
    A = ca.vertcat(ca.horzcat(1, dt, dt**2 / 2, dt**3 / 6), ca.horzcat(0, 1, dt, dt**2 / 2),
                   ca.horzcat(0, 0, 1, dt), ca.horzcat(0, 0, 0, 1))
    Bv = ca.vertcat(dt**4 / 24, dt**3 / 6, dt**2 / 2, dt)
    opti.subject_to(X[:, 1:] == ca.mtimes(A, X[:, :-1]) + ca.mtimes(Bv, U))
    opti.subject_to(X[:, 0] == ca.DM(list(x0)))
    opti.subject_to(X[:, M] == ca.DM(list(x1)))
    if planned is not None:
        Pv = opti.variable(3 * n, M + 1)         # rows p_1..p_n, p_dot_1.., p_ddot_1..
        W = opti.variable(n, M)                 # p_dddot per interval
        P0, P1, P2 = Pv[:n, :], Pv[n:2 * n, :], Pv[2 * n:, :]
        opti.subject_to(P0[:, 1:] == P0[:, :-1] + dt * P1[:, :-1] + dt**2 / 2 * P2[:, :-1]
                        + dt**3 / 6 * W)
        opti.subject_to(P1[:, 1:] == P1[:, :-1] + dt * P2[:, :-1] + dt**2 / 2 * W)
        opti.subject_to(P2[:, 1:] == P2[:, :-1] + dt * W)
        opti.subject_to(opti.bounded(float(planned[0]), P0, float(planned[1])))
        XS, US = ca.vertcat(X, Pv), ca.vertcat(U, W)
    else:
        XS, US = X, U
    sig_map = sig.map(M)
    for cols, us in ((slice(0, M), US), (slice(1, M + 1), US)):
        vals = sig_map(XS[:, cols], us)
        opti.subject_to(opti.bounded(-ca.repmat(ca.DM(lim), 1, M), vals,
                                     ca.repmat(ca.DM(lim), 1, M)))
    opti.subject_to(T >= 1e-3)
    opti.minimize(T)
    iopts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
             "ipopt.max_iter": 3000, "ipopt.tol": 1e-10}
    tt = np.linspace(0, 1, M + 1)
    if start_from is None:
        # feasible-ish smooth initial guess: septic smoothstep over T_guess
        P = np.polynomial.Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
        opti.set_initial(T, T_guess)
        opti.set_initial(X, np.vstack([P.deriv(k)(tt) / T_guess**k if k else P(tt)
                                       for k in range(4)]))
        opti.set_initial(U, P.deriv(4)(tt[:-1] + 0.5 / M) / T_guess**4)
        if planned is not None:
            opti.set_initial(P0, np.repeat([[float(p)] for _, _, p in pairs], M + 1, 1))
            opti.set_initial(Pv[n:, :], 0.0)
            opti.set_initial(W, 0.0)
    else:
        # the plan's s(t) (its third and fourth derivatives by differences at 20 kHz),
        # and IPOPT kept near it: a warm start with a small barrier parameter
        tr = start_from.sample(20000.0)
        s3 = np.gradient(tr.s_ddot, tr.t, edge_order=2)
        s4 = np.gradient(s3, tr.t, edge_order=2)
        tn = tt * start_from.duration
        opti.set_initial(T, start_from.duration)
        opti.set_initial(X, np.vstack([np.interp(tn, tr.t, v)
                                       for v in (tr.s, tr.s_dot, tr.s_ddot, s3)]))
        opti.set_initial(U, np.interp(tn[:-1] + 0.5 * tn[1], tr.t, s4))
        if planned is not None:
            # p(t) of the plan's schedule at its s(t), p's time derivatives by differences
            for j, spj in enumerate(start_from.robot.springs):
                p = np.asarray(spj.schedule(tr.s), float)
                p1 = np.gradient(p, tr.t, edge_order=2)
                p2 = np.gradient(p1, tr.t, edge_order=2)
                p3 = np.gradient(p2, tr.t, edge_order=2)
                for r, v in enumerate((p, p1, p2)):
                    opti.set_initial(Pv[r * n + j, :], np.interp(tn, tr.t, v))
                opti.set_initial(W[j, :], np.interp(tn[:-1] + 0.5 * tn[1], tr.t, p3))
        iopts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                      "ipopt.bound_push": 1e-8, "ipopt.bound_frac": 1e-8})
    opti.solver("ipopt", iopts)
    sol = opti.solve()
    return float(sol.value(T))


def _toppra_path(path):
    """The flextopp path itself as a toppra geometric path (its own derivatives)."""
    from toppra.interpolator import AbstractGeometricPath

    class Exact(AbstractGeometricPath):
        def __call__(self, ss, order=0):
            ss = np.atleast_1d(np.asarray(ss, dtype=float))
            return np.asarray(path(np.clip(ss, 0.0, 1.0), order))

        @property
        def dof(self):
            return path.n

        @property
        def path_interval(self):
            return np.array([0.0, 1.0])

        @property
        def waypoints(self):
            return None

    return Exact()


def toppra_r(robot, path, bounds, gridpoints: int, sd_start: float = 0.0,
             sd_end: float = 0.0, exact: bool = False) -> float:
    """Method R by toppra on ``gridpoints`` + 1 points, from path speed ``sd_start`` to
    ``sd_end`` (toppra's own boundary velocities; rest to rest by default).  ``exact``:
    toppra evaluates the flextopp path itself; otherwise its cubic spline through 11
    samples of it (the same path for the straight reference paths)."""
    import pinocchio as pin
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint
    ta.setup_logging("WARNING")
    s = np.linspace(0, 1, 11)
    tpath = _toppra_path(path) if exact else ta.SplineInterpolator(s, path(s))
    data = robot.model.createData()
    Bm = robot.motor_inertia

    def invdyn(q, qd, qdd):
        return pin.rnea(robot.model, data, q, qd, qdd) + Bm * qdd

    v, a, t = bounds.link_velocity, bounds.link_acceleration, bounds.motor_torque
    cons = [constraint.JointVelocityConstraint(np.column_stack([v.lower, v.upper])),
            constraint.JointAccelerationConstraint(np.column_stack([a.lower, a.upper])),
            constraint.JointTorqueConstraint(invdyn, np.column_stack([t.lower, t.upper]),
                                             np.zeros(robot.n))]
    inst = algo.TOPPRA(cons, tpath, gridpoints=np.linspace(0, 1, gridpoints + 1),
                       parametrizer="ParametrizeConstAccel")
    return float(inst.compute_trajectory(sd_start, sd_end).duration)


def link_motion_in_time(robot, path, s, s1, s2, s3, s4) -> dict:
    """q and its time derivatives up to the fourth along s(t) (chain rule on the path), the
    elastic torque RNEA(q, q_dot, q_ddot) and its rate from Pinocchio's analytic RNEA
    derivatives; the arguments are s and its first four time derivatives."""
    import pinocchio as pin
    jet = [path(s, k) for k in range(5)]
    c1, c2, c3, c4 = (np.asarray(x, float)[:, None] for x in (s1, s2, s3, s4))
    q = jet[0]
    qd = jet[1] * c1
    qdd = jet[2] * c1**2 + jet[1] * c2
    qddd = jet[3] * c1**3 + 3 * jet[2] * c1 * c2 + jet[1] * c3
    qdddd = (jet[4] * c1**4 + 6 * jet[3] * c1**2 * c2 + jet[2] * (3 * c2**2 + 4 * c1 * c3)
             + jet[1] * c4)
    model, data = robot.model, robot.model.createData()
    tau = np.array([pin.rnea(model, data, *x) for x in zip(q, qd, qdd)])
    taud = []
    for x in zip(q, qd, qdd, qddd):
        pin.computeRNEADerivatives(model, data, x[0], x[1], x[2])
        taud.append(data.dtau_dq @ x[1] + data.dtau_dv @ x[2] + data.M @ x[3])
    return dict(q=q, qd=qd, qdd=qdd, qddd=qddd, qdddd=qdddd, tau=tau, taud=np.array(taud))


def time_domain_signals(plan, rate: float = 20000.0) -> dict:
    """Every boundable signal of a plan, recomputed in time from its sampled s(t), s'(t),
    s''(t) only (:func:`link_motion_in_time`, central differences in time for the third and
    fourth derivatives of s and for d^2 tau_e / dt^2).  Uses nothing of flextopp's signal
    formulas."""
    tr = plan.sample(rate)
    s, s1, s2 = tr.s, tr.s_dot, tr.s_ddot
    t = tr.t                                   # uniform but for a shorter last step
    s3 = np.gradient(s2, t, edge_order=2)
    s4 = np.gradient(s3, t, edge_order=2)
    m = link_motion_in_time(plan.robot, plan.path.base, s, s1, s2, s3, s4)
    q, qd, qdd, qddd, qdddd, tau = (m[k] for k in ("q", "qd", "qdd", "qddd", "qdddd", "tau"))
    taud = m["taud"]
    robot = plan.robot
    taudd = np.gradient(taud, t, axis=0, edge_order=2)
    K, B = robot.stiffness, robot.motor_inertia
    if robot.linear_springs:
        thdd = qdd + taudd / K
        return {"link_velocity": qd, "link_acceleration": qdd, "link_jerk": qddd,
                "link_snap": qdddd,
                "motor_angle": q + tau / K, "motor_velocity": qd + taud / K,
                "motor_torque": B * thdd + tau, "elastic_torque": tau,
                "elastic_deflection": -tau / K, "rigid_torque": tau + B * qdd, "s": s}
    # nonlinear springs: the deflection from the spring's inverse, theta_dot by the chain
    # rule with Pinocchio's d tau / dt, theta_ddot by central differences of theta_dot
    h = np.stack([sp.inverse(tau[:, i]) for i, sp in enumerate(robot.springs)], axis=1)
    h1 = np.stack([sp.jet(tau[:, i], 1)[1] for i, sp in enumerate(robot.springs)], axis=1)
    thd = qd + h1 * taud
    pre = np.zeros_like(q)          # each pair's preset p(s(t)), its rate in time
    pre_d = np.zeros_like(q)
    for i, sp in enumerate(robot.springs):
        sched = getattr(sp, "schedule", None)
        if getattr(sp, "preset", None) is not None:
            pre[:, i] = sp.preset
        if sched is None:
            continue
        # theta_eq - q = x(tau, p) = asinh(tau / (2 k cosh(a p))) / a written out, its rate
        # x_tau tau_dot + x_p p_dot with p_dot = p'(s) s_dot (a scipy spline of the table,
        # independent of the plan's own forms)
        from scipy.interpolate import CubicSpline
        spl = CubicSpline(np.array(sched.s), np.array(sched.p))
        k, a = sp.spring.gain, sp.spring.rate
        p, pd_ = spl(s), spl(s, 1) * s1
        c = 2 * k * np.cosh(a * p)
        z = tau[:, i] / c
        h[:, i] = np.arcsinh(z) / a
        x_tau = 1 / (a * c * np.sqrt(1 + z * z))
        x_p = -z * np.tanh(a * p) / np.sqrt(1 + z * z)
        thd[:, i] = qd[:, i] + x_tau * taud[:, i] + x_p * pd_
        pre[:, i], pre_d[:, i] = p, pd_
    thdd = np.gradient(thd, t, axis=0, edge_order=2)
    if robot.has_pairs:
        # a motor per column: theta_i = theta_eq + side p, torque B theta_i'' plus its own
        # spring's torque phi(theta_i - q)
        cols, sides = robot.motor_joints, robot.motor_sides
        off = pre[:, cols] * sides
        thd = thd[:, cols] + pre_d[:, cols] * sides
        thdd = np.gradient(thd, t, axis=0, edge_order=2)
        th = (q + h)[:, cols] + off
        x = th - q[:, cols]
        own = np.stack([robot.springs[j].spring.psi(x[:, c]) if sd else tau[:, j]
                        for c, (j, sd) in enumerate(zip(cols, sides))], axis=1)
        return {"link_velocity": qd, "link_acceleration": qdd, "link_jerk": qddd,
                "link_snap": qdddd, "motor_angle": th, "motor_velocity": thd,
                "motor_acceleration": thdd,
                "motor_torque": B[cols] * thdd + own, "elastic_torque": tau,
                "elastic_deflection": -x, "rigid_torque": tau + B * qdd, "s": s}
    return {"link_velocity": qd, "link_acceleration": qdd, "link_jerk": qddd,
            "link_snap": qdddd, "motor_angle": q + h, "motor_velocity": thd,
            "motor_acceleration": thdd, "motor_torque": B * thdd + tau,
            "elastic_torque": tau, "elastic_deflection": -h,
            "rigid_torque": tau + B * qdd, "s": s}
