"""Stage 4 of the pipeline: every physical signal in one canonical form (docs/formulation.md §3).

With b = s'^2, a1 = b', a2 = b'', a3 = b''' every signal x of the flexible-joint robot is,
per grid point and joint, either

* ``plain``:   x = sum_k C_k(s) mu_k(b, a1, a2, a3), or
* ``sqrt_b``:  x = sqrt(b) * sum_k C_k(s) mu_k(b, a1, a2, a3)  (velocity-level signals),

over the monomials :data:`MONOMIALS` (the paper's beta variables).  A :class:`LinearForm`
holds the coefficient array ``C`` of shape (len(s), n, len(MONOMIALS)).  Constraints,
solvers, the verifier and the signal evaluator all consume this one form; none of them
repeats the formulas below.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Iterable

import numpy as np

from .dynamics import ProjectedDynamics
from .monomials import INDEX as _IDX
from .monomials import MONOMIALS, monomial_values

__all__ = ["MONOMIALS", "Quantity", "COLUMN_PREFIXES", "LinearForm", "linear_form", "monomials",
           "evaluate", "evaluate_signals", "KINEMATIC", "needs_dynamics"]



class Quantity(str, Enum):
    """Every signal flextopp can bound or report (SI units)."""

    LINK_VELOCITY = "link_velocity"            # rad/s
    LINK_ACCELERATION = "link_acceleration"    # rad/s^2
    LINK_JERK = "link_jerk"                    # rad/s^3
    LINK_SNAP = "link_snap"                    # rad/s^4
    ELASTIC_TORQUE = "elastic_torque"          # N*m, tau_e = K (theta - q)
    ELASTIC_DEFLECTION = "elastic_deflection"  # rad, delta = q - theta
    MOTOR_ANGLE = "motor_angle"                # rad
    MOTOR_VELOCITY = "motor_velocity"          # rad/s
    MOTOR_ACCELERATION = "motor_acceleration"  # rad/s^2
    MOTOR_TORQUE = "motor_torque"              # N*m, tau_m = B theta'' + tau_e
    RIGID_TORQUE = "rigid_torque"              # N*m, (M + B) q'' + C q' + G (method R)


#: the column prefix of each sampled signal (CSV, NPZ, ``Plan.evaluate``'s short names)
COLUMN_PREFIXES: dict[str, str] = {
    Quantity.LINK_VELOCITY.value: "q_dot", Quantity.LINK_ACCELERATION.value: "q_ddot",
    Quantity.LINK_JERK.value: "q_dddot", Quantity.LINK_SNAP.value: "q_ddddot",
    Quantity.MOTOR_ANGLE.value: "theta", Quantity.MOTOR_VELOCITY.value: "theta_dot",
    Quantity.MOTOR_ACCELERATION.value: "theta_ddot", Quantity.MOTOR_TORQUE.value: "tau_m",
    Quantity.ELASTIC_TORQUE.value: "tau_e", Quantity.ELASTIC_DEFLECTION.value: "delta",
    "link_stiffness": "k_link", "preset": "preset",
}

_SQRT_B = {Quantity.LINK_VELOCITY, Quantity.LINK_JERK, Quantity.MOTOR_VELOCITY}

#: the quantities of the path alone: their forms use the path's derivatives, no dynamics
KINEMATIC = frozenset({Quantity.LINK_VELOCITY, Quantity.LINK_ACCELERATION, Quantity.LINK_JERK,
                       Quantity.LINK_SNAP})


def needs_dynamics(quantities: Iterable[Quantity | str]) -> bool:
    """Whether any of ``quantities`` involves the robot's dynamics (m, c, g)."""
    return any(Quantity(q) not in KINEMATIC for q in quantities)


@dataclass(frozen=True)
class LinearForm:
    """x = [sqrt(b) *] sum_k coeffs[..., k] * mu_k; coeffs has shape (len(s), n, 11)."""

    quantity: Quantity
    sqrt_b: bool
    coeffs: np.ndarray

    @property
    def width(self) -> int:
        """Number of joints (columns)."""
        return int(self.coeffs.shape[1])


def linear_form(quantity: Quantity, pd: ProjectedDynamics, stiffness: np.ndarray,
                motor_inertia: np.ndarray) -> LinearForm:
    """The canonical form of ``quantity`` on the grid of ``pd``."""
    quantity = Quantity(quantity)
    N, n = pd.q.shape
    C = np.zeros((N, n, len(MONOMIALS)))
    Kinv = 1.0 / np.asarray(stiffness, dtype=float)[None, :]
    B = np.asarray(motor_inertia, dtype=float)[None, :]

    def put(name: str, value: np.ndarray) -> None:
        C[:, :, _IDX[name]] += value

    Q = Quantity
    if quantity is Q.LINK_VELOCITY:                     # q' sqrt(b)
        put("1", pd.q1)
    elif quantity is Q.LINK_ACCELERATION:               # q'' b + q' a1/2
        put("b", pd.q2); put("a1", pd.q1 / 2)
    elif quantity is Q.LINK_JERK:                       # sqrt(b)(q''' b + 3/2 q'' a1 + q' a2/2)
        put("b", pd.q3); put("a1", 1.5 * pd.q2); put("a2", 0.5 * pd.q1)
    elif quantity is Q.LINK_SNAP:
        put("b*b", pd.q4); put("a1*b", 3 * pd.q3); put("a1*a1", 0.75 * pd.q2)
        put("a2*b", 2 * pd.q2); put("a3*b", 0.5 * pd.q1); put("a1*a2", 0.25 * pd.q1)
    elif quantity in (Q.ELASTIC_TORQUE, Q.ELASTIC_DEFLECTION, Q.MOTOR_ANGLE, Q.RIGID_TORQUE):
        # tau_e = m a1/2 + c b + g
        put("1", pd.g); put("b", pd.c); put("a1", pd.m / 2)
        if quantity is Q.ELASTIC_DEFLECTION:            # delta = -K^-1 tau_e
            C *= -Kinv[:, :, None]
        elif quantity is Q.MOTOR_ANGLE:                 # theta = q + K^-1 tau_e
            C *= Kinv[:, :, None]
            put("1", pd.q)
        elif quantity is Q.RIGID_TORQUE:                # tau_e + B q''
            put("b", B * pd.q2); put("a1", B * pd.q1 / 2)
    elif quantity is Q.MOTOR_VELOCITY:                  # sqrt(b) (q' + K^-1 tau_e')
        put("1", pd.q1 + Kinv * pd.g1); put("b", Kinv * pd.c1)
        put("a1", Kinv * (pd.m1 / 2 + pd.c)); put("a2", Kinv * pd.m / 2)
    elif quantity in (Q.MOTOR_ACCELERATION, Q.MOTOR_TORQUE):
        # theta'' = b theta'' + a1 theta'/2 with theta' = q' + K^-1 tau_e',
        # theta'' = q'' + K^-1 tau_e''
        put("b", pd.q2 + Kinv * pd.g2); put("a1", (pd.q1 + Kinv * pd.g1) / 2)
        put("b*b", Kinv * pd.c2); put("a1*b", Kinv * (pd.m2 / 2 + 2.5 * pd.c1))
        put("a2*b", Kinv * (pd.m1 + pd.c)); put("a3*b", Kinv * pd.m / 2)
        put("a1*a1", Kinv * (pd.m1 / 4 + pd.c / 2)); put("a1*a2", Kinv * pd.m / 4)
        if quantity is Q.MOTOR_TORQUE:                  # tau_m = B theta'' + tau_e
            C *= B[:, :, None]
            put("1", pd.g); put("b", pd.c); put("a1", pd.m / 2)
    else:  # pragma: no cover - enum is exhaustive
        raise AssertionError(quantity)
    return LinearForm(quantity=quantity, sqrt_b=quantity in _SQRT_B, coeffs=C)


def monomials(b: np.ndarray, a1: np.ndarray, a2: np.ndarray, a3: np.ndarray) -> np.ndarray:
    """The monomial values, shape (len(b), 11), in the order of :data:`MONOMIALS`."""
    return np.stack(monomial_values([b, a1, a2, a3], np.ones_like(b)), axis=-1)


def evaluate(form: LinearForm, b: np.ndarray, a1: np.ndarray, a2: np.ndarray,
             a3: np.ndarray) -> np.ndarray:
    """Value of ``form`` for given (b, a1, a2, a3) per grid point, shape (len(b), n)."""
    return evaluate_forms((form,), b, a1, a2, a3)[0]


def evaluate_forms(forms: Iterable[LinearForm], b: np.ndarray, a1: np.ndarray,
                   a2: np.ndarray, a3: np.ndarray) -> list[np.ndarray]:
    """:func:`evaluate` of several forms on the same points (the monomials computed once)."""
    b = np.asarray(b, float)
    mu = monomials(b, np.asarray(a1, float), np.asarray(a2, float), np.asarray(a3, float))
    root = np.sqrt(np.maximum(b, 0.0))[:, None]
    out = []
    for form in forms:
        val = np.einsum("jik,jk->ji", form.coeffs, mu)
        out.append(val * root if form.sqrt_b else val)
    return out


def evaluate_signals(pd: ProjectedDynamics, stiffness: np.ndarray, motor_inertia: np.ndarray,
                     b: np.ndarray, a1: np.ndarray, a2: np.ndarray,
                     a3: np.ndarray, quantities: Iterable[Quantity] | None = None
                     ) -> dict[str, np.ndarray]:
    """Every signal of docs/formulation.md §3 for the motion given by (b, a1, a2, a3) on
    pd.s, keyed by the quantity's name (a :class:`Quantity` works as a key too), arrays of
    shape (len(s), n), SI units.  The one signal evaluator: the verification, the sampled
    trajectory and the tests all use it.  ``quantities`` restricts it to those (default:
    every one)."""
    qs = list(Quantity if quantities is None else quantities)
    vals = evaluate_forms([linear_form(qt, pd, stiffness, motor_inertia) for qt in qs],
                          b, a1, a2, a3)
    return {qt.value: v for qt, v in zip(qs, vals)}
