"""The signals of a robot with nonlinear springs (docs/formulation.md §7): the motor side as
smooth functions of linear forms.

With a spring tau_e = psi(theta - q) and its inverse h, along the path the elastic torque
tau_e is still the link dynamics m a1/2 + c b + g (a :class:`LinearForm`), and so are its
time derivatives V = d tau_e/dt = sqrt(b) tau_e' and A = d^2 tau_e/dt^2 =
b tau_e'' + a1 tau_e'/2.  The motor side follows by the chain rule:

    theta       = q + h(tau_e)
    theta_dot   = q_dot + h'(tau_e) V
    theta_ddot  = q_ddot + h'(tau_e) A + h''(tau_e) V^2
    tau_m       = B theta_ddot + tau_e
    delta       = q - theta = -h(tau_e)

Each is one :class:`SpringForm`, x = base + w0 h(E) + w1 h'(E) L1 + w2 h''(E) L2^2 with
linear forms base, E = tau_e, L1, L2 and weights w per point and joint.  With h(E) = E / K
these are exactly the linear forms of :func:`~flextopp.core.quantities.linear_form`.
:class:`SpringRows` gives the values, gradients and Hessians of many such rows with respect
to the states (b, a1, a2, a3) at once, for the banded solver.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..model.robot import Robot
from ..model.pairs import AntagonisticPair, PairHolding
from ..model.springs import LinearSpring, SinhSpring, Spring
from .dynamics import ProjectedDynamics
from .monomials import FACTORS, INDEX, MONOMIALS, STATES

#: a monomial's index by its factors (largest state index first, as in FACTORS)
_FACTOR_INDEX = {tuple(sorted(f, reverse=True)): k for k, f in enumerate(FACTORS)}
STATE_INDEX = {name: i for i, name in enumerate(STATES)}
from .quantities import LinearForm, Quantity, evaluate_forms, linear_form

__all__ = ["SpringForm", "MotorTorque", "SPRING_QUANTITIES", "spring_form", "signal_form", "evaluate_any",
           "robot_signals", "SpringRows", "ClosedForms", "form_jet", "torque_rate_forms"]

#: the quantities whose value depends on the springs' characteristic
SPRING_QUANTITIES = frozenset({Quantity.MOTOR_ANGLE, Quantity.MOTOR_VELOCITY,
                               Quantity.MOTOR_ACCELERATION, Quantity.MOTOR_TORQUE,
                               Quantity.ELASTIC_DEFLECTION})


@dataclass(frozen=True)
class SpringForm:
    """x = base + w0 h(E) + w1 h'(E) L1 + w2 h''(E) L2^2 per point and column (h: the
    inverse of the column's spring; a column is a joint, or for the motor-side quantities a
    motor, :attr:`Robot.motor_joints`); ``rate`` = L1 and ``square`` = L2 may be None
    (zero); ``zeroth`` may put another function of E in place of h in the w0 term."""

    quantity: Quantity
    base: LinearForm
    torque: LinearForm
    rate: LinearForm | None
    square: LinearForm | None
    weights: np.ndarray            #: (points, columns, 3): w0, w1, w2
    springs: tuple[Spring, ...]    #: per column (a joint's, or a motor's of a pair)
    #: per column, what the w0 term is a function of E instead of h (None: h itself), an
    #: object with ``jet(E, order)`` (order <= 2): the spring torque phi(h(E) +- p) of one
    #: motor of an antagonistic pair in its motor torque; None: h everywhere
    zeroth: tuple["MotorTorque | PairHolding | None", ...] | None = None

    @property
    def width(self) -> int:
        return int(self.weights.shape[1])

    @property
    def inner(self) -> tuple[LinearForm | None, ...]:
        return (self.base, self.torque, self.rate, self.square)

    def _map(self, fn: Callable[[LinearForm], LinearForm]) -> "SpringForm":
        return replace(self, base=fn(self.base), torque=fn(self.torque),
                       rate=None if self.rate is None else fn(self.rate),
                       square=None if self.square is None else fn(self.square))

    def divided(self, half: np.ndarray) -> "SpringForm":
        """The form divided by ``half`` (points x joints), e.g. a bound's half-width."""
        out = replace(self, base=replace(self.base, coeffs=self.base.coeffs / half[:, :, None]),
                      weights=self.weights / half[:, :, None])
        return out

    def time_scaled(self, factors: np.ndarray, root: float) -> "SpringForm":
        """The form in the states b~ = b / scale: each inner form's coefficient of a
        monomial of degree d times scale^d (``factors``), a velocity-level one's times
        ``root`` = sqrt(scale) more; values unchanged."""
        return self._map(lambda f: replace(f, coeffs=f.coeffs * factors
                                           * (root if f.sqrt_b else 1.0)))

    def points(self, sel: slice | np.ndarray) -> "SpringForm":
        """The form at a subset of its points."""
        return replace(self._map(lambda f: replace(f, coeffs=f.coeffs[sel])),
                       weights=self.weights[sel])

    def evaluate(self, b: np.ndarray, a1: np.ndarray, a2: np.ndarray,
                 a3: np.ndarray) -> np.ndarray:
        """Values (points, columns) for the states (b, a1, a2, a3) per point."""
        forms = [f for f in self.inner if f is not None]
        vals = iter(evaluate_forms(forms, b, a1, a2, a3))
        base, E = next(vals), next(vals)
        L1 = next(vals) if self.rate is not None else None
        L2 = next(vals) if self.square is not None else None
        H = _inverse_jets(self.springs, E, 2)
        w = self.weights
        out = base + w[:, :, 0] * (H[0] if self.zeroth is None else
                                   _zeroth_values(self.zeroth, H[0]))
        if L1 is not None:
            out = out + w[:, :, 1] * H[1] * L1
        if L2 is not None:
            out = out + w[:, :, 2] * H[2] * L2 * L2
        return out


@dataclass(frozen=True, eq=False)
class MotorTorque:
    """The spring torque of motor ``side`` (+1: motor 1, -1: motor 2) of an antagonistic
    pair as a function of the link's elastic torque E: phi(h(E) + side p)."""

    pair: AntagonisticPair
    side: int

    def jet(self, E: np.ndarray, order: int = 2) -> np.ndarray:
        return self.pair.motor_jet(E, self.side, order)

    def jet_from(self, h: np.ndarray, order: int = 2) -> np.ndarray:
        """:meth:`jet` from the pair's inverse h and its derivatives at E."""
        return self.pair.motor_jet_from(h, self.side, order)


def _zeroth_values(zeroth: Sequence[MotorTorque | PairHolding | None], h: np.ndarray
                   ) -> np.ndarray:
    """The w0 term's function per column from h there (points, columns): h, or a
    column's own (:class:`MotorTorque`)."""
    out = h.copy()
    for i, z in enumerate(zeroth):
        if z is not None:
            out[:, i] = z.jet_from(h[None, :, i], 0)[0]
    return out


def _inverse_jets(springs: Sequence[Spring], E: np.ndarray, order: int) -> np.ndarray:
    """(order + 1, points, columns): h and its derivatives at E[:, i], h the inverse of
    column i's spring."""
    out = np.empty((order + 1,) + E.shape)
    for i, s in enumerate(springs):
        out[:, :, i] = s.jet(E[:, i], order)
    return out


def _empty(N: int, n: int) -> np.ndarray:
    return np.zeros((N, n, len(MONOMIALS)))


def torque_rate_forms(pd: ProjectedDynamics) -> tuple[LinearForm, LinearForm, LinearForm]:
    """E = tau_e, V = sqrt(b) tau_e' and A = b tau_e'' + a1 tau_e' / 2 (docs/formulation.md
    §3 and §7)."""
    N, n = pd.q.shape
    E, V, A = _empty(N, n), _empty(N, n), _empty(N, n)
    I = INDEX
    E[:, :, I["1"]] = pd.g; E[:, :, I["b"]] = pd.c; E[:, :, I["a1"]] = pd.m / 2
    V[:, :, I["1"]] = pd.g1; V[:, :, I["b"]] = pd.c1
    V[:, :, I["a1"]] = pd.m1 / 2 + pd.c; V[:, :, I["a2"]] = pd.m / 2
    A[:, :, I["b"]] = pd.g2; A[:, :, I["b*b"]] = pd.c2
    A[:, :, I["a1*b"]] = pd.m2 / 2 + 2.5 * pd.c1; A[:, :, I["a2*b"]] = pd.m1 + pd.c
    A[:, :, I["a3*b"]] = pd.m / 2; A[:, :, I["a1"]] = pd.g1 / 2
    A[:, :, I["a1*a1"]] = pd.m1 / 4 + pd.c / 2; A[:, :, I["a1*a2"]] = pd.m / 4
    Q = Quantity
    return (LinearForm(Q.ELASTIC_TORQUE, False, E), LinearForm(Q.ELASTIC_TORQUE, True, V),
            LinearForm(Q.ELASTIC_TORQUE, False, A))


def _times(C: np.ndarray, state: str) -> np.ndarray:
    """The coefficients of ``state`` (b or a1) times the form with coefficients C: each
    monomial moved to its product with the state (an affine or b-linear form's products
    are all in the table; anything else is an error)."""
    out = np.zeros_like(C)
    i = STATE_INDEX[state]
    for k, f in enumerate(FACTORS):
        if not np.any(C[..., k]):
            continue
        prod = tuple(sorted(f + (i,), reverse=True))
        j = _FACTOR_INDEX.get(prod)
        if j is None:
            raise ValueError(f"{state} * {MONOMIALS[k]} is no monomial of the table")
        out[..., j] += C[..., k]
    return out


@dataclass(frozen=True, eq=False)
class _Schedule:
    """What a preset that changes along the path does to a pair robot's spring forms
    (docs/formulation.md §7.2), per point and motor column: the motors' offsets side p and
    their u-derivatives (3, N, m), 1 / cosh(a p) and its u-derivatives (3, N, m; 1 where a
    column has no scheduled pair), the link's law at p = 0 per scheduled column, and the
    motor torque's holding term."""

    offset: np.ndarray
    r: np.ndarray
    scheduled: np.ndarray              #: (m,) bool
    laws: tuple[Spring | None, ...]
    #: (N, m) the w0 weight of the motor torque: side sinh(a p) on a scheduled pair's
    #: column, 1 on a constant pair's (its phi(h(E) +- p)), 0 on a joint's only motor
    holding_weight: np.ndarray
    holding: tuple["PairHolding | MotorTorque | None", ...]
    #: (m,) the share of tau_e in the motor torque's base: 1/2 (scheduled pair), 0 (constant
    #: pair: all in phi(h(E) +- p)), 1 (one motor)
    link_share: np.ndarray

    def scaled_forms(self, E: LinearForm, V: LinearForm, A: LinearForm,
                     springs: tuple[Spring, ...]) -> tuple[LinearForm, LinearForm, LinearForm,
                                                            tuple[Spring, ...]]:
        """E~ = E / cosh(a p) and its time derivatives V~, A~ (linear forms: the scaling is
        a known function of u), and the law 2 k sinh(a x) whose inverse h~ gives
        theta_eq - q = h~(E~) on the scheduled columns."""
        r, r1, r2 = (x[:, :, None] for x in self.r)
        Ec, Vc, Ac = E.coeffs, V.coeffs, A.coeffs
        Et = r * Ec
        Vt = r * Vc + r1 * Ec
        At = r * Ac + 2 * r1 * _times(Vc, "b") + r2 * _times(Ec, "b") + r1 / 2 * _times(Ec, "a1")
        sp = tuple(law if law is not None else s for law, s in zip(self.laws, springs))
        return (replace(E, coeffs=Et), replace(V, coeffs=Vt), replace(A, coeffs=At), sp)


def _schedule(pd: ProjectedDynamics, springs: Sequence[Spring], sides: np.ndarray
              ) -> _Schedule:
    """:class:`_Schedule` on ``pd``'s grid (its coordinate jet ``pd.coord``)."""
    if pd.coord is None:
        raise ValueError("a scheduled preset needs the dynamics' coordinate jet")
    N, m = pd.q.shape[0], len(springs)
    s, s1, s2 = pd.coord.T
    offset = np.zeros((3, N, m))
    r = np.zeros((3, N, m)); r[0] = 1.0
    weight = np.zeros((N, m))
    share = np.ones(m)
    scheduled = np.zeros(m, dtype=bool)
    laws: list[Spring | None] = [None] * m
    holding: list[PairHolding | MotorTorque | None] = [None] * m
    made: dict[int, tuple[Spring, PairHolding]] = {}
    for c, (sp, sd) in enumerate(zip(springs, sides)):
        if not isinstance(sp, AntagonisticPair):
            continue
        side = int(sd)
        if sp.schedule is None:
            offset[0, :, c] = sp.offset(side)
            holding[c] = MotorTorque(sp, side)
            weight[:, c], share[c] = 1.0, 0.0
            continue
        law = sp.spring
        assert isinstance(law, SinhSpring)
        k, a = law.gain, law.rate
        P, Ps, Pss = sp.schedule.jet(s, 2)
        p, pu, puu = P, Ps * s1, Pss * s1 ** 2 + Ps * s2
        ch, sh = np.cosh(a * p), np.sinh(a * p)
        cu = a * sh * pu
        cuu = a * a * ch * pu ** 2 + a * sh * puu
        r[0, :, c] = 1.0 / ch
        r[1, :, c] = -cu / ch ** 2
        r[2, :, c] = -cuu / ch ** 2 + 2 * cu ** 2 / ch ** 3
        offset[:, :, c] = side * np.stack([p, pu, puu])
        weight[:, c], share[c] = side * sh, 0.5
        scheduled[c] = True
        if id(sp) not in made:
            made[id(sp)] = (SinhSpring(2.0 * k, a), PairHolding(k, a))
        laws[c], holding[c] = made[id(sp)]
    return _Schedule(offset, r, scheduled, tuple(laws), weight, tuple(holding), share)


def spring_form(quantity: Quantity, pd: ProjectedDynamics, robot: Robot) -> SpringForm:
    """The :class:`SpringForm` of a quantity of :data:`SPRING_QUANTITIES` on ``pd``'s grid,
    one column per motor (:attr:`Robot.motor_joints`; one per joint without a pair).  Motor
    i of a joint's antagonistic pair: theta_i = theta_eq + side p with theta_eq = q + h(E),
    the same velocity and acceleration as theta_eq (a constant preset), the motor torque
    B theta_i'' + phi(h(E) + side p), the deflection of its spring q - theta_i."""
    quantity = Quantity(quantity)
    if quantity not in SPRING_QUANTITIES:
        raise ValueError(f"{quantity.value} does not depend on the springs")
    N = pd.q.shape[0]
    E, V, A = torque_rate_forms(pd)
    B = np.asarray(robot.motor_inertia, dtype=float)
    n = pd.q.shape[1]
    K, Bz = np.ones(n), np.zeros(n)
    lf = {q: linear_form(q, pd, K, Bz) for q in (Quantity.LINK_VELOCITY,
                                                 Quantity.LINK_ACCELERATION)}
    q_path = pd.q
    springs = tuple(robot.springs)
    pair_col = None
    offset = None
    sched = None
    E_link = E
    if robot.has_pairs:                     # the joints' forms, one column per motor
        cols, sides = robot.motor_joints, robot.motor_sides
        E, V, A = (replace(f, coeffs=f.coeffs[:, cols]) for f in (E, V, A))
        E_link = E
        lf = {k: replace(f, coeffs=f.coeffs[:, cols]) for k, f in lf.items()}
        B, q_path = B[cols], q_path[:, cols]
        springs = tuple(springs[j] for j in cols)
        offset = np.zeros((3, N, len(cols)))    # theta_i - theta_eq and its u-derivatives
        offset[0] = robot.motor_offsets
        pair_col = sides != 0
        if robot.scheduled:
            sched = _schedule(pd, springs, sides)
            offset = sched.offset
            E, V, A, springs = sched.scaled_forms(E, V, A, springs)
    m = len(springs)
    w = np.zeros((N, m, 3))
    Q = Quantity
    rate = square = None
    zeroth = None
    I = INDEX
    if quantity is Q.MOTOR_ANGLE:
        C = _empty(N, m); C[:, :, I["1"]] = q_path
        if offset is not None:
            C[:, :, I["1"]] += offset[0]
        base = LinearForm(quantity, False, C); w[:, :, 0] = 1.0
    elif quantity is Q.ELASTIC_DEFLECTION:
        C = _empty(N, m)
        if offset is not None:
            C[:, :, I["1"]] = -offset[0]
        base = LinearForm(quantity, False, C); w[:, :, 0] = -1.0
    elif quantity is Q.MOTOR_VELOCITY:
        base = replace(lf[Q.LINK_VELOCITY], quantity=quantity)
        if sched is not None:                   # + d/dt (side p) = side p_u sqrt(b)
            assert offset is not None
            C = base.coeffs.copy(); C[:, :, I["1"]] += offset[1]
            base = replace(base, coeffs=C)
        rate = V; w[:, :, 1] = 1.0
    else:
        acc = lf[Q.LINK_ACCELERATION]
        if sched is not None:                   # + side (p_uu b + p_u a1 / 2)
            assert offset is not None
            C = acc.coeffs.copy()
            C[:, :, I["b"]] += offset[2]; C[:, :, I["a1"]] += offset[1] / 2
            acc = replace(acc, coeffs=C)
        if quantity is Q.MOTOR_ACCELERATION:
            base = replace(acc, quantity=quantity)
            w[:, :, 1] = w[:, :, 2] = 1.0
        else:                                   # tau_m = B theta_ddot + tau_e
            if pair_col is None:
                base = LinearForm(quantity, False, acc.coeffs * B[None, :, None] + E.coeffs)
            elif sched is not None:             # tau_e / 2 + side sinh(a p) k cosh(a x~)
                base = LinearForm(quantity, False, acc.coeffs * B[None, :, None]
                                  + E_link.coeffs * sched.link_share[None, :, None])
                w[:, :, 0] = sched.holding_weight
                zeroth = sched.holding
            else:                               # a pair's motor: + phi(h(E) +- p) instead
                base = LinearForm(quantity, False, acc.coeffs * B[None, :, None]
                                  + E.coeffs * (~pair_col)[None, :, None])
                w[:, pair_col, 0] = 1.0
                zeroth = tuple(MotorTorque(sp, int(sd)) if isinstance(sp, AntagonisticPair)
                               else None for sp, sd in zip(springs, robot.motor_sides))
            w[:, :, 1] = w[:, :, 2] = B[None, :]
        rate, square = A, V
    return SpringForm(quantity, base, E, rate, square, w, springs, zeroth)


def signal_form(quantity: Quantity, pd: ProjectedDynamics, robot: Robot
                ) -> LinearForm | SpringForm:
    """The canonical form of ``quantity``: linear unless a nonlinear spring enters it."""
    quantity = Quantity(quantity)
    if robot.linear_springs or quantity not in SPRING_QUANTITIES:
        return linear_form(quantity, pd, robot.stiffness, robot.motor_inertia)
    return spring_form(quantity, pd, robot)


def robot_signals(pd: ProjectedDynamics, robot: Robot, b: np.ndarray, a1: np.ndarray,
                  a2: np.ndarray, a3: np.ndarray,
                  quantities: Iterable[Quantity] | None = None) -> dict[str, np.ndarray]:
    """:func:`~flextopp.core.quantities.evaluate_signals` with the robot's springs: every
    signal (or those of ``quantities``) keyed by name, arrays (points, n), SI units."""
    qs = list(Quantity if quantities is None else quantities)
    vals = evaluate_any([signal_form(q, pd, robot) for q in qs], b, a1, a2, a3)
    return {q.value: v for q, v in zip(qs, vals)}


def evaluate_any(forms: Iterable[LinearForm | SpringForm], b: np.ndarray, a1: np.ndarray,
                 a2: np.ndarray, a3: np.ndarray) -> list[np.ndarray]:
    """Values of linear and spring forms on the same points (the linear ones together)."""
    forms = list(forms)
    lin = [f for f in forms if isinstance(f, LinearForm)]
    vals = iter(evaluate_forms(lin, b, a1, a2, a3))
    return [next(vals) if isinstance(f, LinearForm) else f.evaluate(b, a1, a2, a3)
            for f in forms]


# ----------------------------------------------------------------- derivatives in the states
def _monomial_derivatives(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """mu (P, 11), d mu / dX (P, 11, 4) and the constant d^2 mu / dX^2 (11, 4, 4)."""
    P = X.shape[0]
    mu = np.ones((P, len(FACTORS)))
    d1 = np.zeros((P, len(FACTORS), 4))
    d2 = np.zeros((len(FACTORS), 4, 4))
    for k, f in enumerate(FACTORS):
        if len(f) == 1:
            mu[:, k] = X[:, f[0]]
            d1[:, k, f[0]] = 1.0
        elif len(f) == 2:
            i, j = f
            mu[:, k] = X[:, i] * X[:, j]
            d1[:, k, i] += X[:, j]
            d1[:, k, j] += X[:, i]
            d2[k, i, j] += 1.0
            d2[k, j, i] += 1.0
    return mu, d1, d2


def form_jet(C: np.ndarray, sqrt_b: np.ndarray, X: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Values (P, F), gradients (P, F, 4) and Hessians (P, F, 4, 4) in the states
    X = (b, a1, a2, a3) (P, 4) of the forms with coefficients C (P, F, 11); ``sqrt_b``
    (F,) marks the velocity-level ones (times sqrt(b))."""
    mu, d1, d2 = _monomial_derivatives(X)
    val = np.einsum("pfk,pk->pf", C, mu)
    grad = np.einsum("pfk,pkd->pfd", C, d1)
    hess = np.einsum("pfk,kde->pfde", C, d2)
    if np.any(sqrt_b):
        s = np.flatnonzero(sqrt_b)
        b = X[:, 0:1]
        rb = np.sqrt(b)
        P, g, H = val[:, s], grad[:, s], hess[:, s]
        Hn = rb[:, :, None, None] * H
        Hn[:, :, 0, :] += g / (2 * rb[:, :, None])
        Hn[:, :, :, 0] += g / (2 * rb[:, :, None])
        Hn[:, :, 0, 0] -= P / (4 * b * rb)
        gn = rb[:, :, None] * g
        gn[:, :, 0] += P / (2 * rb)
        val[:, s], grad[:, s], hess[:, s] = P * rb, gn, Hn
    return val, grad, hess


#: the inverse laws h of :class:`ClosedForms`: h(t) = t / K, h(t) = asinh(t / g) / a
LAW_LINEAR, LAW_SINH = 0, 1
#: the w0 terms' functions of :class:`ClosedForms`: h itself, a pair's motor torque
#: k sinh(a (h + offset)) (:class:`MotorTorque` of sinh springs), k cosh(a h)
#: (:class:`~flextopp.model.pairs.PairHolding`)
ZEROTH_H, ZEROTH_MOTOR_SINH, ZEROTH_HOLDING = 0, 1, 2


@dataclass(frozen=True)
class ClosedForms:
    """The laws of :class:`SpringRows` as numbers (:meth:`SpringRows.closed_forms`): per
    distinct (E, spring) q its inner slot ``slot[q]``, law ``law[q]`` (LAW_*) and parameters
    ``par[q]`` (K, 0) or (g, a); per family f its pair ``fam_pair[f]``, its w0 function
    ``zcode[f]`` (ZEROTH_*) and parameters ``zpar[f]`` (k, a, offset)."""

    slot: np.ndarray
    law: np.ndarray
    par: np.ndarray
    fam_pair: np.ndarray
    zcode: np.ndarray
    zpar: np.ndarray


def _inverse_law(s: Spring) -> tuple[int, tuple[float, float]] | None:
    """The closed form of h for :class:`ClosedForms`, or None."""
    # (the classes themselves: a subclass may have another law under the same fields)
    link = getattr(s, "_link", None) if type(s) is AntagonisticPair else s
    if type(s) is AntagonisticPair and s.schedule is not None:
        return None
    if type(link) is LinearSpring:
        return LAW_LINEAR, (link.K, 0.0)
    if type(link) is SinhSpring:
        return LAW_SINH, (link.gain, link.rate)
    return None


def _zeroth_law(z: "MotorTorque | PairHolding") -> tuple[int, tuple[float, float, float]] | None:
    """The closed form of a family's w0 function for :class:`ClosedForms`, or None."""
    if type(z) is PairHolding:
        return ZEROTH_HOLDING, (z.k, z.a, 0.0)
    if type(z) is MotorTorque and type(z.pair) is AntagonisticPair \
            and type(z.pair.spring) is SinhSpring:
        sp = z.pair.spring
        return ZEROTH_MOTOR_SINH, (sp.gain, sp.rate, z.side * z.pair.preset)
    return None


class SpringRows:
    """Many spring rows at the same P points, flattened to families f (a row's joint):
    their inner forms stacked once, the weights (P, F, 3) and each family's spring."""

    def __init__(self, forms: Sequence[tuple[SpringForm, int]], compiled: bool = True
                 ) -> None:
        """``forms``: (form, joint) per family, the forms already scaled as the solver sees
        them (every form on the same points); ``compiled``: :meth:`jets` and
        :meth:`values_from_inner` by the compiled closed forms where every law has one
        (:meth:`closed_forms`), else (and with False) by NumPy."""
        inner: list[np.ndarray] = []
        sq: list[bool] = []
        index: dict[tuple[bytes, int], int] = {}

        def slot(f: LinearForm | None, joint: int) -> int:
            """The inner form's index; equal forms (the elastic torque E of one joint in
            every row of that joint, ...) share one."""
            if f is None:
                return -1
            col = np.ascontiguousarray(f.coeffs[:, joint, :])
            key = (col.tobytes(), int(f.sqrt_b))
            if key not in index:
                index[key] = len(inner)
                inner.append(col)
                sq.append(bool(f.sqrt_b))
            return index[key]

        idx = np.array([[slot(g, j) for g in form.inner] for form, j in forms],
                       dtype=np.int64).reshape(len(forms), 4)
        self.F = len(forms)
        self.idx = idx
        self.C = np.ascontiguousarray(np.stack(inner, axis=1)) if inner else np.zeros((0, 0, 11))
        self.sq = np.array(sq, dtype=bool)
        self.weights = (np.ascontiguousarray(np.stack([form.weights[:, j, :] for form, j in forms], axis=1))
                        if forms else np.zeros((0, 0, 3)))
        self.springs = [form.springs[j] for form, j in forms]
        #: the families whose w0 term is another function of E than h (a pair's motor
        #: torque): (family, its MotorTorque)
        self._zeroth: list[tuple[int, MotorTorque | PairHolding]] = [
            (f, z) for f, (form, j) in enumerate(forms)
            if form.zeroth is not None and (z := form.zeroth[j]) is not None]
        self._l1, self._l2 = np.maximum(idx[:, 2], 0), np.maximum(idx[:, 3], 0)
        absent = np.concatenate([self.weights[:, idx[:, 2] < 0, 1].ravel(),
                                 self.weights[:, idx[:, 3] < 0, 2].ravel()])
        assert not np.any(absent), "a weight of an absent inner form must be 0"
        # h is evaluated once per distinct (E, spring): its slot and the families using it
        pairs: dict[tuple[int, int], tuple[Spring, list[int]]] = {}
        for f, s in enumerate(self.springs):
            pairs.setdefault((int(idx[f, 1]), id(s)), (s, []))[1].append(f)
        self._pairs = [(k[0], s, np.array(fs, dtype=np.int64))
                       for k, (s, fs) in pairs.items()]
        #: a spring_kernels.CompiledSprings (that module imports this one), or None
        self._fast: Any = None
        if compiled and (laws := self.closed_forms()) is not None:
            from .spring_kernels import CompiledSprings   # (loaded for such springs only)
            self._fast = CompiledSprings(self.idx, self.weights, laws)

    @property
    def compiled(self) -> Any:
        """The :class:`~flextopp.core.spring_kernels.CompiledSprings` of these rows (their
        laws' closed forms as numbers: ``idx``, ``W``, ``laws``), None when a law has none."""
        return self._fast

    def closed_forms(self) -> ClosedForms | None:
        """The laws of these rows as numbers, for a compiled evaluation of
        :meth:`inverse_jets`, :meth:`zeroth_jets` and :meth:`values_from_inner` (the banded
        solver's, :mod:`flextopp.core.spring_kernels`); None when a law has no closed
        form there (a polynomial or tabulated spring, a pair of other springs than sinh:
        their inverse is Newton's, evaluated by NumPy)."""
        found = [_inverse_law(s) for _, s, _ in self._pairs]
        laws = [law for law in found if law is not None]
        if len(laws) < len(found):
            return None
        fam_pair = np.empty(self.F, dtype=np.int64)
        for q, (_, _, fs) in enumerate(self._pairs):
            fam_pair[fs] = q
        zcode = np.zeros(self.F, dtype=np.int64)
        zpar = np.zeros((self.F, 3))
        for f, z in self._zeroth:
            law = _zeroth_law(z)
            if law is None:
                return None
            zcode[f], zpar[f] = law
        return ClosedForms(np.array([e for e, _, _ in self._pairs], dtype=np.int64),
                           np.array([law[0] for law in laws], dtype=np.int64),
                           np.array([law[1] for law in laws], dtype=np.float64
                                    ).reshape(-1, 2),
                           fam_pair, zcode, zpar)

    def jet(self, X: np.ndarray, derivatives: bool = True
            ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Values (P, F), and with ``derivatives`` gradients (P, F, 4) and Hessians
        (P, F, 4, 4) in the states X (P, 4)."""
        if not derivatives:
            return self.values_from_inner(self._values_only(X)), None, None
        v, g, H = form_jet(self.C, self.sq, X)
        base, E, L1, L2 = (self.idx[:, k] for k in range(4))
        h = self.inverse_jets(v, 4)
        z = self.zeroth_jets(v, h)
        w = self.weights
        has1, has2 = L1 >= 0, L2 >= 0
        l1 = np.where(has1[None, :], v[:, np.maximum(L1, 0)], 0.0)
        l2 = np.where(has2[None, :], v[:, np.maximum(L2, 0)], 0.0)
        w0, w1, w2 = w[:, :, 0], w[:, :, 1], w[:, :, 2]
        val = v[:, base] + w0 * z[0] + w1 * h[1] * l1 + w2 * h[2] * l2 * l2
        gE = g[:, E]
        g1 = np.where(has1[None, :, None], g[:, np.maximum(L1, 0)], 0.0)
        g2 = np.where(has2[None, :, None], g[:, np.maximum(L2, 0)], 0.0)
        # d val / d E, d val / d L1, d val / d L2
        dE = w0 * z[1] + w1 * h[2] * l1 + w2 * h[3] * l2 * l2
        d1 = w1 * h[1]
        d2 = 2.0 * w2 * h[2] * l2
        grad = g[:, base] + dE[:, :, None] * gE + d1[:, :, None] * g1 + d2[:, :, None] * g2
        # second derivatives of val in (E, L1, L2)
        eEE = w0 * z[2] + w1 * h[3] * l1 + w2 * h[4] * l2 * l2
        eE1 = w1 * h[2]
        eE2 = 2.0 * w2 * h[3] * l2
        e22 = 2.0 * w2 * h[2]
        H1 = np.where(has1[None, :, None, None], H[:, np.maximum(L1, 0)], 0.0)
        H2 = np.where(has2[None, :, None, None], H[:, np.maximum(L2, 0)], 0.0)

        def outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return a[:, :, :, None] * b[:, :, None, :]

        hess = (H[:, base] + dE[:, :, None, None] * H[:, E] + d1[:, :, None, None] * H1
                + d2[:, :, None, None] * H2 + eEE[:, :, None, None] * outer(gE, gE)
                + eE1[:, :, None, None] * (outer(gE, g1) + outer(g1, gE))
                + eE2[:, :, None, None] * (outer(gE, g2) + outer(g2, gE))
                + e22[:, :, None, None] * outer(g2, g2))
        return val, grad, hess

    def inverse_jets(self, inner: np.ndarray, order: int = 4) -> np.ndarray:
        """(5, P, F): h and its derivatives up to ``order`` (the rest 0) at each row's E,
        from the inner forms' values ``inner`` (P, Fi)."""
        h = np.zeros((5, inner.shape[0], self.F))
        for e, s, fs in self._pairs:
            h[:order + 1, :, fs] = s.jet(inner[:, e], order)[:, :, None]
        return h

    def zeroth_jets(self, inner: np.ndarray, h: np.ndarray, order: int = 2) -> np.ndarray:
        """(order + 1, P, F): the w0 term's function and its derivatives at each row's E,
        h's own (``h`` from :meth:`inverse_jets`) but where a family has another."""
        if not self._zeroth:
            return h[:order + 1]
        z = np.array(h[:order + 1])
        for f, mt in self._zeroth:          # from the family's own h (the pair's inverse)
            z[:, :, f] = mt.jet_from(h[:order + 1, :, f], order)
        return z

    def jets(self, inner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(:meth:`inverse_jets` to order 4, :meth:`zeroth_jets` to order 2) from the inner
        forms' values (P, Fi), C-contiguous."""
        if self._fast is not None:
            return self._fast.jets(inner)
        h = self.inverse_jets(inner, 4)
        return h, np.ascontiguousarray(self.zeroth_jets(inner, h))

    def values_from_inner(self, inner: np.ndarray) -> np.ndarray:
        """The rows' values (P, F) from the inner forms' values (P, Fi)."""
        if self._fast is not None:
            return self._fast.values(inner)
        h = self.inverse_jets(inner, 2)
        z0 = self.zeroth_jets(inner, h, 0)[0]
        w = self.weights
        # an absent L1 or L2 has weight 0 (spring_form): any inner value may stand in
        l1, l2 = inner[:, self._l1], inner[:, self._l2]
        return (inner[:, self.idx[:, 0]] + w[:, :, 0] * z0 + w[:, :, 1] * h[1] * l1
                + w[:, :, 2] * h[2] * l2 * l2)

    def _values_only(self, X: np.ndarray) -> np.ndarray:
        mu, _, _ = _monomial_derivatives(X)
        v = np.einsum("pfk,pk->pf", self.C, mu)
        if np.any(self.sq):
            v[:, self.sq] *= np.sqrt(X[:, 0:1])
        return v
