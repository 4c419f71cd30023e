"""How often the local solve reaches the best known T: random smooth initial guesses vs the
default feasible constant-speed guess."""

import numpy as np

from flextopp.solvers.base import SolveOutcome
from flextopp.solvers.ipopt import solver_for
from flextopp.transcription import PiecewiseQuartic
from common import first_nlp, write_section

STARTS = 20


def study(name: str, method: str, N: int = 150, seed: int = 1,
          robot: object = None) -> tuple[str, list[float]]:
    """T from the default start and from STARTS random ones (IPOPT, one solve each);
    ``robot``: another robot on the built-in case's path and bounds (e.g. other springs)."""
    if robot is None:
        nlp = first_nlp(name, method, N)
    else:
        import flextopp as ft
        from flextopp.transcription import transcribe
        c = ft.load_case(name)
        nlp = transcribe(robot, c.path, c.bounds, method,  # type: ignore[arg-type]
                         options=ft.PlanOptions(grid=N))
    grid, u, canon, kappa = nlp.grid, nlp.u, nlp.canon, nlp.kappa()
    solver = solver_for(grid, u, canon)
    rng = np.random.default_rng(seed)
    results = []
    for k in range(STARTS + 1):
        if k == 0:
            z = nlp.constant_guess()                         # the default guess
        else:                                            # random smooth positive profile
            amp = rng.uniform(0.2, 3.0)
            modes = rng.normal(size=4)
            shape = 1 + 0.5 * sum(a * np.sin((i + 1) * np.pi * grid.u) for i, a in enumerate(modes))
            z = np.zeros(grid.n_z)
            z[: N + 1] = amp * kappa * np.maximum(shape, 0.1)
        sol = solver.solve(canon, z)
        ok = sol.outcome is SolveOutcome.OPTIMAL
        results.append(PiecewiseQuartic(grid, sol.z).duration if ok else np.inf)
    return name, results


def main() -> None:
    lines = ["# Local minima: multi-start study", "",
             f"{STARTS} random smooth initial profiles b(u) = a * kappa * (1 + 0.5 sum_k c_k "
             "sin(k pi u)), a ~ U(0.2, 3), c_k ~ N(0, 1) (many infeasible), plus the default "
             "feasible constant guess 0.9 kappa; one IPOPT solve each at N = 150 (no "
             "refinement). 'best' is the lowest T over all starts.", "",
             "| case | method | default start T [s] | best T [s] | default - best [rel] | "
             "starts within 0.05 % of best | failed starts |", "|---|---|---|---|---|---|---|"]
    for name, method in (("qb-2dof", "ed"), ("qb-2dof", "ic"), ("qb-2dof-vertical", "ed"),
                         ("panda-sea", "ed")):
        _, res = study(name, method)
        r = np.array(res)
        best = r[np.isfinite(r)].min()
        within = int(np.sum(r <= best * (1 + 5e-4)))
        lines.append(f"| {name} | {method.upper()} | {r[0]:.6f} | {best:.6f} | "
                     f"{(r[0] - best) / best:+.1e} | {within}/{len(r)} | "
                     f"{int(np.sum(~np.isfinite(r)))} |")
    write_section("multistart", lines)


if __name__ == "__main__":
    main()
