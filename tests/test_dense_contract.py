"""The dense contract: an optimal plan's dense peaks are within 1 + dense_tolerance of every
bound of its method (default 1e-3), checked against a sampling 400 times finer than the
plan's own, and its T does not undercut a converged reference."""

import numpy as np
import pytest

import flextopp as ft
from flextopp.trajectory import signals_at
from flextopp.verify import normalised
from oracles import toppra_r


def fine_peak(p, per_interval=400):
    """The worst constrained |x|/bound on per_interval points per grid interval, from the
    continuous b(u) (the plan's verification samples 6 to 24 and locates the maxima)."""
    uf = np.linspace(0, 1, p.grid * per_interval + 1)
    vf, sf = signals_at(p.b, p.robot, p.path, uf)[0], p.path.phi(uf)
    return max(float(normalised(vf[q.value], *p.bounds.get(q).at(sf)).max())
               for q in p.constrained)


#: the plan's own check locates a peak to ~1e-6 of the bound (parabola vertices, the
#: 3-point stencil: tests/test_layers.py); a sampling 400x finer misses a peak by at most
#: h^2 |f''| / 8 ~ 1e-6 of it
CHECK_ACCURACY = 5e-6


@pytest.mark.parametrize("tol", [1e-3, 1e-4, 1e-5])
@pytest.mark.parametrize("name, method", [("qb-2dof", "r"), ("qb-2dof", "ed"),
                                          ("qb-2dof-vertical", "ed")])
def test_optimal_plans_hold_their_dense_tolerance(get_case, name, method, tol):
    c = get_case(name)
    p = ft.plan(c.robot, c.path, c.bounds, method,
                options=ft.PlanOptions(grid=100, dense_tolerance=tol, accuracy=False))
    assert p.status is ft.Status.OPTIMAL, p.message
    assert p.verification.worst_constrained[1] <= 1 + tol
    assert fine_peak(p) <= 1 + tol + CHECK_ACCURACY


def test_dense_tolerance_is_validated_and_read_from_case_files(tmp_path):
    for bad in (1e-6, 0.1, 0.0, "x", True):
        with pytest.raises(ft.InvalidInputError) as e:
            ft.PlanOptions(dense_tolerance=bad).validated()
        assert e.value.field == "dense_tolerance"
    f = tmp_path / "c.toml"
    f.write_text("[robot]\nbuiltin = 'qb-2dof'\n[plan]\ndense_tolerance = 1e-4\n")
    assert ft.load_case_file(f).options.dense_tolerance == 1e-4


def test_a_plan_above_its_tolerance_is_bound_exceeded_and_says_by_how_much(get_case):
    c = get_case("qb-2dof")
    p = ft.plan(c.robot, c.path, c.bounds, "ed",
                options=ft.PlanOptions(grid=20, refinements=0, accuracy=False))
    peak = p.verification.worst_constrained[1]
    assert peak > 1.001 and p.status is ft.Status.BOUND_EXCEEDED
    assert "> 1 + 0.001" in p.message
    # the same plan within a looser contract is optimal, its peaks unchanged
    q = ft.plan(c.robot, c.path, c.bounds, "ed",
                options=ft.PlanOptions(grid=20, refinements=0, accuracy=False,
                                       dense_tolerance=0.01))
    assert q.status is ft.Status.OPTIMAL
    assert q.verification.worst_constrained[1] == pytest.approx(peak, rel=1e-12)


#: T of R at N = 150 against toppra on the same (straight) path at 4000 and 8000 intervals,
#: Richardson-extrapolated (first order): flextopp's T may lie above the optimum by its
#: discretisation error (<= 3e-4 at N = 150, tests/tolerances.T_REL) but not below it by
#: more than the contract allows the bounds to be exceeded (a peak of 1 + 1e-3 on an
#: acceleration-limited stretch buys at most 0.5e-3 of its time) plus toppra's residual
#: (~1e-5): 6e-4.  Before the contract was 1e-3, T undercut the optimum by 0.09-0.23 %.
T_UNDERCUT = 6e-4


@pytest.mark.parametrize("name", ["qb-2dof", "qb-2dof-vertical"])
def test_r_does_not_undercut_the_converged_optimum(get_case, name):
    c = get_case(name)
    p = ft.plan(c.robot, c.path, c.bounds, "r", options=ft.PlanOptions(grid=150,
                                                                     accuracy=False))
    assert p.status is ft.Status.OPTIMAL
    t4, t8 = (toppra_r(c.robot, c.path, c.bounds, n, exact=True) for n in (4000, 8000))
    ref = 2 * t8 - t4
    assert p.duration >= ref * (1 - T_UNDERCUT), (p.duration, ref)
    assert p.duration <= ref * (1 + 3e-4)


@pytest.mark.parametrize("name, method", [("qb-2dof", "r"), ("qb-2dof", "ed"),
                                          ("qbmove-2dof", "ed")])
def test_a_reported_quantitys_peak_is_located_at_its_largest_maxima_only(get_plan, name,
                                                                         method, monkeypatch):
    # R's motor torque and ED's jerk and snap are reported, not constrained, and exceed
    # their bounds all along the path: only their local maxima within TOP_SHARE of the
    # largest are located.  The same plan verified with every local maximum above NEAR
    # located: every peak the same (the largest is among the located ones in both), with
    # fewer points
    from flextopp import verify
    p = get_plan(name, method)
    mine = verify.verify_plan(p)
    every = verify._vertices
    monkeypatch.setattr(verify, "_vertices", lambda u, r, top_only=False: every(u, r))
    full = verify.verify_plan(p)
    assert mine.points < full.points
    # (the same located vertex and its fresh dynamics in both: equal but for the order of
    # the points' projection, round-off)
    for key, peak in full.peaks.items():
        np.testing.assert_allclose(mine.peaks[key], peak, rtol=1e-12, err_msg=key)
