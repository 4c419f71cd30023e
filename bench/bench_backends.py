"""Other NLP back ends on the same first NLP of plan(), side by side in one run:
IPOPT with MUMPS (flextopp's solver), IPOPT with SPRAL (the other linear solver CasADi's
IPOPT ships), and Fatrop (CasADi's structure-exploiting interior point) on the same NLP in
stage form.  This is a measurement of what the speed targets would need, not a solver
flextopp uses."""

import sys
import time

import casadi as ca
import numpy as np

from common import first_nlp, write_section
from flextopp.core.quantities import MONOMIALS
from flextopp.solvers.base import B_MIN
from flextopp.solvers.ipopt import IpoptSolver as LocalSolver, _mask


def ipopt_seconds(nlp, linear_solver: str, repeat: int = 3) -> tuple[float, int, float]:
    sig = tuple((c.form.sqrt_b, c.form.coeffs.shape[1], _mask(c)) for c in nlp.canon)
    s = LocalSolver(nlp.grid, nlp.u, sig, {"linear_solver": linear_solver})
    z0 = nlp.constant_guess()
    sols = [s.solve(nlp.canon, z0) for _ in range(repeat)]
    return float(np.median([r.seconds for r in sols])), sols[0].iterations, sols[0].objective


def _taylor(x, w, tau):
    b, a1, a2, a3 = x[0], x[1], x[2], x[3]
    return [b + a1 * tau + a2 * tau ** 2 / 2 + a3 * tau ** 3 / 6 + w * tau ** 4 / 24,
            a1 + a2 * tau + a3 * tau ** 2 / 2 + w * tau ** 3 / 6,
            a2 + a3 * tau + w * tau ** 2 / 2,
            a3 + w * tau]


def fatrop_seconds(nlp, repeat: int = 3) -> tuple[float, int, float, float]:
    """The same NLP (same rows, scaling, objective, sigma per evaluation point) with the
    stages of the piecewise quartic: state (b, a1, a2, a3) at node k, control (w_k, sigma at
    the evaluation points of interval k), exact linear dynamics between nodes."""
    grid, u, canon = nlp.grid, nlp.u, nlp.canon
    N, h = grid.N, grid.h
    j_e, tau_e = grid.locate(u)
    ug, wg = grid.gauss()
    j_g, tau_g = grid.locate(ug)
    z0 = nlp.constant_guess()
    scaled = [c.scaled() for c in canon]
    opti = ca.Opti()
    X, U = [], []
    for k in range(N + 1):          # declared in stage order: x0, u0, x1, u1, ...
        X.append(opti.variable(4))
        if k < N:
            U.append(opti.variable(1 + int(np.sum(j_e == k))))
    f = 0
    for k in range(N):
        opti.subject_to(X[k + 1] == ca.vertcat(*_taylor(X[k], U[k][0], h[k])))
        rows, lo, hi = [], [], []
        for ii, e in enumerate(np.flatnonzero(j_e == k)):
            b, a1, a2, a3 = _taylor(X[k], U[k][0], tau_e[e])
            sig = U[k][1 + ii]
            named = {"1": 1, "b": b, "a1": a1, "a2": a2, "a3": a3, "b*b": b * b,
                     "a1*b": a1 * b, "a2*b": a2 * b, "a3*b": a3 * b, "a1*a1": a1 * a1,
                     "a1*a2": a1 * a2}
            mono = [named[name] for name in MONOMIALS]
            rows += [sig * sig - b, b, sig]
            lo += [0.0, B_MIN, 0.0]
            hi += [0.0, np.inf, np.inf]
            for c, (C, clo, chi) in zip(canon, scaled):
                for i in range(C.shape[1]):
                    val = sum(C[e, i, m] * mono[m] for m in range(len(MONOMIALS))
                              if C[e, i, m] != 0)
                    rows.append(sig * val if c.form.sqrt_b else val)
                    lo.append(clo[e, i]); hi.append(chi[e, i])
        for g in np.flatnonzero(j_g == k):
            bg = _taylor(X[k], U[k][0], tau_g[g])[0]
            rows.append(bg); lo.append(B_MIN); hi.append(np.inf)
            f = f + wg[g] / ca.sqrt(bg)
        opti.subject_to(opti.bounded(ca.DM(lo), ca.vertcat(*rows), ca.DM(hi)))
    opti.minimize(f)
    n1 = N + 1
    for k in range(N + 1):
        opti.set_initial(X[k], [z0[k], z0[n1 + k], z0[2 * n1 + k], z0[3 * n1 + k]])
        if k < N:
            opti.set_initial(U[k], np.concatenate([[z0[4 * n1 + k]],
                                                   np.full(U[k].shape[0] - 1, np.sqrt(z0[k]))]))
    opti.solver("fatrop", {"structure_detection": "auto", "expand": True, "print_time": False,
                           "fatrop": {"print_level": 0, "tol": 1e-9}})
    t0 = time.perf_counter()
    sol = opti.solve()
    build = time.perf_counter() - t0
    ts, its = [], 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        sol = opti.solve()
        ts.append(time.perf_counter() - t0)
        its = sol.stats()["iter_count"]
    return float(np.median(ts)), int(its), float(sol.value(f)), build


def main() -> None:
    lines = ["# Other NLP back ends, side by side", "",
             "One run on this 2-core machine, median of 3 solves of the first NLP of `plan()` "
             "(built once, constant-speed start), N = 150. Fatrop's time includes CasADi's "
             "`Opti` call overhead (about 1 ms).", "",
             "| case | method | IPOPT+MUMPS [s] | it | IPOPT+SPRAL [s] | it | Fatrop [s] | it | "
             "T IPOPT | T Fatrop |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    cases = [("qb-2dof", "ed"), ("qb-2dof", "ic"), ("qb-2dof-vertical", "r"),
             ("qb-2dof-vertical", "ed"), ("panda-sea", "ed")]
    if len(sys.argv) > 1:
        cases = cases[: int(sys.argv[1])]
    for name, m in cases:
        nlp = first_nlp(name, m, 150)
        tm, im, Tm = ipopt_seconds(nlp, "mumps")
        ts, is_, _ = ipopt_seconds(nlp, "spral")
        tf, if_, Tf, _ = fatrop_seconds(nlp)
        lines.append(f"| {name} | {m.upper()} | {tm:.3f} | {im} | {ts:.3f} | {is_} | "
                     f"{tf:.3f} | {if_} | {Tm:.6f} | {Tf:.6f} |")
        print(lines[-1], flush=True)
    write_section("backends", lines)


if __name__ == "__main__":
    main()
