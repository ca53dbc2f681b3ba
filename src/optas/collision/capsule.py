"""A capsule obstacle: a segment swept by a ball (a post, a bar, a human's forearm)."""

from __future__ import annotations

import casadi as cs

from .distance_math import point_segment
from .obstacle import FieldValue, Obstacle, length_field, vector_field


class Capsule(Obstacle):
    """The points within ``radius`` (m, ≥ 0) of the segment from ``p0`` to ``p1`` (3 each, world, m)."""

    kind = "capsule"
    fields = ("p0", "p1", "radius")

    def __init__(self, name: str, p0: FieldValue, p1: FieldValue, radius: FieldValue):
        super().__init__(name)
        owner = f"Capsule {name!r}"
        self.p0 = vector_field(p0, 3, owner, "p0")
        self.p1 = vector_field(p1, 3, owner, "p1")
        self.radius = length_field(radius, owner, "radius")

    def point_distance(self, P: cs.SX) -> cs.SX:
        """Exact signed distance of the columns of ``P`` (3×n) to the capsule."""
        return point_segment(P, self.p0, self.p1) - self.radius
