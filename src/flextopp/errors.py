"""Typed errors of flextopp.

Every error raised for bad input names the *field*, the *joint* (when there is one) and the
offending *value*, so that a user can fix a case file without reading the source.  An
infeasible planning problem is *not* an error: it is a :class:`flextopp.result.Status` of the
returned plan (see :mod:`flextopp.result`).
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "FlexToppError",
    "InvalidInputError",
    "RobotModelError",
    "PathError",
    "IKError",
    "SolverError",
    "MissingExtraError",
]


class FlexToppError(Exception):
    """Base class of every error raised by flextopp."""


class InvalidInputError(FlexToppError, ValueError):
    """A user-supplied value is malformed (wrong shape, not finite, out of range ...).

    Attributes
    ----------
    field: name of the input field, e.g. ``"stiffness"`` or ``"bounds.motor_torque"``.
    joint: joint name (or index) concerned, or ``None``.
    value: the offending value.
    """

    def __init__(self, field: str, message: str, *, joint: str | int | None = None,
                 value: Any = None) -> None:
        self.field = field
        self.joint = joint
        self.value = value
        self.message = message
        where = f"{field}"
        if joint is not None:
            where += f" (joint {joint})"
        text = f"{where}: {message}"
        if value is not None:
            text += f" [got {value!r}]"
        super().__init__(text)


class RobotModelError(InvalidInputError):
    """The robot model cannot be built (missing or unparsable URDF, unknown name ...)."""


class PathError(InvalidInputError):
    """The path is malformed or is evaluated outside its domain."""


class IKError(PathError):
    """Inverse kinematics did not converge for a Cartesian path point."""


class SolverError(FlexToppError):
    """The numerical back end itself failed in a way that is not a planning status."""


class MissingExtraError(FlexToppError, ImportError):
    """An optional feature needs a package that is not installed; names the extra to install."""

    def __init__(self, feature: str, extra: str, module: str) -> None:
        self.feature = feature
        self.extra = extra
        self.module = module
        super().__init__(f"{feature} needs the optional package '{module}': "
                         f"pip install 'flextopp[{extra}]'")


def import_extra(module: str, feature: str, extra: str) -> Any:
    """Import an optional dependency, or raise :class:`MissingExtraError` naming the extra."""
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(feature, extra, module) from None
