"""Signed distances as CasADi expressions, smooth where an SQP or interior-point solver needs them.

Every function takes points as the columns of a 3×n matrix (SX, MX or DM, metres) and returns a 1×n
row of distances (metres). Each one is *conservative*: never more than the exact Euclidean distance,
so a row that holds here holds for the real geometry.

* :func:`safe_norm` is ``√(s + ε²) − ε``: smooth at 0 (where ``‖·‖`` has no gradient) and at most
  ``ε`` below the norm, never above it.
* :func:`soft_min` is ``−k·log Σ exp(−dᵢ/k)``: smooth, between ``min d − k·log n`` and ``min d``.
  It is evaluated shifted by ``min d`` so that it never overflows; the shift cancels in value and
  derivative.
"""

from __future__ import annotations

from typing import Union

import casadi as cs

#: ε of :func:`safe_norm` (m): a gradient everywhere, 1 µm below the exact norm at most
NORM_EPS = 1e-6


def safe_norm(v: cs.SX, eps: float = NORM_EPS) -> cs.SX:
    """Column norms of ``v`` (3×n → 1×n), smooth everywhere and at most ``eps`` below ``‖v‖``."""
    return cs.sqrt(cs.sum1(v * v) + eps * eps) - eps


def soft_min(d: cs.SX, k: float) -> cs.SX:
    """Smooth minimum of the entries of ``d`` (any shape → 1×1), between ``min d − k·log n`` and ``min d``.

    ``k`` (m) is the length over which the minimum's gradient turns from one entry to the next;
    ``k = 0`` gives the exact minimum (not smooth where two entries tie).
    """
    d = cs.vec(d)
    if d.numel() == 1:
        return d
    m = cs.mmin(d)
    if k <= 0:
        return m
    return m - k * cs.log(cs.sum1(cs.exp(-(d - m) / k)))


def point_sphere(P: cs.SX, center: cs.SX, radius: Union[float, cs.SX]) -> cs.SX:
    """Signed distance of the points ``P`` (3×n) to a sphere (3×1 centre, radius ≥ 0)."""
    return safe_norm(P - cs.repmat(center, 1, P.shape[1])) - radius


def point_segment(P: cs.SX, a: cs.SX, b: cs.SX) -> cs.SX:
    """Distance of the points ``P`` (3×n) to the segment from ``a`` to ``b`` (3×1 each; ``a = b`` allowed).

    The closest point's parameter is clamped to [0, 1]; the distance is continuously differentiable
    away from the segment itself.
    """
    n = P.shape[1]
    ab = b - a
    ap = P - cs.repmat(a, 1, n)
    denom = cs.fmax(cs.dot(ab, ab), 1e-18)  # a = b: t = 0, the distance to a point
    t = cs.fmin(cs.fmax((ab.T @ ap) / denom, 0.0), 1.0)
    return safe_norm(ap - ab @ t)


def point_box(P: cs.SX, center: cs.SX, half_extents: cs.SX, R: cs.SX) -> cs.SX:
    """Signed distance of the points ``P`` (3×n) to a box.

    Args:
        center: 3×1 centre (m).
        half_extents: 3×1 half sizes along the box's axes (m, ≥ 0).
        R: 3×3 rotation from the box frame to the points' frame.

    The exact Euclidean distance outside (through :func:`safe_norm`), minus the depth to the nearest
    face inside.
    """
    n = P.shape[1]
    local = R.T @ (P - cs.repmat(center, 1, n))
    q = cs.fabs(local) - cs.repmat(half_extents, 1, n)
    outside = safe_norm(cs.fmax(q, 0.0))
    inside = cs.fmin(cs.fmax(cs.fmax(q[0, :], q[1, :]), q[2, :]), 0.0)
    return outside + inside


def point_halfspace(P: cs.SX, normal: cs.SX, offset: Union[float, cs.SX]) -> cs.SX:
    """Signed distance of the points ``P`` (3×n) to the half-space ``{x : normalᵀx ≤ offset}``
    (``normal`` 3×1 of unit length, pointing out of the obstacle)."""
    return normal.T @ P - offset
