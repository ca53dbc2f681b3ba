"""A half-space obstacle: everything below a plane (a floor, a table top seen from above, a wall)."""

from __future__ import annotations

import casadi as cs
import numpy as np

from .distance_math import point_halfspace
from .obstacle import FieldValue, GeometryError, Obstacle, vector_field


class Plane(Obstacle):
    """The half-space ``{x : nᵀx ≤ offset}``: ``normal`` (3, world frame) points out of the obstacle
    into free space and is normalised here; ``offset`` (m) is the plane's signed distance from the
    origin along it. ``Plane("floor", [0, 0, 1], 0.0)`` is the floor ``z ≤ 0``."""

    kind = "plane"
    fields = ("normal", "offset")

    def __init__(self, name: str, normal: FieldValue, offset: FieldValue = 0.0):
        super().__init__(name)
        owner = f"Plane {name!r}"
        n = vector_field(normal, 3, owner, "normal")
        if isinstance(n, cs.DM):
            length = float(np.linalg.norm(np.asarray(n.full())))
            if length < 1e-9:
                raise GeometryError(f"{owner}: normal must not be zero")
            n = n / length
        else:
            n = n / cs.norm_2(n)
        self.normal = n
        self.offset = vector_field(offset, 1, owner, "offset")

    def point_distance(self, P: cs.SX) -> cs.SX:
        """Exact signed distance of the columns of ``P`` (3×n) to the half-space."""
        return point_halfspace(P, self.normal, self.offset)
