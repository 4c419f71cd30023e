"""Stage 6b: the lifted bilinear program and its boxes (docs/formulation.md §3, the paper's beta).

Every canonical constraint is affine in the monomials {1, b, a1, a2, a3, b^2, a1 b, a2 b,
a3 b, a1^2, a1 a2} (velocity-level ones times sqrt(b)).  Lifting each product into a variable
of its own makes every constraint *linear*; the non-convexity is then only in

* the product definitions w = x y (bilinear) and w = x^2 (quadratic) at every evaluation
  point,
* sigma^2 = b (sigma = sqrt(b), the paper's beta_7) and, for a velocity-level signal
  sqrt(b) L with L affine but not constant, v = sigma * l with l = L (one product a row),

while the objective T = sum_g w_g / sqrt(b_g) over the Gauss points is convex.  This module
builds that program once, as plain arrays that the relaxation (:mod:`flextopp.solvers.relaxation`) and
the SCIP model (:mod:`flextopp.solvers.scip`) both consume, in the B-spline coefficients of
b(u) (:func:`quartic_basis`).  The boxes on which envelopes are built come from
:func:`flextopp.solvers.relaxation.linear_boxes`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..core.constraints import CanonicalConstraint
from ..core.monomials import MONOMIALS, PRODUCTS
from ..core.quantities import LinearForm
from ..errors import InvalidInputError
from ..transcription.quartic import Grid, quartic_basis, state_maps

__all__ = ["LiftedProgram", "lift", "PRODUCTS"]



@dataclass
class LiftedRow:
    """lower <= sum_k C[:, :, k] mu_k [* sigma] <= upper at every evaluation point and joint,
    scaled so that the bound half-width is 1."""

    name: str
    sqrt_b: bool
    coeffs: np.ndarray          # (E, n, 11)
    lower: np.ndarray           # (E, n)
    upper: np.ndarray           # (E, n)


@dataclass
class LiftedProgram:
    """The lifted program in the B-spline coefficients c of b(u) (n_vars = N + 4)."""

    grid: Grid
    u: np.ndarray                       # evaluation points (E)
    basis: sp.csr_matrix                # z = basis @ c
    maps: list[sp.csr_matrix]           # (b, a1, a2, a3)(u) = maps[d] @ c
    gauss_map: sp.csr_matrix            # b at the Gauss points
    gauss_weights: np.ndarray
    rows: list[LiftedRow]
    products: tuple[str, ...]           # the product monomials any row uses

    @property
    def E(self) -> int:
        return int(self.u.size)

    @property
    def n_vars(self) -> int:
        return int(self.basis.shape[1])

    def coefficients(self, z: np.ndarray) -> np.ndarray:
        """c of a transcription vector z (least squares: exact when z is continuous)."""
        return np.linalg.lstsq(self.basis.toarray(), np.asarray(z, float), rcond=None)[0]

    def z(self, c: np.ndarray) -> np.ndarray:
        return self.basis @ np.asarray(c, float)

    def states(self, c: np.ndarray) -> np.ndarray:
        """(b, a1, a2, a3) at the evaluation points, shape (4, E)."""
        return np.stack([M @ c for M in self.maps])


def lift(grid: Grid, u: np.ndarray, canon: list[CanonicalConstraint]) -> LiftedProgram:
    rows = []
    used: set[str] = set()
    for c in canon:
        if not isinstance(c.form, LinearForm):
            raise InvalidInputError("plan.solver", "the global solver takes linear springs "
                                    "only; use the local solver (banded or ipopt) for "
                                    "nonlinear ones", value=c.quantity.value)
        C, lower, upper = c.scaled()
        rows.append(LiftedRow(c.quantity.value, c.form.sqrt_b, C, lower, upper))
        for k, name in enumerate(MONOMIALS):
            if name in PRODUCTS and np.any(C[:, :, k] != 0):
                used.add(name)
    ug, wg = grid.gauss()
    Z = quartic_basis(grid)
    maps = [sp.csr_matrix(M @ Z) for M in state_maps(grid, u)]
    return LiftedProgram(grid=grid, u=np.asarray(u, float), basis=Z, maps=maps,
                         gauss_map=sp.csr_matrix(state_maps(grid, ug)[0] @ Z),
                         gauss_weights=wg, rows=rows,
                         products=tuple(p for p in PRODUCTS if p in used))
