"""A point-cloud obstacle: thousands of points (a depth sensor's), each a small ball.

Its rows do not grow with the cloud: each link keeps a few (ball, point) pairs, chosen when the
problem is solved (:class:`~optas.collision.selected_pairs.CloudSelection`), and the answer is
checked against every point. The cloud is given to ``reset_parameters`` under the obstacle's name, any
number of points each cycle.
"""

from __future__ import annotations

from typing import Any

import casadi as cs
import numpy as np

from ..exceptions import ShapeError
from .obstacle import GeometryError, Obstacle


def as_points(value: Any, owner: str) -> np.ndarray:
    """An (n, 3) float array of finite points from n×3 or 3×n numbers (n ≥ 0)."""
    if isinstance(value, (cs.SX, cs.MX)):
        raise TypeError(f"{owner}: points must be numbers (a point cloud is given at solve time), not "
                        f"{type(value).__name__}")
    a = np.asarray(value.full() if isinstance(value, cs.DM) else value, dtype=float)
    if a.ndim == 1 and a.size == 3:
        a = a[None, :]
    if a.ndim != 2 or 3 not in a.shape:
        raise ShapeError(f"{owner}: expected n×3 (or 3×n) points, got shape {a.shape}")
    if a.shape[1] != 3:
        a = a.T
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise GeometryError(f"{owner}: point {bad} is {a[bad].tolist()}; every point must be finite")
    return np.ascontiguousarray(a)


class Points(Obstacle):
    """A point cloud: ``points`` (n×3 or 3×n, world frame, m; n may be 0), each a ball of ``radius``
    (m, ≥ 0: the sensor's noise, or the voxel size)."""

    kind = "points"
    fields = ("radius",)

    def __init__(self, name: str, points: Any = (), radius: float = 0.0):
        super().__init__(name)
        owner = f"Points {name!r}"
        self.points = as_points(np.zeros((0, 3)) if len(np.asarray(points)) == 0 else points, owner)
        r = float(radius)
        if not (r >= 0 and np.isfinite(r)):
            raise GeometryError(f"{owner}: radius must be ≥ 0 (metres), got {radius!r}")
        self.radius = r

    def point_distance(self, P: cs.SX) -> cs.SX:
        """Exact signed distance of the columns of ``P`` (3×n) to the cloud it was made with, over every
        point (a check on small clouds; the builder's rows choose points at solve time instead)."""
        from .distance_math import safe_norm

        n = P.shape[1]
        if not len(self.points):
            return cs.DM.inf(1, n)
        D = cs.vertcat(*[safe_norm(P - cs.repmat(cs.DM(pt), 1, n)) for pt in self.points])
        return cs.horzcat(*[cs.mmin(D[:, j]) for j in range(n)]) - self.radius

    def __repr__(self) -> str:
        return f"Points({self.name!r}, {len(self.points)} points, radius={self.radius:g})"
