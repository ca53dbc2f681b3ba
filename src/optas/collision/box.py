"""A box obstacle (oriented)."""

from __future__ import annotations

from typing import Optional

import casadi as cs

from .distance_math import point_box
from .obstacle import FieldValue, Obstacle, length_field, rotation_field, vector_field


class Box(Obstacle):
    """A box: centre ``position`` (3, world frame, m), ``half_extents`` (3, m, ≥ 0, along the box's
    axes) and ``rotation`` (3×3 from the box frame to the world; identity by default)."""

    kind = "box"
    fields = ("position", "half_extents", "rotation")

    def __init__(self, name: str, position: FieldValue, half_extents: FieldValue,
                 rotation: Optional[FieldValue] = None):
        super().__init__(name)
        owner = f"Box {name!r}"
        self.position = vector_field(position, 3, owner, "position")
        self.half_extents = length_field(half_extents, owner, "half_extents", 3)
        self.rotation = rotation_field(rotation, owner)

    def point_distance(self, P: cs.SX) -> cs.SX:
        """Exact signed distance of the columns of ``P`` (3×n) to the box."""
        return point_box(P, self.position, self.half_extents, self.rotation)
