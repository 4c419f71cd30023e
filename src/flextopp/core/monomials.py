"""The one table of monomials in the states (b, a1, a2, a3) = (b, b', b'', b''').

Every signal is affine in these monomials (the paper's beta variables; docs/method.md): their
order is the last axis of every coefficient array.  Each monomial is given by its factor
indices into :data:`STATES`; names, the linear and product subsets and the evaluator are
derived from that one table, and every consumer (NumPy evaluation, the CasADi NLP, the lifted
program, the relaxation builder, the SCIP model) uses them.
"""

from __future__ import annotations

from typing import Callable, Sequence, TypeVar

__all__ = ["STATES", "FACTORS", "MONOMIALS", "INDEX", "LINEAR", "PRODUCTS", "monomial_values"]

#: the states of b(u) at a point, in this order
STATES: tuple[str, ...] = ("b", "a1", "a2", "a3")

#: factor indices into STATES of each monomial, in the order of the coefficient arrays
FACTORS: tuple[tuple[int, ...], ...] = ((), (0,), (1,), (2,), (3,), (0, 0), (1, 0), (2, 0),
                                        (3, 0), (1, 1), (1, 2))

#: monomial names ("1", "b", ..., "a1*b", ...)
MONOMIALS: tuple[str, ...] = tuple("*".join(STATES[i] for i in f) if f else "1"
                                   for f in FACTORS)
#: name -> position in the coefficient arrays
INDEX: dict[str, int] = {name: k for k, name in enumerate(MONOMIALS)}
#: degree-1 monomials: name -> index into STATES
LINEAR: dict[str, int] = {MONOMIALS[k]: f[0] for k, f in enumerate(FACTORS) if len(f) == 1}
#: degree-2 monomials: name -> (i, j) indices into STATES
PRODUCTS: dict[str, tuple[int, int]] = {MONOMIALS[k]: (f[0], f[1])
                                        for k, f in enumerate(FACTORS) if len(f) == 2}

T = TypeVar("T")


def monomial_values(states: Sequence[T], one: T,
                    mul: Callable[[T, T], T] = lambda x, y: x * y) -> list[T]:  # type: ignore[operator]
    """The monomials of ``states`` = (b, a1, a2, a3) in table order, for any algebra with a
    product: NumPy arrays, CasADi expressions, SCIP expressions (``one`` is the unit of that
    algebra, e.g. ``np.ones_like(b)``)."""
    out: list[T] = []
    for f in FACTORS:
        v = one
        for k, i in enumerate(f):
            v = states[i] if k == 0 else mul(v, states[i])
        out.append(v)
    return out
