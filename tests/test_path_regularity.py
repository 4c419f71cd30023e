"""The singularity check finds what it names: q'(s) vanishing (a cusp, an out-and-back),
never a tight regular turn; the verdict does not depend on the grid, and the accuracy
estimate's second grid never turns a plan into an error."""

import numpy as np
import pytest

import flextopp as ft
import flextopp.planner as planner
from flextopp.transcription import transcribe
from flextopp.transcription.screening import check_path
from oracles import toppra_r
from tolerances import T_REL_TOPPRA_CURVED

#: a tight turn of a regular path (min |q'| = 0.22 of 149), refused before as "singular
#: near s = 0.9558"
TIGHT_TURN = np.array([[-0.5522, -0.5217], [-0.1252, 0.0887], [0.1289, 0.255],
                       [0.2522, 0.1178], [0.2872, -0.1818], [0.2762, -0.5031],
                       [0.2614, -0.7052], [0.2851, -0.6471], [0.3897, -0.1882]])

#: the brute-force reference: |q'| on this many points
BRUTE_POINTS = 200_001


def brute_speed(path):
    s = np.linspace(0.0, 1.0, BRUTE_POINTS)
    return s, np.linalg.norm(path(s, 1), axis=1)


@pytest.mark.parametrize("N", [8, 75, 150, 1000])
def test_tight_regular_turn_is_accepted_on_every_grid(get_case, N):
    c = get_case("qb-2dof")
    path = ft.SplinePath(TIGHT_TURN)
    _, speed = brute_speed(path)
    assert speed.min() > 1e-3 * speed.max()          # regular: the premise of the test
    check_path(c.robot, path, N)                     # no PathError


def test_tight_regular_turn_plans_r_as_toppra_does(get_case):
    c = get_case("qb-2dof")
    path = ft.SplinePath(TIGHT_TURN)
    p = ft.plan(c.robot, path, c.bounds, "r", options=ft.PlanOptions(grid=1200,
                                                                     accuracy=False))
    assert p.status is ft.Status.OPTIMAL, p.message
    t8, t16 = (toppra_r(c.robot, path, c.bounds, n, exact=True) for n in (8000, 16000))
    ref = 2.0 * t16 - t8                            # first-order Richardson extrapolation
    assert p.duration == pytest.approx(ref, rel=T_REL_TOPPRA_CURVED)


def test_tight_turn_plans_with_its_accuracy_estimate(get_case):
    """The half grid (N = 75) sees the same path: the plan keeps its error estimate."""
    c = get_case("qb-2dof")
    p = ft.plan(c.robot, ft.SplinePath(TIGHT_TURN), c.bounds, "ic")
    assert p.status is ft.Status.OPTIMAL, p.message
    assert p.duration_error is not None and p.duration_error_note is None


def test_a_failing_second_grid_leaves_the_plan_with_an_unknown_estimate(get_case,
                                                                        monkeypatch):
    c = get_case("qb-2dof")

    def fails(*args, **kwargs):
        raise ft.PathError("path", "refused on the second grid")

    monkeypatch.setattr(planner, "_coarse_duration", fails)
    p = ft.plan(c.robot, c.path, c.bounds, "r")
    assert p.status is ft.Status.OPTIMAL
    assert p.duration_error is None
    assert "refused on the second grid" in p.duration_error_note
    assert "error estimate unknown" in p.summary()


#: paths of the campaign: degree-7 splines through 9 waypoints drawn uniformly within
#: +-0.5 rad of the robot's reference start; about one in ten turns by more than 90 degrees
#: between two of 1,200 samples (what the check refused before)
CAMPAIGN = 240


def test_random_campaign_rejects_no_regular_path(get_case):
    """None of the seeded random paths whose smallest |q'| on a 200,001-point grid is
    >= 1e-3 of its largest is refused; every refusal names a point where |q'| is below
    that."""
    rng = np.random.default_rng(2112)
    names = ["qb-2dof", "qb-2dof-vertical", "panda-sea"]
    tight = refused = 0
    for k in range(CAMPAIGN):
        c = get_case(names[k % 3])
        q0 = c.path(np.array([0.0]))[0]
        path = ft.SplinePath(q0[None] + rng.uniform(-0.5, 0.5, size=(9, c.robot.n)))
        s, speed = brute_speed(path)
        d = path(np.linspace(0, 1, 1201), 1)
        tight += bool(np.any(np.einsum("ij,ij->i", d[:-1], d[1:]) < 0))
        try:
            check_path(c.robot, path, 150, joint_limits=False)
        except ft.PathError as e:
            refused += 1
            near = np.abs(s - e.value) < 1e-3
            assert speed[near].min() < 1e-3 * speed.max(), (k, str(e))
    # the campaign holds the turns refused before (measured 23), and few near-cusps (3)
    assert tight >= 15, tight
    assert refused <= 5, refused


@pytest.mark.parametrize("N", [75, 150])
def test_out_and_back_path_is_rejected_where_q_prime_vanishes(get_case, N):
    c = get_case("qb-2dof")
    out = np.linspace(0.0, 1.0, 5)[:, None] * np.array([[0.6, 0.4]])
    path = ft.SplinePath(np.vstack([out, out[-2::-1]]))     # 9 waypoints, out and back
    s, speed = brute_speed(path)
    with pytest.raises(ft.PathError) as e:
        transcribe(c.robot, path, c.bounds, "r", options=ft.PlanOptions(grid=N))
    assert "singular near s =" in str(e.value) and "reverses" in str(e.value)
    # the point named is a zero of q' (the brute-force grid's local minimum there)
    near = np.abs(s - e.value.value) < 1e-3
    assert speed[near].min() < 1e-4 * speed.max()
    # and it is the first along the path: q' vanishes nowhere before it
    assert speed[s < e.value.value - 1e-3].min() > 1e-3 * speed.max()


def test_cusp_of_a_straight_out_and_back_is_found_between_samples(get_case):
    """q(s) = (1 - (2s - 1)^2) d: q' = 0 only at s = 0.5 (between the 2048 samples when
    shifted by an irrational amount)."""
    c = get_case("qb-2dof")
    d = np.array([0.6, 0.4])
    x0 = 0.5 + np.sqrt(2) * 1e-4

    class Cusp:
        n = 2

        def __call__(self, s, order=0):
            s = np.atleast_1d(np.asarray(s, dtype=float))
            f = [1 - ((s - x0) / x0) ** 2, -2 * (s - x0) / x0 ** 2,
                 np.full_like(s, -2 / x0 ** 2)] + [np.zeros_like(s)] * 3
            return f[order][:, None] * d[None, :]

    with pytest.raises(ft.PathError) as e:
        check_path(c.robot, Cusp(), 150)
    assert abs(e.value.value - x0) < 1e-9
