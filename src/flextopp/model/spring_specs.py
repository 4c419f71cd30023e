"""Springs from their case-file tables (``[robot.spring]``, per joint): every law by name."""

from __future__ import annotations

import math
from typing import Any


from ..errors import InvalidInputError

from .pairs import AntagonisticPair
from .springs import LinearSpring, PolynomialSpring, SinhSpring, TabulatedSpring, Spring, positive

__all__ = ["spring_from_spec", "LAWS"]


LAWS = ("linear", "polynomial", "sinh", "qbmove", "vsa", "pair", "table")


def spring_from_spec(spec: dict[str, Any], joint: str | None = None) -> Spring:
    """A spring from its case-file table: ``law`` = linear (stiffness), polynomial
    (coefficients), sinh (gain, rate), qbmove (k, a, preset: an antagonistic sinh pair at a
    fixed preset, driven by one motor: the pair's common mode), vsa (k, a, preset: the same
    pair with its two motors, :class:`AntagonisticPair`; its preset a number or a table
    ``{s = [...], p = [...]}``, the preset along the path), pair (spring: another law's table,
    preset: two motors, each with that spring) or table (deflection, torque)."""
    law = spec.get("law")
    keys = {"linear": {"stiffness"}, "polynomial": {"coefficients"}, "sinh": {"gain", "rate"},
            "qbmove": {"k", "a", "preset"}, "vsa": {"k", "a", "preset"},
            "pair": {"spring", "preset"}, "table": {"deflection", "torque"}}
    if law not in keys:
        raise InvalidInputError("robot.spring.law", f"unknown spring law; use one of "
                                f"{list(LAWS)}", joint=joint, value=law)
    given = set(spec) - {"law"}
    if given != keys[law]:
        missing, extra = sorted(keys[law] - given), sorted(given - keys[law])
        what = (f"missing {missing}" if missing else "") + \
               ("; " if missing and extra else "") + (f"unknown {extra}" if extra else "")
        raise InvalidInputError("robot.spring", f"law {law!r} takes {sorted(keys[law])}: "
                                f"{what}", joint=joint, value=sorted(given))
    try:
        if law == "linear":
            return LinearSpring(spec["stiffness"])
        if law == "polynomial":
            return PolynomialSpring(tuple(spec["coefficients"]))
        if law == "sinh":
            return SinhSpring(spec["gain"], spec["rate"])
        if law in ("qbmove", "vsa"):
            k = positive("robot.spring.k", spec["k"], joint)
            a = positive("robot.spring.a", spec["a"], joint)
            if law == "vsa" and isinstance(spec["preset"], dict):    # p(s): a schedule
                tab = spec["preset"]
                if set(tab) != {"s", "p"}:
                    raise InvalidInputError("robot.spring.preset", "a preset along the "
                                            "path is a table {s = [...], p = [...]}",
                                            joint=joint, value=sorted(tab))
                return AntagonisticPair.scheduled(SinhSpring(k, a), tab["s"], tab["p"])
            p = float(spec["preset"])
            if not math.isfinite(p) or p < 0:
                raise InvalidInputError("robot.spring.preset", "must be a non-negative "
                                        "number (rad)", joint=joint, value=spec["preset"])
            if law == "vsa":
                return AntagonisticPair(SinhSpring(k, a), p)
            return SinhSpring.antagonistic(k, a, p)
        if law == "pair":
            inner = spec["spring"]
            if not isinstance(inner, dict) or inner.get("law") in ("pair", "vsa", "qbmove"):
                raise InvalidInputError("robot.spring.spring", "expected the table of one "
                                        "spring of the pair (linear, polynomial, sinh or "
                                        "table)", joint=joint, value=inner)
            return AntagonisticPair(spring_from_spec(inner, joint), spec["preset"])
        return TabulatedSpring(tuple(spec["deflection"]), tuple(spec["torque"]))
    except InvalidInputError as exc:
        if exc.joint is None and joint is not None:
            raise InvalidInputError(exc.field, exc.message, joint=joint,
                                    value=exc.value) from None
        raise
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("robot.spring", f"bad parameters for law {law!r}: {exc}",
                                joint=joint, value=spec) from None


