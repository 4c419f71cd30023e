"""User and Cartesian constraints (ft.Constraint): planned against toppra with the equivalent
second-order constraint on a Cartesian line of the Panda's hand, their sampled values
against finite differences of the hand's position by Pinocchio's forward kinematics, a user
constraint against the built-in bound it restates, IPOPT against the banded solver, the
kinetic-energy example against Pinocchio's own energy, and their errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import flextopp as ft
from oracles import _toppra_path

WORLD = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.fixture(scope="module")
def line():
    """The panda-sea robot, a straight 0.32 m line of its hand (IK) and link bounds."""
    c = ft.load_case("panda-sea")
    q0 = c.path(np.array([0.0]))[0]
    data = c.robot.model.createData()
    fid = c.robot.model.getFrameId("panda_hand")
    pin.framesForwardKinematics(c.robot.model, data, q0)
    p0 = data.oMf[fid].translation.copy()
    pts = [p0 + np.array([0.0, 0.3, 0.1]) * k for k in np.linspace(0, 1, 9)]
    path = ft.CartesianPath(c.robot, "panda_hand", points=pts, q_init=q0)
    b = ft.Bounds(link_velocity=c.bounds.link_velocity,
                  link_acceleration=c.bounds.link_acceleration)
    return c.robot, path, b


def _toppra(robot, path, b, extra, gridpoints):
    """toppra's T with the joint velocity and acceleration bounds and ``extra``."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint
    ta.setup_logging("WARNING")
    v, a = b.link_velocity, b.link_acceleration
    cons = [constraint.JointVelocityConstraint(np.column_stack([v.lower, v.upper])),
            constraint.JointAccelerationConstraint(np.column_stack([a.lower, a.upper])),
            extra]
    inst = algo.TOPPRA(cons, _toppra_path(path), gridpoints=np.linspace(0, 1, gridpoints + 1),
                       parametrizer="ParametrizeConstAccel")
    return float(inst.compute_trajectory(0.0, 0.0).duration)


def _hand(robot):
    model = robot.model
    return model, model.createData(), model.getFrameId("panda_hand")


def test_cartesian_speed_plans_as_toppra(line):
    # toppra with the speed limit as its second-order constraint ||J qd||^2 <= v^2 (a = 0,
    # b = ||J q'||^2, c = 0), on the same path (it evaluates the flextopp path itself), at
    # 2000 and 4000 grid points (converged to 1.4e-5 relative: their difference)
    import toppra.constraint as constraint
    robot, path, b = line
    vmax = 0.25
    model, data, fid = _hand(robot)

    def speed2(q, qd, qdd):
        pin.forwardKinematics(model, data, q, qd)
        v = pin.getFrameVelocity(model, data, fid, WORLD).linear
        return np.array([v @ v])

    extra = constraint.SecondOrderConstraint(
        speed2, lambda q: np.array([[1.0]]), lambda q: np.array([vmax ** 2]), robot.n,
        discretization_scheme=constraint.DiscretizationType.Collocation)
    t2, t4 = (_toppra(robot, path, b, extra, n) for n in (2000, 4000))
    p = ft.plan(robot, path, b, "r", constraints=[ft.Constraint.cartesian_speed("panda_hand",
                                                                                vmax)])
    assert p.ok
    assert abs(t4 - t2) < 1e-4 * t4
    # the contract: within 0.1 % of toppra (measured +9e-5 at flextopp's N = 150);
    # and flextopp's own error estimate covers the difference
    assert abs(p.duration - t4) < 1e-3 * t4
    assert abs(p.duration - t4) <= p.duration_error + abs(t4 - t2)
    # the limit binds: without it the line takes half the time
    assert ft.plan(robot, path, b, "r").duration < 0.6 * p.duration
    assert p.verification.peak("cartesian_speed_panda_hand") == pytest.approx(1.0, abs=1e-3)


def test_cartesian_acceleration_plans_as_toppra(line):
    # per world axis, toppra's inverse dynamics the classical acceleration of the hand
    # (linear in qdd, quadratic in qd), F = [I; -I], g = a_max; its collocation converges
    # from below (T 1.22456, 1.22466 at 2000, 4000 points: limit ~1.22475)
    import toppra.constraint as constraint
    robot, path, b = line
    amax = 0.8
    model, data, fid = _hand(robot)

    def acc(q, qd, qdd):
        pin.forwardKinematics(model, data, q, qd, qdd)
        return pin.getFrameClassicalAcceleration(model, data, fid, WORLD).linear.copy()

    F = np.vstack([np.eye(3), -np.eye(3)])
    extra = constraint.SecondOrderConstraint(
        acc, lambda q: F, lambda q: np.full(6, amax), robot.n,
        discretization_scheme=constraint.DiscretizationType.Collocation)
    t4 = _toppra(robot, path, b, extra, 4000)
    con = ft.Constraint.cartesian_acceleration("panda_hand", amax)
    p = ft.plan(robot, path, b, "r", constraints=[con])
    assert p.ok and abs(p.duration - t4) < 1e-3 * t4
    assert p.verification.peak(con.name) == pytest.approx(1.0, abs=1e-3)


def test_sampled_cartesian_signals_are_the_hands_motion(line):
    # the sampled speed and acceleration of the hand against central differences of its
    # position by forward kinematics at q(t +- h) (h = 1e-4 s: the speed to O(h^2 v''') ~ 1e-8
    # relative, the acceleration to ~1e-6 m/s^2 with round-off 1e-16 / h^2 ~ 1e-8)
    robot, path, b = line
    cons = [ft.Constraint.cartesian_speed("panda_hand", 0.3),
            ft.Constraint.cartesian_acceleration("panda_hand", 1.0),
            ft.Constraint.cartesian_angular_speed("panda_hand", 2.0)]
    p = ft.plan(robot, path, b, "r", constraints=cons, options=ft.PlanOptions(accuracy=False))
    model, data, fid = _hand(robot)
    t = np.linspace(0.05, p.duration - 0.05, 9)
    h = 1e-4

    def pose(tt):
        out = []
        for q in p.at_time(tt).q:
            pin.framesForwardKinematics(model, data, q)
            out.append(data.oMf[fid].copy())
        return out

    mid, fwd, bwd = pose(t), pose(t + h), pose(t - h)
    x = np.array([m.translation for m in mid])
    xf, xb = (np.array([m.translation for m in ms]) for ms in (fwd, bwd))
    v_fd = (xf - xb) / (2 * h)
    a_fd = (xf - 2 * x + xb) / h ** 2
    # angular velocity in the world: log of R(t+h) R(t-h)^T / 2h
    w_fd = np.array([pin.log3(f.rotation @ bk.rotation.T) / (2 * h) for f, bk in zip(fwd, bwd)])
    got = p.evaluate(t, [c.name for c in cons])
    np.testing.assert_allclose(got[cons[0].name][:, 0], np.linalg.norm(v_fd, axis=1),
                               rtol=1e-6)
    np.testing.assert_allclose(got[cons[1].name], a_fd, rtol=0, atol=1e-5)
    np.testing.assert_allclose(got[cons[2].name][:, 0], np.linalg.norm(w_fd, axis=1),
                               rtol=1e-6, atol=1e-9)
    # and exported: CSV columns per component, with units
    head = p.sample(100.0).headed_columns()
    assert f"{cons[1].name}:panda_hand.z [m/s^2]" in head
    assert f"{cons[0].name}:panda_hand [m/s]" in head


def test_user_constraint_restating_a_builtin_plans_the_same():
    # the link acceleration as a user's second-order constraint (A = I, B = 0, f = 0) and
    # the link velocity as a first-order one (A = I): the same rows as the built-in bounds,
    # so the same T to the solver's tolerance (1e-9)
    c = ft.load_case("qb-2dof")
    v, a = c.bounds.link_velocity, c.bounds.link_acceleration
    ref = ft.plan(c.robot, c.path, ft.Bounds(link_velocity=v, link_acceleration=a), "r")
    eye = lambda q: np.eye(2)          # noqa: E731
    acc = ft.Constraint.second_order("acc", A=eye, lower=a.lower, upper=a.upper)
    vel = ft.Constraint.first_order("vel", A=eye, lower=v.lower, upper=v.upper)
    both = ft.plan(c.robot, c.path, ft.Bounds(), "bounds", constraints=[acc, vel])
    mixed = ft.plan(c.robot, c.path, ft.Bounds(link_velocity=v), "bounds", constraints=[acc])
    for p in (both, mixed):
        assert p.ok and p.duration == pytest.approx(ref.duration, rel=1e-9)
    assert both.verification.constrained == ("acc", "vel")
    assert both.verification.peak("acc") == pytest.approx(
        ref.verification.peak("link_acceleration"), abs=1e-9)


def _energy(robot, E):
    model, data = robot.model, robot.model.createData()

    def half_m(q):
        M = pin.crba(model, data, q)
        return 0.5 * (np.triu(M) + np.triu(M, 1).T)[None]

    return ft.Constraint.second_order("kinetic_energy", A=lambda q: np.zeros((1, model.nv)),
                                      B=half_m, lower=[-E], upper=[E], unit="J")


def test_kinetic_energy_limit_holds_by_pinocchios_own_energy():
    # the example's bound no built-in covers: E = qd^T M qd / 2 <= 0.02 J on qb-2dof, its
    # energy recomputed by Pinocchio (computeKineticEnergy) at 2 kHz samples of the plan:
    # at most the dense contract above the bound, and reached (the bound is active)
    c = ft.load_case("qb-2dof")
    E = 0.02
    free = ft.plan(c.robot, c.path, c.bounds, "ed")
    p = ft.plan(c.robot, c.path, c.bounds, "ed", constraints=[_energy(c.robot, E)])
    assert p.ok and p.duration > free.duration
    model, data = c.robot.model, c.robot.model.createData()
    tr = p.sample(2000.0)
    e = np.array([pin.computeKineticEnergy(model, data, q, v)
                  for q, v in zip(tr.q, tr.signals["link_velocity"])])
    assert e.max() <= E * (1 + p.dense_tolerance)
    assert e.max() >= E * (1 - 2e-3)
    np.testing.assert_allclose(tr.signals["kinetic_energy"][:, 0], e, rtol=1e-7, atol=1e-12)
    assert json.loads(p.to_json())["constraints"][0]["unit"] == "J"


def test_user_constraint_by_ipopt_as_by_the_banded_solver():
    # a second solver on the same rows (the CasADi NLP): T within 1e-8
    c = ft.load_case("qb-2dof")
    con = _energy(c.robot, 0.02)
    a = ft.plan(c.robot, c.path, c.bounds, "ed", constraints=[con],
                options=ft.PlanOptions(accuracy=False))
    b = ft.plan(c.robot, c.path, c.bounds, "ed", constraints=[con],
                options=ft.PlanOptions(accuracy=False, solver="ipopt"))
    assert a.ok and b.ok and b.solver == "ipopt"
    assert b.duration == pytest.approx(a.duration, rel=1e-8)


def test_an_infeasible_user_constraint_is_named():
    # f(q) = 1 outside [-0.5, 0.5] at rest: infeasible before solving, by the user's name
    c = ft.load_case("qb-2dof")
    con = ft.Constraint.second_order("offset", A=lambda q: np.zeros((1, 2)),
                                     f=lambda q: np.array([1.0]), bound=0.5,
                                     labels=["my_row"])
    p = ft.plan(c.robot, c.path, c.bounds, "ed", constraints=[con])
    assert p.status is ft.Status.INFEASIBLE
    assert p.infeasibility.quantity == "offset" and p.infeasibility.joint == "my_row"
    assert "offset of my_row" in str(p.infeasibility)


def test_constraint_errors_name_what_is_wrong():
    c = ft.load_case("qb-2dof")
    with pytest.raises(ft.InvalidInputError, match="did you mean 'Tip'") as ei:
        ft.plan(c.robot, c.path, c.bounds, "r",
                constraints=[ft.Constraint.cartesian_speed("tip", 1.0)])
    assert ei.value.field == "constraints.cartesian_speed_tip.frame"
    bad = ft.Constraint.second_order("wrong", A=lambda q: np.zeros(3), bound=1.0)
    with pytest.raises(ft.InvalidInputError, match=r"expected an array of shape \(m, 2\)"):
        ft.plan(c.robot, c.path, c.bounds, "r", constraints=[bad])
    raising = ft.Constraint.second_order("raises", A=lambda q: 1 / 0, bound=1.0)
    with pytest.raises(ft.InvalidInputError, match="raised ZeroDivisionError") as ei:
        ft.plan(c.robot, c.path, c.bounds, "r", constraints=[raising])
    assert ei.value.field == "constraints.raises.A"
    ok = ft.Constraint.first_order("x", A=lambda q: np.eye(2), bound=1.0)
    with pytest.raises(ft.InvalidInputError, match="taken"):
        ft.plan(c.robot, c.path, c.bounds, "r", constraints=[ok, ok])
    taken = ft.Constraint.first_order("motor_torque", A=lambda q: np.eye(2), bound=1.0)
    with pytest.raises(ft.InvalidInputError, match="taken"):
        ft.plan(c.robot, c.path, c.bounds, "r", constraints=[taken])
    with pytest.raises(ft.InvalidInputError, match="one bound"):
        ft.Constraint.cartesian_speed("Tip", [1.0, 2.0])
    with pytest.raises(ft.InvalidInputError, match="x > 0"):
        ft.Constraint.cartesian_acceleration("Tip", -1.0)
    with pytest.raises(ft.InvalidInputError, match="symmetric bound, or lower and upper"):
        ft.Constraint.second_order("half", A=lambda q: np.eye(2), upper=[1.0, 1.0])
    with pytest.raises(ft.InvalidInputError, match="expected flextopp Constraint"):
        ft.plan(c.robot, c.path, c.bounds, "r", constraints=["speed"])


CASE = """
[robot]
builtin = "qb-2dof"

[plan]
method = "r"
grid = 60

[[cartesian]]
frame = "Tip"
speed = 0.2
acceleration = [1.0, 1.0, 1.0]

[[cartesian]]
frame = "{frame}"
angular_speed = 3.0
"""


def test_cartesian_bounds_from_a_case_file(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(CASE.format(frame="Tip"))
    r = subprocess.run([sys.executable, "-m", "flextopp", "plan", str(f), "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert {c["name"] for c in d["constraints"]} == {
        "cartesian_speed_Tip", "cartesian_acceleration_Tip", "cartesian_angular_speed_Tip"}
    assert max(d["peaks"][k] for k in ("cartesian_speed_Tip", "cartesian_angular_speed_Tip",
                                       "cartesian_acceleration_Tip")) == pytest.approx(1.0,
                                                                                      abs=1e-3)
    assert max(d["peaks"][k] for k in d["constrained"]) <= 1 + 1e-3
    f.write_text(CASE.format(frame="Tipp"))
    r = subprocess.run([sys.executable, "-m", "flextopp", "plan", str(f)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "cartesian.1.frame (line 15)" in r.stderr and "did you mean 'Tip'" in r.stderr


def test_segments_carry_the_constraints():
    # two segments with a stop between them, the Cartesian speed bounded in both: each
    # part holds it, the joined sampling carries it (and equals each part's own samples)
    c = ft.load_case("qb-2dof")
    q0, q1 = c.path(np.array([0.0]))[0], c.path(np.array([1.0]))[0]
    mid = 0.5 * (q0 + q1) + np.array([0.1, -0.1])
    con = ft.Constraint.cartesian_speed("Tip", 0.15)
    sp = ft.plan_segments(c.robot, [ft.StraightPath(q0, mid), ft.StraightPath(mid, q1)],
                          c.bounds, "ed", constraints=[con])
    assert sp.ok
    for part in sp.parts:
        assert part.verification.peak(con.name) == pytest.approx(1.0, abs=1e-3)
    tr = sp.sample(500.0)
    assert tr.signals[con.name].shape == (tr.t.size, 1)
    assert tr.signals[con.name].max() <= 0.15 * (1 + 1e-3)


def test_cartesian_table_errors_name_the_key():
    from flextopp.app.casefile import load_case_text
    base = '[robot]\nbuiltin = "qb-2dof"\n[[cartesian]]\nframe = "Tip"\n'
    with pytest.raises(ft.InvalidInputError, match=r"cartesian.sped \(line 5\): unknown key; "
                       r"did you mean 'speed'"):
        load_case_text(base + "sped = 0.2\n")
    with pytest.raises(ft.InvalidInputError, match=r"cartesian.speed \(line 5\): must be > 0"):
        load_case_text(base + "speed = -0.2\n")
    with pytest.raises(ft.InvalidInputError, match="needs speed, angular_speed or acceleration"):
        load_case_text(base)
    with pytest.raises(ft.InvalidInputError, match=r"cartesian.0.acceleration .*x > 0"):
        load_case_text(base + "acceleration = [1.0, 0.0, 1.0]\n")


def test_cartesian_constraints_pickle_and_enter_a_batch_case_id():
    # a case with Cartesian bounds goes to Dask workers pickled; its id depends on them
    import pickle

    from flextopp.app import batch as fb
    from flextopp.app.casefile import load_case_text
    base = '[robot]\nbuiltin = "qb-2dof"\n[plan]\ngrid = 30\n[[cartesian]]\nframe = "Tip"\n'
    a, b = (load_case_text(base + f"speed = {v}\n") for v in (0.2, 0.3))
    back = pickle.loads(pickle.dumps(a))
    assert back.constraints[0].spec() == a.constraints[0].spec()
    ids = [item.id for item in fb.prepare([a, b]).items]
    assert len(set(ids)) == 2


def test_a_moving_start_keeps_a_constraints_name_and_widening_keeps_its_bound():
    # a boundary state in motion re-bounds the rows at the end point: a user row keeps its
    # name and components there (3 components on a 2-joint robot), so an infeasibility
    # names it; a widened re-plan (Transcription.relaxed) is still verified against the
    # constraint's own bound
    from flextopp.transcription.problem import transcribe
    c = ft.load_case("qb-2dof")
    con = ft.Constraint.second_order("tip", A=lambda q: np.zeros((3, 2)),
                                     f=lambda q: np.array([0.0, 0.0, 6.0]), bound=[5.0] * 3)
    for start in (None, ft.PathState(0.05)):
        p = ft.plan(c.robot, c.path, c.bounds, "ed", constraints=[con], start=start,
                    options=ft.PlanOptions(grid=20, accuracy=False))
        assert p.status is ft.Status.INFEASIBLE
        assert (p.infeasibility.quantity, p.infeasibility.joint) == ("tip", "tip[2]")
    ok = ft.Constraint.cartesian_speed("Tip", 0.2)
    tr = transcribe(c.robot, c.path, c.bounds, "ed", constraints=[ok],
                    options=ft.PlanOptions(grid=20))
    wide = tr.relaxed(0.1)
    assert wide.path_constraints[0].bound.upper[0] == 0.2            # as given
    widened = [k for k in wide.constraints if isinstance(k, ft.Constraint)][0]
    assert widened.bound.upper[0] == pytest.approx(0.2 + 0.1 * 0.2)  # the rows' bound


def test_constraint_names_and_shapes_are_checked():
    c = ft.load_case("qb-2dof")
    for taken in ("theta", "tau_m", "q_dot"):      # the sampled columns' own names
        con = ft.Constraint.first_order(taken, A=lambda q: np.eye(2), bound=1.0)
        with pytest.raises(ft.InvalidInputError, match="taken"):
            ft.plan(c.robot, c.path, c.bounds, "r", constraints=[con])
    mismatched = ft.Constraint.second_order("mix", A=lambda q: np.zeros((3, 2)),
                                            B=lambda q: np.zeros((1, 2, 2)), bound=1.0,
                                            labels=["a", "b", "c"])
    with pytest.raises(ft.InvalidInputError, match="expected 3 components") as ei:
        ft.plan(c.robot, c.path, c.bounds, "r", constraints=[mismatched])
    assert ei.value.field == "constraints.mix.B"
    # one number stands for every labelled component
    three = ft.Constraint.second_order("three", A=lambda q: np.zeros((3, 2)), lower=-1.0,
                                       upper=1.0, labels=["a", "b", "c"])
    assert three.bound.upper.tolist() == [1.0, 1.0, 1.0]
