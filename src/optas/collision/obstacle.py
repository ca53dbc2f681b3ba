"""The obstacle base class: a named shape whose signed distance to points is a CasADi expression.

An obstacle's sizes and pose may be numbers or builder parameters (``SX``), so a controller can move
it every cycle through ``reset_parameters``. Numbers are checked where they are given (a negative
radius, a wrong shape, NaN); parameters are checked for shape only.
"""

from __future__ import annotations

import abc
from typing import Callable, ClassVar, Dict, List, Optional, Sequence, Union

import casadi as cs
import numpy as np

from ..exceptions import ShapeError

#: a value an obstacle field takes: numbers (list, tuple, ndarray, DM) or a symbolic expression
FieldValue = Union[float, Sequence[float], np.ndarray, cs.DM, cs.SX]


class GeometryError(ValueError):
    """A size, pose or name of a collision shape that cannot be right (negative radius, NaN, duplicate)."""


class Obstacle(abc.ABC):
    """A named shape in the world frame that the robot must keep clear of.

    Subclasses implement :meth:`point_distance` and list their fields in :attr:`fields`.
    """

    #: short name of the shape kind (``"sphere"``, ``"box"``, ...), for messages and drawings
    kind: ClassVar[str]
    #: the attributes that hold the shape's sizes and pose, in order
    fields: ClassVar[Sequence[str]]

    def __init__(self, name: str):
        if not isinstance(name, str) or not name:
            raise GeometryError(f"an obstacle name must be a non-empty string, got {name!r}")
        self.name = name

    @abc.abstractmethod
    def point_distance(self, P: cs.SX) -> cs.SX:
        """Signed distance (m) of each column of ``P`` (3×n, world frame) to this obstacle: positive
        outside, negative inside; a 1×n row, never above the exact distance."""

    def sphere_distance(self, centers: cs.SX, radii: cs.SX) -> cs.SX:
        """Signed distance (m) of spheres (3×n centres, 1×n radii) to this obstacle (1×n)."""
        return self.point_distance(centers) - radii

    def symbols(self) -> List[cs.SX]:
        """The symbols (builder parameters) the obstacle's fields depend on."""
        out: Dict[str, cs.SX] = {}
        for f in self.fields:
            v = getattr(self, f)
            if isinstance(v, cs.SX) and not v.is_constant():
                for s in cs.symvar(v):
                    out.setdefault(s.name(), s)
        return list(out.values())

    def is_symbolic(self) -> bool:
        """True when a field depends on parameters."""
        return bool(self.symbols())

    def evaluated(self, value_of: Callable[[cs.SX], np.ndarray]) -> "Obstacle":
        """A copy with numbers in every field: ``value_of(expr)`` evaluates a symbolic field (e.g. at
        a solver's parameters)."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        for f in self.fields:
            v = getattr(self, f)
            if isinstance(v, cs.SX):
                setattr(new, f, cs.DM(np.asarray(value_of(v), dtype=float).reshape(v.shape, order="F")))
        return new

    def numbers(self, field: str) -> np.ndarray:
        """A numeric field as an array (``ValueError`` for a symbolic one: evaluate it first)."""
        v = getattr(self, field)
        if isinstance(v, cs.SX):
            if not v.is_constant():
                raise ValueError(f"{self.kind} {self.name!r}: {field} depends on parameters; call evaluated() first")
            v = cs.evalf(v)
        return np.asarray(cs.DM(v).full(), dtype=float).squeeze()

    def __repr__(self) -> str:
        def show(v: FieldValue) -> str:
            if isinstance(v, cs.SX) and not v.is_constant():
                return "<parameter>"
            a = np.asarray(cs.DM(v).full()).squeeze()
            return np.array2string(a, precision=4, separator=", ") if a.ndim else f"{float(a):.4g}"
        inner = ", ".join(f"{f}={show(getattr(self, f))}" for f in self.fields)
        return f"{type(self).__name__}({self.name!r}, {inner})"


def vector_field(value: FieldValue, n: int, owner: str, field: str) -> Union[cs.DM, cs.SX]:
    """``value`` as an n×1 DM (numbers, checked finite) or SX (checked for shape)."""
    if isinstance(value, cs.MX):
        raise TypeError(f"{owner}: {field} must be numbers or SX parameters, not MX")
    if isinstance(value, cs.SX):
        v = cs.vec(value) if (value.shape[0] == 1 or value.shape[1] == 1) else value
        if v.shape != (n, 1):
            raise ShapeError(f"{owner}: {field} must have {n} entries, got shape {value.shape}")
        return v
    a = np.asarray(cs.DM(value).full() if isinstance(value, cs.DM) else value, dtype=float)
    if a.size != n:
        raise ShapeError(f"{owner}: {field} must have {n} entries, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise GeometryError(f"{owner}: {field} must be finite, got {a.ravel().tolist()}")
    return cs.DM(a.reshape(n))


def length_field(value: FieldValue, owner: str, field: str, n: int = 1) -> Union[cs.DM, cs.SX]:
    """A non-negative length (or n of them), metres."""
    v = vector_field(value, n, owner, field)
    if isinstance(v, cs.DM) and np.any(np.asarray(v.full()) < 0):
        raise GeometryError(f"{owner}: {field} must be ≥ 0 (metres), got {np.asarray(v.full()).ravel().tolist()}")
    return v


def rotation_field(value: Optional[FieldValue], owner: str) -> Union[cs.DM, cs.SX]:
    """A 3×3 rotation matrix (numbers checked orthonormal with determinant +1) or SX."""
    if value is None:
        return cs.DM.eye(3)
    if isinstance(value, cs.SX):
        if value.shape != (3, 3):
            raise ShapeError(f"{owner}: rotation must be 3×3, got shape {value.shape}")
        return value
    R = np.asarray(cs.DM(value).full() if isinstance(value, cs.DM) else value, dtype=float)
    if R.shape != (3, 3):
        raise ShapeError(f"{owner}: rotation must be 3×3, got shape {R.shape}")
    if not np.all(np.isfinite(R)) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise GeometryError(f"{owner}: rotation must be a rotation matrix (orthonormal, det +1), got {R.tolist()}")
    return cs.DM(R)


def check_unique_names(obstacles: Sequence[Obstacle]) -> None:
    """Refuse two obstacles of one name (their rows and messages would be ambiguous)."""
    seen: Dict[str, Obstacle] = {}
    for o in obstacles:
        if not isinstance(o, Obstacle):
            raise TypeError(f"expected optas.collision obstacles (Sphere, Box, Capsule, Plane, Points), got "
                            f"{type(o).__name__}")
        if o.name in seen:
            raise GeometryError(f"obstacle name {o.name!r} is used twice ({seen[o.name]!r} and {o!r}); "
                                "every obstacle needs a name of its own")
        seen[o.name] = o
