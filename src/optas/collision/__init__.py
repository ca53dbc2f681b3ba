"""Collision geometry: obstacles, the robot's links as fitted balls, and their signed distances.

Below the builder and above the models: :class:`RobotGeometry` reads a
:class:`~optas.models.RobotModel`'s URDF ``<collision>`` elements and gives CasADi expressions of the
joint vector; :meth:`optas.builder.OptimizationBuilder.add_collision_avoidance` turns them into named
rows. Every distance is signed, in metres, in the robot's root frame, and never above the exact
distance of the URDF geometry (checked against coal in the tests).

Obstacles: :class:`Sphere`, :class:`Box`, :class:`Capsule`, :class:`Plane` (a half-space); their
positions, rotations and sizes may be numbers or builder parameters. :class:`Points`: a point cloud,
given to ``reset_parameters`` each cycle, of any size.
"""

from .box import Box
from .capsule import Capsule
from .link_geometry import LinkBalls, MeshFileNotFoundError, MissingGeometryError
from .obstacle import GeometryError, Obstacle
from .plane import Plane
from .points import Points
from .robot_geometry import RobotGeometry, robot_geometry
from .sphere import Sphere

__all__ = ["Obstacle", "Sphere", "Box", "Capsule", "Plane", "Points", "RobotGeometry", "robot_geometry", "LinkBalls",
           "GeometryError", "MeshFileNotFoundError", "MissingGeometryError"]
