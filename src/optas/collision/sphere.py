"""A spherical obstacle."""

from __future__ import annotations

import casadi as cs

from .distance_math import point_sphere
from .obstacle import FieldValue, Obstacle, length_field, vector_field


class Sphere(Obstacle):
    """A ball: ``position`` (3, world frame, m) and ``radius`` (m, ≥ 0)."""

    kind = "sphere"
    fields = ("position", "radius")

    def __init__(self, name: str, position: FieldValue, radius: FieldValue):
        super().__init__(name)
        owner = f"Sphere {name!r}"
        self.position = vector_field(position, 3, owner, "position")
        self.radius = length_field(radius, owner, "radius")

    def point_distance(self, P: cs.SX) -> cs.SX:
        """Exact signed distance of the columns of ``P`` (3×n) to the ball."""
        return point_sphere(P, self.position, self.radius)
