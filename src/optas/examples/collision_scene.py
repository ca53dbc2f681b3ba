"""The paper's KUKA LWR among a table, a post and two spheres: the scene of the collision examples,
tests and benchmarks.

All positions in the robot's root frame (metres). The table's top is the plane ``z = 0`` the arm
stands on, in front of it; the post rises beside it; the spheres hang in the reach of the arm.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, List, Tuple

import numpy as np

from optas.collision import Box, Obstacle, Sphere

if TYPE_CHECKING:
    from optas.collision import RobotGeometry
    from optas.models import RobotModel
    from optas.optimization import Optimization

#: the configuration the IK is seeded at and regularised towards (rad)
HOME = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
#: the smallest clearance asked for (m)
MARGIN = 0.01


def ik_problem(robot: "RobotModel", obstacles: List[Obstacle], margin: float = MARGIN,
               self_collision: bool = True) -> Tuple["Optimization", List[str]]:
    """The collision-free IK of the examples, benchmarks and tests: ``end_effector_ball`` at the
    parameter ``"target"`` (3, m, world frame; an equality), cost 1e-3 ‖q − HOME‖², the joint limits,
    every link ``margin`` (m) from ``obstacles`` (and from itself); the problem and its collision rows'
    labels."""
    import optas

    name = robot.get_name()
    builder = optas.OptimizationBuilder(T=1, robots=[robot])
    target = builder.add_parameter("target", 3)
    q = builder.get_model_state(name, 0)
    builder.add_equality_constraint("reach", robot.get_global_link_position("end_effector_ball", q), target)
    builder.add_cost_term("home", 1e-3 * optas.sumsqr(q - HOME))
    builder.enforce_model_limits(name)
    labels = builder.add_collision_avoidance(name, obstacles, margin=margin, self_collision=self_collision)
    return builder.build(), labels


def obstacles() -> List[Obstacle]:
    """The table, the post and the two spheres (numbers, world frame)."""
    return [
        Box("table", [0.55, 0.0, -0.05], [0.35, 0.6, 0.05]),
        Box("post", [0.45, -0.4, 0.35], [0.04, 0.04, 0.35]),
        Sphere("ball_left", [0.45, 0.35, 0.45], 0.08),
        Sphere("ball_top", [0.3, -0.05, 0.85], 0.07),
    ]


def reachable_targets(robot: "RobotModel", geometry: "RobotGeometry", n: int, seed: int = 0, clearance: float = 0.02,
                      tip: str = "end_effector_ball") -> Tuple[np.ndarray, np.ndarray]:
    """``n`` end-effector positions (n×3, m) of random joint vectors within the limits that clear the
    scene and the robot itself by ``clearance`` (m, fitted balls), and those joint vectors (n×ndof)."""
    rng = np.random.default_rng(seed)
    lo = np.asarray(robot.lower_actuated_joint_limits.full()).ravel()
    hi = np.asarray(robot.upper_actuated_joint_limits.full()).ravel()
    dist = geometry.distance_function(obstacles())
    self_dist = geometry.self_distance_function()
    fk = robot.get_global_link_position_function(tip)
    targets: List[np.ndarray] = []
    qs: List[np.ndarray] = []
    while len(targets) < n:
        q = rng.uniform(lo, hi)
        if np.asarray(dist(q)).min() > clearance and np.asarray(self_dist(q)).min() > clearance:
            targets.append(np.asarray(fk(q)).ravel())
            qs.append(q)
    return np.array(targets), np.array(qs)
