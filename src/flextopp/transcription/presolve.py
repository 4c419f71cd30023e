"""An exact presolve of the canonical rows: a bound that another bound implies at every
constraint point is made infinite (no constraint).

The elastic torque tau_e = m a1/2 + c b + g (docs/formulation.md §3) enters three
quantities of the same joint at the same point as an affine function of tau_e alone:

    elastic torque       x = tau_e
    elastic deflection   x = -tau_e / K            (-h(tau_e) for a spring psi, h = psi^-1)
    motor angle          x = q + tau_e / K         (q + h(tau_e))

so each of their bounds is an interval of tau_e there (psi is increasing), and where one quantity's interval
contains another's at every constraint point, the first bound holds whenever the second
does.  On the reference cases one of the two is implied for every joint: qb-2dof's
deflection bound (±pi) by its motor angle bound, panda-sea's motor angle bounds by its
deflection bound (±0.05 rad, while the path keeps more than 0.05 rad from every motor
angle limit).  Its bounds become infinite there: the banded solver then skips the column
(one row family in six of every ED solve), IPOPT and SCIP keep it as a free row.  This
changes neither the feasible set, the optimum, nor the infeasibility a solve reports:
the kept bound is the tighter one there.  The dense verification still checks every bound
the user gave (it reads ``Transcription.bounds``, not the rows).  A robot with antagonistic
pairs has one column per motor: :func:`drop_implied_motors` reads its motor angles and
deflections as intervals of the pair's own deflection instead.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from ..core.constraints import CanonicalConstraint
from ..core.quantities import Quantity
from ..model.springs import Spring

__all__ = ["drop_implied", "drop_implied_motors"]

#: containment must hold with this margin (relative to max(1, |tau_e bound|)): round-off
#: in the rows' coefficients is ~1e-16 relative, the solvers' row tolerance 1e-8 of a
#: bound's half-width, so an implied row is then satisfied to within that tolerance too
MARGIN = 1e-9

_TAU_FAMILY = (Quantity.ELASTIC_TORQUE, Quantity.ELASTIC_DEFLECTION, Quantity.MOTOR_ANGLE)


def _psi(springs: Sequence[Spring], x: np.ndarray) -> np.ndarray:
    """psi_i(x[:, i]) per joint; infinite x stays infinite (psi increases without bound)."""
    out = np.array(x, dtype=float, copy=True)
    for i, s in enumerate(springs):
        col = x[:, i]
        fin = np.isfinite(col)
        out[fin, i] = s.psi(col[fin])
    return out


def _tau_interval(quantity: Quantity, lo: np.ndarray, hi: np.ndarray, q: np.ndarray,
                  springs: Sequence[Spring]) -> tuple[np.ndarray, np.ndarray]:
    """The interval of tau_e (points x joints) that ``lo <= x <= hi`` allows."""
    if quantity is Quantity.ELASTIC_TORQUE:
        return lo, hi
    if all(s.is_linear for s in springs):           # Spong's model: exactly as before
        K = np.array([s.rest_stiffness for s in springs])[None, :]
        if quantity is Quantity.ELASTIC_DEFLECTION:           # x = -tau_e / K
            return -K * hi, -K * lo
        return K * (lo - q), K * (hi - q)                     # x = q + tau_e / K
    if quantity is Quantity.ELASTIC_DEFLECTION:               # x = -h(tau_e)
        return _psi(springs, -hi), _psi(springs, -lo)
    return _psi(springs, lo - q), _psi(springs, hi - q)       # x = q + h(tau_e)


def drop_implied(canon: list[CanonicalConstraint], q: np.ndarray,
                 springs: Sequence[Spring]) -> list[CanonicalConstraint]:
    """``canon`` with the bounds of the elastic-torque family (see the module docstring)
    that another of them implies at every point made infinite, per joint; ``q``: the path
    at the rows' points (points x joints).  The first of two equal intervals is kept."""
    idx = [i for i, c in enumerate(canon) if c.boundary is None and c.quantity in _TAU_FAMILY]
    if len(idx) < 2:
        return canon
    iv = {i: _tau_interval(canon[i].quantity, canon[i].lower, canon[i].upper, q, springs)
          for i in idx}
    n = q.shape[1]
    dropped = {i: np.zeros(n, dtype=bool) for i in idx}
    for f in idx:
        flo, fhi = iv[f]
        tol_lo = MARGIN * np.maximum(1.0, np.abs(np.where(np.isfinite(flo), flo, 0.0)))
        tol_hi = MARGIN * np.maximum(1.0, np.abs(np.where(np.isfinite(fhi), fhi, 0.0)))
        for g in idx:
            if g == f:
                continue
            glo, ghi = iv[g]
            inside = np.all((glo >= flo + tol_lo) & (ghi <= fhi - tol_hi), axis=0)
            if g < f:       # equal intervals: the first one is kept
                inside |= np.all((glo == flo) & (ghi == fhi), axis=0)
            dropped[f] |= inside & ~dropped[g]
    out = list(canon)
    for i in idx:
        if dropped[i].any():
            c = canon[i]
            lo, hi = c.lower.copy(), c.upper.copy()
            lo[:, dropped[i]], hi[:, dropped[i]] = -np.inf, np.inf
            out[i] = replace(c, lower=lo, upper=hi)
    return out


def _contained(flo: np.ndarray, fhi: np.ndarray, glo: np.ndarray, ghi: np.ndarray,
               first: bool) -> np.ndarray:
    """Per column: [glo, ghi] inside [flo, fhi] at every point with MARGIN (relative to
    max(1, |bound|)), or (``first``: g comes first) equal to it."""
    tol_lo = MARGIN * np.maximum(1.0, np.abs(np.where(np.isfinite(flo), flo, 0.0)))
    tol_hi = MARGIN * np.maximum(1.0, np.abs(np.where(np.isfinite(fhi), fhi, 0.0)))
    inside = np.all((glo >= flo + tol_lo) & (ghi <= fhi - tol_hi), axis=0)
    if first:
        inside |= np.all((glo == flo) & (ghi == fhi), axis=0)
    return inside


def drop_implied_motors(canon: list[CanonicalConstraint], q: np.ndarray, joints: np.ndarray,
                        offsets: np.ndarray) -> list[CanonicalConstraint]:
    """The same presolve for a robot with antagonistic pairs (one column per motor, a
    constant preset): motor i of joint j has the angle x = q_j + o_i + y and its spring the
    deflection x = -o_i - y, both of y = h(E_j), the pair's inverse at the joint's elastic
    torque (increasing; the same for both motors of a joint), o_i = theta_i - theta_eq
    (+-p).  So each bound of a motor is an interval of y, a quantity's for the joint the
    intersection over its motors; where the motor angle's interval contains the
    deflection's at every constraint point (or the other way round), its bounds are made
    infinite for that joint's motors.  ``q``: the path at the rows' points, per motor
    column; ``joints``: each column's joint; ``offsets``: each column's o_i."""
    at = {c.quantity: i for i, c in enumerate(canon)
          if c.boundary is None and c.quantity in (Quantity.MOTOR_ANGLE,
                                                   Quantity.ELASTIC_DEFLECTION)}
    if len(at) < 2:
        return canon
    ia, idf = at[Quantity.MOTOR_ANGLE], at[Quantity.ELASTIC_DEFLECTION]
    a, d = canon[ia], canon[idf]
    o = offsets[None, :]
    per_column = {ia: (a.lower - q - o, a.upper - q - o), idf: (-d.upper - o, -d.lower - o)}
    ids = np.unique(joints)
    iv = {i: (np.stack([lo[:, joints == j].max(axis=1) for j in ids], axis=1),
              np.stack([hi[:, joints == j].min(axis=1) for j in ids], axis=1))
          for i, (lo, hi) in per_column.items()}
    drop_a = _contained(*iv[ia], *iv[idf], first=idf < ia)
    drop_d = _contained(*iv[idf], *iv[ia], first=ia < idf) & ~drop_a
    out = list(canon)
    for i, dropped in ((ia, drop_a), (idf, drop_d)):
        cols = np.isin(joints, ids[dropped])
        if cols.any():
            c = canon[i]
            lo, hi = c.lower.copy(), c.upper.copy()
            lo[:, cols], hi[:, cols] = -np.inf, np.inf
            out[i] = replace(c, lower=lo, upper=hi)
    return out
