"""Spatial maths on CasADi types: rotations, homogeneous transforms, quaternions.

Every function accepts Python lists/tuples, numbers, NumPy arrays, ``casadi.DM``,
``casadi.SX`` and ``casadi.MX``. Numeric input gives ``DM``; symbolic input gives
the symbolic type. Angles are in radians, translations in the caller's units
(metres for URDF models). Rotation matrices map vectors from the rotated
(child) frame into the reference (parent) frame.
"""

from __future__ import annotations

import functools
import inspect
from typing import Any, Callable, Union

import casadi as cs
import numpy as np
from casadi import cos, sin, vec  # noqa: F401  (exported, see __all__)

from .exceptions import InputTypeError

__all__ = [
    "cs",
    "pi",
    "eps",
    "ArrayType",
    "CasADiArrayType",
    "arrayify_args",
    "I3",
    "I4",
    "angvec2r",
    "r2t",
    "rotx",
    "roty",
    "rotz",
    "rpy2r",
    "rt2tr",
    "skew",
    "t2r",
    "transl",
    "invt",
    "unit",
    "Quaternion",
    # casadi's, which the published module's star import also gives
    "sin",
    "cos",
    "vec",
]

pi: float = np.pi
eps: float = np.finfo(float).eps

CasADiArrayType = Union[cs.DM, cs.SX, cs.MX]
ArrayType = Union[CasADiArrayType, np.ndarray, list, tuple, float, int]

_ARRAY_LIKE = (list, tuple, np.ndarray, float, int, np.number, cs.DM, cs.SX, cs.MX)


_CASADI_TYPES = (cs.DM, cs.SX, cs.MX)


def _sequence_to_casadi(value: Union[list, tuple]) -> Any:
    """Convert a (possibly nested) list/tuple to a CasADi array.

    A flat sequence of scalars (numbers, or 1×1 DM/SX/MX) becomes a column;
    a sequence of sequences (or of 1-D NumPy arrays) is a matrix given row by
    row, as in NumPy; a sequence of CasADi vectors is stacked vertically.
    """
    try:
        return cs.horzcat(value)  # fast path: flat numeric sequence
    except (NotImplementedError, RuntimeError, TypeError):
        pass
    row_like = all(
        isinstance(e, (list, tuple)) or (isinstance(e, np.ndarray) and e.ndim == 1) for e in value
    )
    parts = [_to_casadi(e) for e in value]
    if any(not isinstance(p, _CASADI_TYPES) for p in parts):
        raise TypeError(f"cannot convert {value!r} to a CasADi array")
    if row_like:
        return cs.vertcat(*(cs.vec(p).T for p in parts))
    return cs.vertcat(*parts)


def _to_casadi(value: Any) -> Any:
    """Convert an array-like value to a CasADi array (lists → columns); pass others through."""
    if isinstance(value, (str, bool)) or value is None:
        return value
    if isinstance(value, _CASADI_TYPES):
        return value
    if isinstance(value, np.ndarray) and value.dtype == object:
        return _sequence_to_casadi(value.tolist()) if value.ndim else _to_casadi(value.item())
    if isinstance(value, (list, tuple)):
        return _sequence_to_casadi(value)
    if isinstance(value, _ARRAY_LIKE):
        return cs.horzcat(value)
    return value


def arrayify_args(fun: Callable) -> Callable:
    """Decorator: convert every array-like argument to a CasADi array.

    Positional arguments, keyword arguments and array-like defaults are passed
    through ``casadi.horzcat``, so a list becomes a column ``DM``. Nested
    lists/tuples are matrices given row by row (as in NumPy), and a list
    holding symbols (``[0, 0, theta]``) becomes an ``SX``/``MX`` column.
    Strings, booleans and ``None`` are left alone.
    """
    signature = inspect.signature(fun)

    @functools.wraps(fun)
    def wrapper(*args, **kwargs):
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        for name, value in bound.arguments.items():
            kind = signature.parameters[name].kind
            if kind is inspect.Parameter.VAR_POSITIONAL:
                bound.arguments[name] = tuple(_to_casadi(v) for v in value)
            elif kind is inspect.Parameter.VAR_KEYWORD:
                bound.arguments[name] = {k: _to_casadi(v) for k, v in value.items()}
            else:
                bound.arguments[name] = _to_casadi(value)
        return fun(*bound.args, **bound.kwargs)

    return wrapper


def I3() -> cs.DM:
    """3×3 identity matrix."""
    return cs.DM.eye(3)


def I4() -> cs.DM:
    """4×4 identity matrix (the identity homogeneous transform)."""
    return cs.DM.eye(4)


@arrayify_args
def skew(v: ArrayType) -> CasADiArrayType:
    """Skew-symmetric matrix of a scalar (2×2) or of a 3-vector (3×3, ``skew(a) @ b = a × b``)."""
    if v.numel() == 1:
        return cs.vertcat(cs.horzcat(0, -v), cs.horzcat(v, 0))
    if v.numel() == 3:
        return cs.vertcat(
            cs.horzcat(0, -v[2], v[1]),
            cs.horzcat(v[2], 0, -v[0]),
            cs.horzcat(-v[1], v[0], 0),
        )
    raise ValueError(f"skew expects a scalar or a 3-vector, got shape {v.shape}")


@arrayify_args
def unit(v: ArrayType) -> CasADiArrayType:
    """Vector scaled to unit Euclidean length."""
    return v / cs.norm_fro(v)


@arrayify_args
def rotx(theta: ArrayType) -> CasADiArrayType:
    """Rotation about the x-axis by ``theta`` radians (3×3)."""
    c, s = cs.cos(theta), cs.sin(theta)
    return cs.vertcat(cs.horzcat(1, 0, 0), cs.horzcat(0, c, -s), cs.horzcat(0, s, c))


@arrayify_args
def roty(theta: ArrayType) -> CasADiArrayType:
    """Rotation about the y-axis by ``theta`` radians (3×3)."""
    c, s = cs.cos(theta), cs.sin(theta)
    return cs.vertcat(cs.horzcat(c, 0, s), cs.horzcat(0, 1, 0), cs.horzcat(-s, 0, c))


@arrayify_args
def rotz(theta: ArrayType) -> CasADiArrayType:
    """Rotation about the z-axis by ``theta`` radians (3×3)."""
    c, s = cs.cos(theta), cs.sin(theta)
    return cs.vertcat(cs.horzcat(c, -s, 0), cs.horzcat(s, c, 0), cs.horzcat(0, 0, 1))


@arrayify_args
def angvec2r(theta: ArrayType, v: ArrayType) -> CasADiArrayType:
    """Rotation by ``theta`` radians about axis ``v`` (normalised here), Rodrigues' formula."""
    k = unit(v)
    K = skew(k)
    return cs.DM.eye(3) + cs.sin(theta) * K + (1 - cs.cos(theta)) * (K @ K)


_RPY_ORDERS = {
    "zyx": "zyx",
    "vehicle": "zyx",
    "xyz": "xyz",
    "arm": "xyz",
    "yxz": "yxz",
    "camera": "yxz",
}


@arrayify_args
def rpy2r(rpy: ArrayType, opt: str = "zyx") -> CasADiArrayType:
    """Rotation matrix from roll, pitch, yaw (radians).

    ``opt="zyx"``/``"vehicle"`` (default, the URDF convention): ``Rz(yaw) Ry(pitch) Rx(roll)``;
    ``"xyz"``/``"arm"``: ``Rx(yaw) Ry(pitch) Rz(roll)``;
    ``"yxz"``/``"camera"``: ``Ry(yaw) Rx(pitch) Rz(roll)``.
    """
    if opt not in _RPY_ORDERS:
        raise ValueError(f"rpy2r: unknown order {opt!r}; expected one of {sorted(_RPY_ORDERS)}")
    if rpy.numel() != 3:
        raise ValueError(f"rpy2r expects 3 angles (roll, pitch, yaw), got shape {rpy.shape}")
    r, p, y = rpy[0], rpy[1], rpy[2]
    order = _RPY_ORDERS[opt]
    if order == "zyx":
        return rotz(y) @ roty(p) @ rotx(r)
    if order == "xyz":
        return rotx(y) @ roty(p) @ rotz(r)
    return roty(y) @ rotx(p) @ rotz(r)


@arrayify_args
def r2t(R: ArrayType) -> CasADiArrayType:
    """Homogeneous transform (4×4) with rotation ``R`` and zero translation."""
    return rt2tr(R, cs.DM.zeros(3))


@arrayify_args
def rt2tr(R: ArrayType, t: ArrayType) -> CasADiArrayType:
    """Homogeneous transform (4×4) from rotation ``R`` (3×3) and translation ``t`` (3×1)."""
    return cs.vertcat(cs.horzcat(R, cs.vec(t)), cs.DM([[0.0, 0.0, 0.0, 1.0]]))


@arrayify_args
def t2r(T: ArrayType) -> CasADiArrayType:
    """Rotation part (3×3) of a homogeneous transform."""
    return T[:3, :3]


@arrayify_args
def transl(T: ArrayType) -> CasADiArrayType:
    """Translation part (3×1) of a homogeneous transform."""
    return T[:3, 3]


@arrayify_args
def invt(T: ArrayType) -> CasADiArrayType:
    """Inverse of a homogeneous transform in closed form: ``[Rᵀ, -Rᵀt; 0, 1]``."""
    R = T[:3, :3]
    t = T[:3, 3]
    return rt2tr(R.T, -R.T @ t)


class Quaternion:
    """Unit quaternion ``x i + y j + z k + w``, stored in **xyzw** order.

    Multiplication keeps the convention of the published OpTaS: ``a * b`` is
    the quaternion of the rotation ``R(b) @ R(a)``, i.e. the Hamilton product
    ``b ⊗ a`` (apply ``a`` first, then ``b``).
    """

    def __init__(self, x: ArrayType, y: ArrayType, z: ArrayType, w: ArrayType):
        self._q = cs.vertcat(x, y, z, w)

    def split(self) -> list:
        """The four components ``[x, y, z, w]`` (a list, as the published package returns)."""
        return [self._q[0], self._q[1], self._q[2], self._q[3]]

    def __mul__(self, other: "Quaternion") -> "Quaternion":
        """``self * other``: the rotation ``R(other) @ R(self)`` (Hamilton ``other ⊗ self``)."""
        if not isinstance(other, Quaternion):
            raise InputTypeError(f"a Quaternion multiplies only another Quaternion, not {type(other).__name__}")
        # Hamilton product other ⊗ self: rotation R(other) @ R(self).
        x0, y0, z0, w0 = other.split()
        x1, y1, z1, w1 = self.split()
        return Quaternion(
            w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
            w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
            w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
            w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
        )

    def sumsqr(self) -> CasADiArrayType:
        """Squared norm ``x² + y² + z² + w²``."""
        return cs.sumsqr(self._q)

    def inv(self) -> "Quaternion":
        """Inverse quaternion (conjugate divided by the squared norm)."""
        x, y, z, w = self.split()
        n = self.sumsqr()
        return Quaternion(-x / n, -y / n, -z / n, w / n)

    def getquat(self) -> CasADiArrayType:
        """Quaternion as a 4×1 column, xyzw."""
        return self._q

    def getrpy(self) -> CasADiArrayType:
        """Roll, pitch, yaw (radians, URDF convention ``Rz(y) Ry(p) Rx(r)``), 3×1.

        Pitch lies in ``[-π/2, π/2]``, roll and yaw in ``(-π, π]``. The angles
        come from the half-sum ``(r + y)/2`` and half-difference ``(r - y)/2``
        (each an ``atan2`` of quaternion components) and from the pitch as
        ``2 atan2(a, b) - π/2``, so the result is exact up to rounding even
        at or near gimbal lock (pitch ``±π/2``, where the sign of the pitch is
        kept and only ``r - y`` resp. ``r + y`` is determined), and does not
        depend on the norm or the sign of the quaternion.
        """
        x, y, z, w = self.split()
        # With half angles (r, p, y)/2 one has, for a unit quaternion,
        #   w + y = (cos p/2 + sin p/2) cos((r - y)/2),  x - z = (…) sin((r - y)/2),
        #   w - y = (cos p/2 - sin p/2) cos((r + y)/2),  x + z = (…) sin((r + y)/2).
        a = cs.sqrt((w + y) ** 2 + (x - z) ** 2)  # √2 sin(p/2 + π/4) ≥ 0
        b = cs.sqrt((w - y) ** 2 + (x + z) ** 2)  # √2 cos(p/2 + π/4) ≥ 0
        half_diff = cs.atan2(x - z, w + y)
        half_sum = cs.atan2(x + z, w - y)
        pitch = 2 * cs.atan2(a, b) - 0.5 * np.pi
        roll = half_sum + half_diff
        yaw = half_sum - half_diff
        roll = cs.atan2(cs.sin(roll), cs.cos(roll))
        yaw = cs.atan2(cs.sin(yaw), cs.cos(yaw))
        return cs.vertcat(roll, pitch, yaw)

    def getrotm(self) -> CasADiArrayType:
        """Rotation matrix (3×3) of this quaternion, which must have unit norm.

        The matrix maps vectors from the rotated frame into the reference frame.
        """
        x, y, z, w = self.split()
        return cs.vertcat(
            cs.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            cs.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            cs.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
        )

    @staticmethod
    @arrayify_args
    def fromrpy(rpy: ArrayType) -> "Quaternion":
        """Quaternion of roll, pitch, yaw (radians, URDF convention)."""
        r, p, y = 0.5 * rpy[0], 0.5 * rpy[1], 0.5 * rpy[2]
        cr, sr = cs.cos(r), cs.sin(r)
        cp, sp = cs.cos(p), cs.sin(p)
        cy, sy = cs.cos(y), cs.sin(y)
        return Quaternion(
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        )

    @staticmethod
    @arrayify_args
    def fromvec(q: ArrayType) -> "Quaternion":
        """Quaternion from a 4-vector in xyzw order."""
        return Quaternion(q[0], q[1], q[2], q[3])

    @staticmethod
    @arrayify_args
    def fromangvec(theta: ArrayType, v: ArrayType) -> "Quaternion":
        """Quaternion of a rotation by ``theta`` radians about axis ``v`` (normalised here)."""
        k = unit(v)
        s = cs.sin(0.5 * theta)
        return Quaternion(s * k[0], s * k[1], s * k[2], cs.cos(0.5 * theta))

    def __repr__(self) -> str:
        return f"Quaternion(xyzw={self._q})"
