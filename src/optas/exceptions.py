"""Specific errors raised by optas, so callers can catch exactly what went wrong."""

from __future__ import annotations

import difflib
from typing import Iterable


class OptasError(Exception):
    """Base class of every optas error."""


class URDFError(OptasError, ValueError):
    """A robot description could not be read or is inconsistent."""


class JointTypeNotSupported(URDFError, NotImplementedError):
    """A URDF joint type optas cannot model (e.g. ``planar``)."""


class UnknownNameError(OptasError, KeyError):
    """A link, joint, model, variable or parameter name that does not exist."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ShapeError(OptasError, ValueError):
    """An array whose shape does not match what was expected."""


class ProblemTypeError(OptasError, TypeError, AssertionError):
    """A solver was given a problem type it cannot solve.

    Also an ``AssertionError``, which is what the published package raises there.
    """


class SolverNotAvailableError(OptasError, ImportError):
    """A solver plugin or package that is not installed here."""


class UnknownSolverError(SolverNotAvailableError, ValueError, TypeError):
    """A solver or method name that does not exist.

    Also a ``ValueError`` (what the published package raises for an unknown CasADi plugin) and a
    ``TypeError`` (what it raises for an unknown SciPy method on a constrained problem).
    """


def closest_names(name: str, candidates: Iterable[str], n: int = 3) -> str:
    """Human-readable hint listing the candidates closest to ``name``."""
    candidates = list(candidates)
    close = difflib.get_close_matches(str(name), candidates, n=n, cutoff=0.0)
    return ", ".join(repr(c) for c in close) if close else "(none)"


def unknown_name(kind: str, name: str, candidates: Iterable[str]) -> UnknownNameError:
    """Build an :class:`UnknownNameError` that names the closest valid names."""
    candidates = list(candidates)
    return UnknownNameError(
        f"unknown {kind} {name!r}; closest valid names: {closest_names(name, candidates)}"
        f" ({len(candidates)} {kind}s in all)"
    )


class UnknownOptionError(UnknownNameError, ValueError):
    """A solver option the solver does not have (also a ``ValueError``: a bad argument of ``setup``)."""


class SolveError(OptasError, RuntimeError):
    """A solve that failed, raised by ``solve()`` when the solver was made with ``error_on_fail=True``.

    Attributes:
        status: the :class:`~optas.solvers.status.SolveStatus` of the failed solve (what failed,
            in words; the backend's statistics; what was returned).
        solver: the solver, usable for the next solve.
    """

    def __init__(self, message: str, status=None, solver=None):
        super().__init__(message)
        self.status = status
        self.solver = solver


class InfeasibleError(SolveError):
    """A solve whose bounds cannot hold together: a fixed value outside its limits, a variable fixed
    at two values, or a lower bound above its upper bound beyond the feasibility tolerance.

    Attributes:
        conflicts: the :class:`~optas.bounds.BoundConflict` records, each naming the entry, the
            values and the constraints (and builder methods) they came from.
    """

    def __init__(self, message: str, status=None, solver=None, conflicts=()):
        super().__init__(message, status, solver)
        self.conflicts = list(conflicts)


class MeasurementBrokeRowError(SolveError):
    """A solve whose answer holds every row it can change, while a row that no decision can change
    (one that depends only on parameters and on variables they fix, such as the measured state and
    the step the dynamics fix from it) is broken.

    Attributes:
        rows: ``(row name, amount)`` of each broken row (amount in the row's own units, > 0).
    """

    def __init__(self, message: str, status=None, solver=None, rows=()):
        super().__init__(message, status, solver)
        self.rows = list(rows)


class NonFiniteValueError(OptasError, ValueError):
    """A seed or parameter value that is NaN or infinite where the problem uses it."""


class InputLimitError(OptasError, ValueError):
    """Input larger, longer or deeper than a bound its receiver sets (e.g. a YAML file of megabytes)."""


class NotAllowedError(OptasError, PermissionError):
    """A request for something its receiver's operator did not allow (e.g. a controller the ROS host may not load)."""


class UnknownRobotError(UnknownNameError):
    """A robot name that is not among the descriptions optas ships (:mod:`optas.robots`)."""


class InputTypeError(OptasError, TypeError, AssertionError):
    """An argument of a type the call does not take.

    Also an ``AssertionError``, which is what the published package raises
    there, so scripts that catch that keep working.
    """


class UnsafeCacheError(NotAllowedError):
    """A cache of compiled code (``$OPTAS_CACHE_DIR``) that another user owns or others may write to.

    optas loads native code from it by names anyone can compute, so it is used only when it is as
    private as ssh wants a user's keys. The compile paths do not raise it: they warn
    (:class:`UnsafeCacheWarning`) and run interpreted.
    """


class UnsafeCacheWarning(UserWarning):
    """Compiled code not used because its cache is unsafe (see :class:`UnsafeCacheError`).

    A ``UserWarning``, not a ``RuntimeWarning``: the compile paths turn their own RuntimeWarnings
    (a failed compile) into a quiet fall-back, and this one must reach the user.
    """
