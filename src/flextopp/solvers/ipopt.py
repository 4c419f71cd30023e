"""The reference local NLP solver (CasADi + IPOPT, exact sparse derivatives).

The NLP is built once per *structure* (grid, and for each constraint its quantity kind and
which monomials it uses) and cached; the coefficient arrays of the canonical constraints are
NLP parameters, so re-solving with another robot, path or bound on the same structure costs
no rebuild.  All expressions are vectorised over the grid (no per-point Python loop).

Decision vector: x = (z, sigma) where z are the piecewise-quartic states of
:mod:`flextopp.transcription` and sigma = sqrt(b) at the evaluation points (lifted variable,
the paper's beta_7, with sigma^2 = b) so velocity-level bounds keep their sign.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..cache import BoundedCache
from ..core.constraints import CanonicalConstraint
from ..core.elastic import SpringForm
from ..core.monomials import monomial_values
from ..core.quantities import LinearForm
from ..errors import InvalidInputError, SolverError
from ..transcription.quartic import Grid, continuity_matrix, state_maps
from .base import B_MIN, LocalSolution, SolveOutcome

__all__ = ["IpoptSolver", "solver_for", "check_options"]

IPOPT_OUTCOMES = {
    "Solve_Succeeded": SolveOutcome.OPTIMAL,
    "Solved_To_Acceptable_Level": SolveOutcome.OPTIMAL,
    "Infeasible_Problem_Detected": SolveOutcome.INFEASIBLE,
    "Maximum_Iterations_Exceeded": SolveOutcome.ITERATION_LIMIT,
    "Maximum_CpuTime_Exceeded": SolveOutcome.TIME_LIMIT,
    "Maximum_WallTime_Exceeded": SolveOutcome.TIME_LIMIT,
}


def _to_dm(m: sp.spmatrix) -> ca.DM:
    m = sp.csc_matrix(m)
    return ca.DM(ca.Sparsity(m.shape[0], m.shape[1], m.indptr.tolist(), m.indices.tolist()),
                 m.data)


def _coeff_mask(coeffs: np.ndarray) -> tuple[int, ...]:
    used = np.any(coeffs != 0, axis=(0, 1))
    return tuple(int(k) for k in np.flatnonzero(used))


def _mask(c: CanonicalConstraint) -> tuple[int, ...]:
    assert isinstance(c.form, LinearForm)
    return _coeff_mask(c.form.coeffs)


def _signature(c: CanonicalConstraint) -> tuple:
    """The structure of a row set: (sqrt_b, n, mask) of a linear one; for a nonlinear
    spring's rows ("spring", n, ((sqrt_b, mask) of base, E, L1, L2 or None), springs,
    None or per column None or (pair, side) of a pair's motor torque)."""
    f = c.form
    if isinstance(f, SpringForm):
        inner = tuple(None if g is None else (bool(g.sqrt_b), _coeff_mask(g.coeffs))
                      for g in f.inner)
        zeroth = (None if f.zeroth is None else
                  tuple(None if z is None else (z.pair, z.side) for z in f.zeroth))
        return ("spring", f.width, inner, f.springs, zeroth)
    return (f.sqrt_b, f.coeffs.shape[1], _mask(c))


def _monomials_at(X: list[np.ndarray]) -> list[np.ndarray]:
    """The monomials of the states X = (b, a1, a2, a3) (arrays) in table order."""
    return monomial_values(X, np.ones_like(X[0]))


class IpoptSolver:
    """An IPOPT solver for one NLP structure; :meth:`solve` takes the numbers."""

    name = "ipopt"

    def __init__(self, grid: Grid, eval_u: np.ndarray,
                 signature: tuple[tuple[Any, ...], ...],
                 ipopt_options: dict | None = None) -> None:
        self.grid = grid
        self.eval_u = eval_u
        self.signature = signature
        E = eval_u.size
        nz = grid.n_z
        z = ca.SX.sym("z", nz)
        sig = ca.SX.sym("sigma", E)
        Eb, E1, E2, E3 = (_to_dm(m) for m in state_maps(grid, eval_u))
        b = ca.mtimes(Eb, z); a1 = ca.mtimes(E1, z); a2 = ca.mtimes(E2, z)
        a3 = ca.mtimes(E3, z)
        mono: list[Any] = monomial_values([b, a1, a2, a3], ca.DM.ones(E))
        ug, wg = grid.gauss()
        Gb = _to_dm(state_maps(grid, ug)[0])
        bg = ca.mtimes(Gb, z)
        # fmax keeps the objective finite at iterates where b dips below its floor
        f = ca.sum1(ca.DM(wg) / ca.sqrt(ca.fmax(bg, B_MIN)))
        params = []
        g = [ca.mtimes(_to_dm(continuity_matrix(grid)), z), sig * sig - b]
        self._n_eq = grid.N * 4 + E

        def linear(sqrt_b: bool, n: int, mask: tuple[int, ...]) -> list[Any]:
            """The n rows of one linear form, its coefficients a new parameter."""
            P = ca.SX.sym("P", E, n * len(mask))
            params.append(ca.vec(P))
            out = []
            for i in range(n):
                val: Any = ca.DM.zeros(E)
                for kk, k in enumerate(mask):
                    val = val + P[:, i * len(mask) + kk] * mono[k]
                out.append(sig * val if sqrt_b else val)
            return out

        # a nonlinear spring's rows: d = h(E) lifted (psi(d) = E, an equality), so that
        # h' = 1 / psi'(d), h'' = -psi''(d) / psi'(d)^3 (docs/formulation.md §7)
        lifted, spring_eq = [], []
        for entry in signature:
            if entry[0] != "spring":
                g.extend(linear(*entry))
                continue
            _, n, inner, springs, zeroth = entry
            forms = [None if spec is None else linear(spec[0], n, spec[1]) for spec in inner]
            W = ca.SX.sym("W", E, 3 * n)
            params.append(ca.vec(W))
            base, tor, L1, L2 = forms
            assert base is not None and tor is not None
            for i in range(n):
                sp = springs[i]
                if sp.inverse_expr(tor[i], 0) is not None:     # h written out (sinh, linear)
                    H = [sp.inverse_expr(tor[i], k) for k in range(3)]
                else:                                          # d = h(E) lifted
                    d = ca.SX.sym(f"d{i}", E)
                    lifted.append(d)
                    psi1 = sp.psi_expr(d, 1)
                    H = [d, 1 / psi1, -sp.psi_expr(d, 2) / psi1 ** 3]
                    spring_eq.append(sp.psi_expr(d, 0) - tor[i])
                # a pair's motor torque: phi(h(E) +- p) in the w0 term
                z0 = (H[0] if zeroth is None or zeroth[i] is None
                      else zeroth[i][0].motor_expr(H[0], zeroth[i][1]))
                row = base[i] + W[:, 3 * i] * z0
                if L1 is not None:
                    row = row + W[:, 3 * i + 1] * H[1] * L1[i]
                if L2 is not None:
                    row = row + W[:, 3 * i + 2] * H[2] * L2[i] * L2[i]
                g.append(row)
        g += [bg, b] + spring_eq
        self._n_bfloor = ug.size + E
        self._n_spring_eq = E * len(spring_eq)
        p = ca.vertcat(*params) if params else ca.SX.sym("p", 0)
        x = ca.vertcat(z, sig, *lifted)
        # MUMPS ordering AMF (2): on R at N = 1500 AMD's fill made one iteration ~6x dearer
        # (16 s vs 2.4 s a solve); at N = 150 the two are within the machine's noise
        # (docs/method.md section 7).  acceptable_iter 3: where IPOPT cannot reach tol (R at
        # N >= 600, primal infeasibility stuck near 3e-8 in round-off) it stops after 3
        # instead of 15 iterations at acceptable_tol; T unchanged to 9 digits.
        opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": 1e-9, "ipopt.acceptable_tol": 1e-7, "ipopt.acceptable_iter": 3,
                "ipopt.mumps_pivot_order": 2, "ipopt.mumps_permuting_scaling": 0,
                "ipopt.mumps_scaling": 0,
                "ipopt.max_iter": 1000, "ipopt.mu_strategy": "adaptive",
                "ipopt.mu_oracle": "probing"}
        if ipopt_options:
            opts.update({k if k.startswith("ipopt.") else f"ipopt.{k}": v
                         for k, v in ipopt_options.items()})
        try:
            self._solver = ca.nlpsol("flextopp_local", "ipopt", {"x": x, "p": p, "f": f,
                                                                 "g": ca.vertcat(*g)}, opts)
        except RuntimeError as exc:
            raise InvalidInputError("plan.ipopt", f"IPOPT rejected the options: "
                                    f"{str(exc).strip().splitlines()[-1]}",
                                    value=dict(ipopt_options or {})) from None
        self.n_x = nz + E + E * len(lifted)

    def solve(self, constraints: list[CanonicalConstraint], z0: np.ndarray,
              warm: object | None = None) -> LocalSolution:
        """Solve from z0 (``warm``: ignored; IPOPT starts from z0 alone)."""
        E = self.eval_u.size
        pvals, lbg, ubg = [], [np.zeros(self._n_eq)], [np.zeros(self._n_eq)]
        maps = state_maps(self.grid, self.eval_u)
        X0 = [m @ z0 for m in maps]
        d0: list[np.ndarray] = []

        def put(coeffs: np.ndarray, n: int, mask: tuple[int, ...]) -> None:
            pvals.append(coeffs[:, :, list(mask)].reshape(E, n * len(mask)).ravel(order="F"))

        for c, entry in zip(constraints, self.signature):
            if entry[0] == "spring":
                form, lower, upper = c.scaled_spring()
                n = entry[1]
                for g, spec in zip(form.inner, entry[2]):
                    if g is not None and spec is not None:
                        put(g.coeffs, n, spec[1])
                pvals.append(form.weights.reshape(E, 3 * n).ravel(order="F"))
                E0 = np.einsum("eik,ek->ei", form.torque.coeffs,
                               np.stack(_monomials_at(X0), axis=1))
                d0.extend(sp.inverse(E0[:, i]) for i, sp in enumerate(form.springs)
                          if sp.inverse_expr(ca.SX.sym("t"), 0) is None)
            else:
                sqrt_b, n, mask = entry
                coeffs, lower, upper = c.scaled()
                put(coeffs, n, mask)
            lbg.append(lower.ravel(order="F"))
            ubg.append(upper.ravel(order="F"))
        lbg.append(np.full(self._n_bfloor, B_MIN)); ubg.append(np.full(self._n_bfloor, np.inf))
        lbg.append(np.zeros(self._n_spring_eq)); ubg.append(np.zeros(self._n_spring_eq))
        b0 = X0[0]
        x0 = np.concatenate([z0, np.sqrt(np.maximum(b0, B_MIN))] + d0)
        lbx = np.full(self.n_x, -np.inf)
        lbx[self.grid.n_z:self.grid.n_z + E] = 0.0
        t0 = time.perf_counter()
        try:
            res = self._solver(x0=x0, p=np.concatenate(pvals) if pvals else [],
                               lbg=np.concatenate(lbg), ubg=np.concatenate(ubg), lbx=lbx)
        except RuntimeError as exc:  # pragma: no cover - CasADi evaluation errors
            raise SolverError(f"IPOPT failed: {exc}") from exc
        secs = time.perf_counter() - t0
        st = self._solver.stats()
        msg = str(st.get("return_status", "unknown"))
        outcome = IPOPT_OUTCOMES.get(msg, SolveOutcome.FAILURE)
        x = np.asarray(res["x"]).ravel()
        return LocalSolution(outcome, x[: self.grid.n_z], float(res["f"]),
                             int(st.get("iter_count", -1)), secs, msg)


#: built NLPs by structure: least recently used first out beyond CACHE_SIZE entries (one
#: entry costs ~1-10 MB and 0.4-2 s to build; a refinement re-solve or a sweep over bounds
#: on the same grid reuses it)
CACHE_SIZE = 16
_CACHE: BoundedCache[tuple, IpoptSolver] = BoundedCache(CACHE_SIZE)
#: option sets IPOPT accepted (least recently used first out beyond CACHE_SIZE: a set costs
#: ~10 ms to re-check)
_CHECKED: BoundedCache[tuple, bool] = BoundedCache(CACHE_SIZE)


def check_options(ipopt_options: dict) -> None:
    """Raise InvalidInputError (``plan.ipopt``) if IPOPT rejects an option: checked on a
    one-variable NLP (~10 ms), so that options given for a possible fallback are checked
    before any solve; once per set of options (a bounded cache of accepted sets)."""
    if not ipopt_options:
        return
    key = tuple(sorted((k, repr(v)) for k, v in ipopt_options.items()))
    _CHECKED.get_or_create(key, lambda: _accepted(ipopt_options))


def _accepted(ipopt_options: dict) -> bool:
    """True if IPOPT accepts the options, else InvalidInputError (see check_options)."""
    x = ca.SX.sym("x")
    opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    opts.update({k if k.startswith("ipopt.") else f"ipopt.{k}": v
                 for k, v in ipopt_options.items()})
    try:
        ca.nlpsol("flextopp_check", "ipopt", {"x": x, "f": x * x}, opts)
    except RuntimeError as exc:
        raise InvalidInputError("plan.ipopt", f"IPOPT rejected the options: "
                                f"{str(exc).strip().splitlines()[-1]}",
                                value=dict(ipopt_options)) from None
    return True


def solver_for(grid: Grid, eval_u: np.ndarray, constraints: list[CanonicalConstraint],
               ipopt_options: dict | None = None) -> IpoptSolver:
    """A cached :class:`IpoptSolver` for this structure."""
    sig = tuple(_signature(c) for c in constraints)
    key = (grid.u.tobytes(), eval_u.tobytes(), sig,
           tuple(sorted((ipopt_options or {}).items())))
    return _CACHE.get_or_create(key, lambda: IpoptSolver(grid, eval_u, sig, ipopt_options))
