"""The stiffness preset planned with the motion (docs/formulation.md §7.3): the NLP of a
robot whose every joint is an antagonistic sinh pair, with the preset p(u) of each joint a
decision variable beside b(u), solved by IPOPT (CasADi, exact derivatives).

p(u) is a piecewise quartic (the same state layout and continuity rows as b(u), so p, p_u,
p_uu are continuous) on a uniform grid of ``knots`` intervals, coarser than b's: with as
many degrees of freedom as b(u) the NLP is degenerate (IPOPT took over 1000 iterations on
qbmove-2dof at N = 150 without converging; half as many converge in 40,
flextopp.preset.MIN_KNOTS).  Along the path, with c = cosh(a p), E~ = E / c and
x~ = asinh(E~ / (2 k)) / a (theta_eq - q), each motor sigma = +-1 of joint i has

    theta_s  = q + x~ + s p
    theta_s' = q' + h~'(E~) V~ + s p_u sqrt(b)
    theta_s''= q'' + h~'(E~) A~ + h~''(E~) V~^2 + s (p_uu b + p_u a1 / 2)
    tau_s    = B theta_s'' + E / 2 + s sinh(a p) k cosh(a x~)
    delta_s  = -x~ - s p

where V~, A~ are E~'s first two time derivatives by the chain rule (E~ = r E with
r = 1 / c a function of u through p).  Every row of the transcription that does not depend
on the springs is taken as it is (its coefficients constants of the NLP); the spring rows
are rebuilt here from the link's elastic torque and the bounds of the transcription's
rows.  Added: lo_p <= p <= hi_p and, if given, |p_dot| = |p_u| sqrt(b) <= the rate bound.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..core.constraints import CanonicalConstraint
from ..core.elastic import SpringForm, torque_rate_forms
from ..core.monomials import monomial_values
from ..core.quantities import LinearForm, Quantity, linear_form
from ..errors import InvalidInputError, SolverError
from ..model.pairs import AntagonisticPair
from ..model.robot import Robot
from ..model.springs import SinhSpring
from ..transcription.quartic import Grid, continuity_matrix, state_maps
from .base import B_MIN, SolveOutcome
from .ipopt import IPOPT_OUTCOMES

__all__ = ["PresetSolution", "PresetNLP", "check_planned_robot"]


def _dm(m: sp.spmatrix) -> ca.DM:
    m = sp.csc_matrix(m)
    return ca.DM(ca.Sparsity(m.shape[0], m.shape[1], m.indptr.tolist(), m.indices.tolist()),
                 m.data)


@dataclass(frozen=True)
class PresetSolution:
    """IPOPT's result: outcome, the b(u) states z, each joint's preset states on its grid
    (joints x its n_z),
    the objective T, iterations, seconds and IPOPT's message."""

    outcome: SolveOutcome
    z: np.ndarray
    pgrid: Grid                 #: the presets' grid (coarser than b's)
    zp: np.ndarray
    objective: float
    iterations: int
    seconds: float
    message: str


def check_planned_robot(robot: Robot) -> list[SinhSpring]:
    """Each joint's spring law k sinh(a x): a planned preset needs an antagonistic sinh pair
    on every joint (a typed error naming the first joint without one)."""
    laws = []
    for name, s in zip(robot.joint_names, robot.springs):
        if not (isinstance(s, AntagonisticPair) and isinstance(s.spring, SinhSpring)):
            raise InvalidInputError("robot.spring", "a planned preset needs an antagonistic "
                                    "sinh pair (law 'vsa') on every joint", joint=name,
                                    value=getattr(s, "kind", type(s).__name__))
        laws.append(s.spring)
    return laws


def _evaluate(C: np.ndarray, mono: list[Any], sqrt_b: bool, sig: Any) -> list[Any]:
    """Per column, the row C[:, i, :] . monomials (times sqrt(b) for a velocity level)."""
    out = []
    for i in range(C.shape[1]):
        v: Any = ca.DM.zeros(C.shape[0])
        for k in np.flatnonzero(np.any(C[:, i, :] != 0, axis=0)):
            v = v + ca.DM(C[:, i, k]) * mono[k]
        out.append(sig * v if sqrt_b else v)
    return out


class PresetNLP:
    """The NLP of one problem (built once: its exact derivatives take about a second);
    :meth:`solve` from any start on the same grid."""

    def __init__(self, robot: Robot, grid: Grid, u: np.ndarray, pd: Any,
                 canon: Sequence[CanonicalConstraint],
                 p_bounds: tuple[np.ndarray, np.ndarray], p_rate: np.ndarray | None,
                 knots: int = 16, max_iter: int = 3000, time_limit: float = 600.0) -> None:
        """Build the NLP (the module docstring) and its IPOPT solver; ``canon``: the
        transcription's rows at the points u (their spring rows only give the bounds;
        ``pd`` the projected dynamics there)."""
        self.grid, self.u, self.n = grid, u, robot.n
        laws = check_planned_robot(robot)
        n, E, nz = robot.n, u.size, grid.n_z
        # (MX: each node is a whole vector over the points, so that building the solver
        # and its exact Hessian takes 0.8-1.1 s on qbmove-2dof at N = 150, where scalar
        # SX nodes took 5.5-6.4 s; the same iterates: T equal to 1 ulp, the same iterations)
        z = ca.MX.sym("z", nz)
        sig = ca.MX.sym("sigma", E)
        pgrid = Grid.uniform(knots)
        npz = pgrid.n_z
        zp = ca.MX.sym("zp", npz * n)
        maps = [_dm(m) for m in state_maps(grid, u)]
        pmaps = [_dm(m) for m in state_maps(pgrid, u)]
        b, a1, a2, a3 = (ca.mtimes(m, z) for m in maps)
        mono = monomial_values([b, a1, a2, a3], ca.DM.ones(E))
        ug, wg = grid.gauss()
        bg = ca.mtimes(_dm(state_maps(grid, ug)[0]), z)
        f = ca.sum1(ca.DM(wg) / ca.sqrt(ca.fmax(bg, B_MIN)))
        cont = _dm(continuity_matrix(grid))
        g: list[Any] = [ca.mtimes(cont, z), sig * sig - b]
        lbg: list[np.ndarray] = [np.zeros(grid.N * 4 + E)]
        ubg: list[np.ndarray] = [np.zeros(grid.N * 4 + E)]
        P = []
        pcont = _dm(continuity_matrix(pgrid))
        for i in range(n):
            zi = zp[i * npz:(i + 1) * npz]
            g.append(ca.mtimes(pcont, zi)); lbg.append(np.zeros(pgrid.N * 4))
            ubg.append(np.zeros(pgrid.N * 4))
            P.append([ca.mtimes(pmaps[d], zi) for d in range(3)])      # p, p_u, p_uu
            # p flat at the ends (p_u = p_uu = p_uuu = 0): p - p(0) ~ u^4 ~ s there, so that
            # p(s) is smooth in the path's coordinate (the re-timing has s ~ u^4 at rest)
            ends = [d * (pgrid.N + 1) + e for d in (1, 2, 3) for e in (0, pgrid.N)]
            g.append(zi[ends]); lbg.append(np.zeros(6)); ubg.append(np.zeros(6))

        # the link's elastic torque E, E_u (V without sqrt(b)) and A per joint
        Ef, Vf, Af = torque_rate_forms(pd)
        Ev = _evaluate(Ef.coeffs, mono, False, sig)
        Eu = _evaluate(Vf.coeffs, mono, False, sig)
        Av = _evaluate(Af.coeffs, mono, False, sig)
        one, zero = np.ones(n), np.zeros(n)
        qv = _evaluate(linear_form(Quantity.LINK_VELOCITY, pd, one, zero).coeffs, mono, True, sig)
        qa = _evaluate(linear_form(Quantity.LINK_ACCELERATION, pd, one, zero).coeffs, mono,
                       False, sig)
        Bm = np.asarray(robot.motor_inertia, dtype=float)
        motor: dict[tuple[Quantity, int, int], Any] = {}
        for i, law in enumerate(laws):
            k, a = law.gain, law.rate
            p, pu, puu = P[i]
            c = ca.cosh(a * p)
            cu = a * ca.sinh(a * p) * pu
            cuu = a * a * c * pu ** 2 + a * ca.sinh(a * p) * puu
            r, ru, ruu = 1 / c, -cu / c ** 2, -cuu / c ** 2 + 2 * cu ** 2 / c ** 3
            Et = r * Ev[i]
            Vt = sig * (r * Eu[i] + ru * Ev[i])
            At = r * Av[i] + 2 * ru * b * Eu[i] + ruu * b * Ev[i] + ru * a1 * Ev[i] / 2
            g2 = 4 * k * k + Et * Et
            x = ca.asinh(Et / (2 * k)) / a
            h1 = 1 / (a * ca.sqrt(g2))
            h2 = -Et / (a * g2 * ca.sqrt(g2))
            for side in (1, -1):
                acc = qa[i] + h1 * At + h2 * Vt * Vt + side * (puu * b + pu * a1 / 2)
                motor[(Quantity.MOTOR_ANGLE, i, side)] = x + side * p      # (+ q: a constant)
                motor[(Quantity.ELASTIC_DEFLECTION, i, side)] = -x - side * p
                motor[(Quantity.MOTOR_VELOCITY, i, side)] = qv[i] + h1 * Vt + side * pu * sig
                motor[(Quantity.MOTOR_ACCELERATION, i, side)] = acc
                motor[(Quantity.MOTOR_TORQUE, i, side)] = (
                    Bm[i] * acc + Ev[i] / 2 + side * ca.sinh(a * p) * k * ca.cosh(a * x))
            lo, hi = p_bounds
            g.append(p); lbg.append(np.full(E, lo[i])); ubg.append(np.full(E, hi[i]))
            if p_rate is not None:
                g.append(pu * sig); lbg.append(np.full(E, -p_rate[i]))
                ubg.append(np.full(E, p_rate[i]))
        cols, sides = robot.motor_joints, robot.motor_sides
        for cc in canon:
            lower, upper = np.asarray(cc.lower, float), np.asarray(cc.upper, float)
            if isinstance(cc.form, SpringForm):
                for m, (j, sd) in enumerate(zip(cols, sides)):
                    lo_m, hi_m = lower[:, m], upper[:, m]
                    if not (np.isfinite(lo_m).any() or np.isfinite(hi_m).any()):
                        continue
                    row = motor[(cc.form.quantity, int(j), int(sd))]
                    if cc.form.quantity is Quantity.MOTOR_ANGLE:   # theta - q: bounds less q
                        lo_m, hi_m = lo_m - pd.q[:, j], hi_m - pd.q[:, j]
                    g.append(row); lbg.append(lo_m); ubg.append(hi_m)
                continue
            assert isinstance(cc.form, LinearForm)
            rows = _evaluate(cc.form.coeffs, mono, bool(cc.form.sqrt_b), sig)
            for m, row in enumerate(rows):
                if np.isfinite(lower[:, m]).any() or np.isfinite(upper[:, m]).any():
                    g.append(row); lbg.append(lower[:, m]); ubg.append(upper[:, m])
        g += [bg, b]
        lbg += [np.full(ug.size + E, B_MIN)]
        ubg += [np.full(ug.size + E, np.inf)]
        # the same IPOPT settings as the reference solver (solvers/ipopt.py)
        opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                                "ipopt.tol": 1e-9, "ipopt.acceptable_tol": 1e-7,
                                "ipopt.acceptable_iter": 3, "ipopt.max_iter": int(max_iter),
                                "ipopt.max_wall_time": float(time_limit),
                                "ipopt.mu_strategy": "adaptive", "ipopt.mu_oracle": "probing",
                                "ipopt.mumps_pivot_order": 2}
        self._solver = ca.nlpsol("flextopp_preset", "ipopt",
                                 {"x": ca.vertcat(z, sig, zp), "f": f, "g": ca.vertcat(*g)},
                                 opts)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        self._pgrid, self._nz, self._npz, self._E = pgrid, nz, npz, E

    def solve(self, z0: np.ndarray, p0: np.ndarray) -> PresetSolution:
        """Minimise T over b(u) and the presets p_i(u) from (z0, p0 constant per joint)."""
        grid, nz, npz, E, n = self.grid, self._nz, self._npz, self._E, self.n
        b0 = np.asarray(state_maps(grid, self.u)[0] @ z0)
        zp0 = np.zeros(npz * n)
        for i in range(n):
            zp0[i * npz: i * npz + self._pgrid.N + 1] = p0[i]
        x0 = np.concatenate([z0, np.sqrt(np.maximum(b0, B_MIN)), zp0])
        lbx = np.full(x0.size, -np.inf)
        lbx[nz:nz + E] = 0.0
        t0 = time.perf_counter()
        try:
            res = self._solver(x0=x0, lbg=self._lbg, ubg=self._ubg, lbx=lbx)
        except RuntimeError as exc:  # pragma: no cover - CasADi evaluation errors
            raise SolverError(f"IPOPT failed on the planned preset: {exc}") from exc
        st = self._solver.stats()
        msg = str(st.get("return_status", "unknown"))
        xs = np.asarray(res["x"]).ravel()
        return PresetSolution(IPOPT_OUTCOMES.get(msg, SolveOutcome.FAILURE), xs[:nz],
                              self._pgrid, xs[nz + E:].reshape(n, npz), float(res["f"]),
                              int(st.get("iter_count", -1)), time.perf_counter() - t0, msg)
