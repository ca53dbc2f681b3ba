"""A differential-IK controller that traces a figure of eight with a robot's end-effector.

Load it into :mod:`optas.ros.host` as ``optas.ros.figure_eight:FigureEightController``.
Each cycle solves one small QP (CasADi, ``qrqp`` by default)::

    min_q  w ‖p(qc) + J(qc)(q − qc) − target‖² + ‖q − qc‖²
    s.t.   joint position limits,  |q − qc| ≤ dt · velocity limits

with ``qc`` the measured joint positions (``joint_states``, mapped by name)
and ``target`` the figure of eight at the end of the cycle. The centre of the
figure is where the end-effector is at the first cycle, so it starts on the
path. Each target point is also published on ``figure_eight/reference``
(``geometry_msgs/PointStamped``, stamped with the time it is meant for), so
anyone can measure the tracking error against the robot's actual state.

Configuration (YAML, all optional): ``hz``, ``urdf`` (file, used when no
``robot_description`` is given), ``end_effector`` (default: the last link),
``period`` (s, default 6), ``amplitude`` ([y, z] in metres, default [0.15, 0.08]),
``weight`` (default 100), ``solver`` (a CasADi QP plugin, default ``qrqp``),
``velocity_fraction`` (of the URDF velocity limits, default 0.5).
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Union, cast

import numpy as np

from ..templates import ROSController


def figure_eight(t: float, center: Union[Sequence[float], np.ndarray], period: float = 6.0,
                 amplitude: Sequence[float] = (0.15, 0.08)) -> np.ndarray:
    """A point on the figure of eight at ``t`` seconds: a lemniscate in the y–z plane through ``center`` (m)."""
    w = 2.0 * math.pi / period
    c = np.asarray(center, dtype=float).flatten()
    return cast(np.ndarray, c + np.array([0.0, amplitude[0] * math.sin(w * t), amplitude[1] * math.sin(2.0 * w * t)]))


class FigureEightController(ROSController):
    """Differential IK tracking :func:`figure_eight`; see the module docstring."""

    command_field = "position"
    joint_names: List[str]  # set by setup_solver

    def __init__(self, *args, **kwargs):
        from sensor_msgs.msg import JointState

        self.state_listener = {"joint_states": JointState}
        self._t0: Optional[float] = None
        self._center: Optional[np.ndarray] = None
        self._ref_pub: Any = None  # a publisher, made on the first reset
        super().__init__(*args, **kwargs)

    def setup_solver(self):
        """Build the QP once and set up ``CasADiSolver``."""
        import casadi as cs

        from ..builder import OptimizationBuilder
        from ..models.robot import RobotModel
        from ..solvers.casadi_solver import CasADiSolver

        cfg = self.config
        if self.urdf_string:
            robot = RobotModel(urdf_string=self.urdf_string)
        else:
            from .simulator import default_urdf

            robot = RobotModel(urdf_filename=cfg.get("urdf", default_urdf()))
        self.robot = robot
        self.name = robot.get_name()
        self.joint_names = list(robot.actuated_joint_names)
        self.end_effector = cfg.get("end_effector", robot.link_names[-1])
        self.period = float(cfg.get("period", 6.0))
        self.amplitude = [float(a) for a in cfg.get("amplitude", [0.15, 0.08])]

        builder = OptimizationBuilder(T=1, robots=[robot])
        q = builder.get_model_state(self.name, 0)
        qc = builder.add_parameter("qc", robot.ndof)
        target = builder.add_parameter("target", 3)
        p = robot.get_global_link_position(self.end_effector, qc)
        J = robot.get_global_link_linear_jacobian(self.end_effector, qc)
        w = float(cfg.get("weight", 100.0))
        builder.add_cost_term("track", w * cs.sumsqr(p + J @ (q - qc) - target))
        builder.add_cost_term("smooth", cs.sumsqr(q - qc))
        builder.enforce_model_limits(self.name)
        dq_max = float(cfg.get("velocity_fraction", 0.5)) * self.dt * \
            np.asarray(robot.velocity_actuated_joint_limits, dtype=float).flatten()
        builder.add_bound_inequality_constraint("step", -dq_max, q - qc, dq_max)
        self._fk = robot.get_global_link_position_function(self.end_effector)
        solver_name = cfg.get("solver", "qrqp")
        quiet: Dict[str, dict] = {"qrqp": {"print_iter": False, "print_header": False, "print_info": False},
                                  "qpoases": {"printLevel": "none"}, "osqp": {"osqp": {"verbose": False}}}
        return CasADiSolver(builder.build()).setup(solver_name, quiet.get(solver_name, {}))

    def is_ready(self) -> bool:
        """True once every joint of the robot has a position from ``joint_states``."""
        return super().is_ready() and not self.missing_joints(self.joint_names)

    def reset(self) -> None:
        """Measured joints → ``qc``; the figure of eight one cycle ahead → ``target``."""
        from geometry_msgs.msg import PointStamped

        qc = self.get_joint_positions(self.joint_names)
        now = self.rosapi.get_time()
        if self._t0 is None:
            self._t0 = now
            self._center = self._fk(qc).full().flatten()
            self._ref_pub = self.add_publisher("figure_eight/reference", PointStamped)
        assert self._center is not None
        target = figure_eight(now - self._t0 + self.dt, self._center, self.period, self.amplitude)
        self.solver.reset_parameters({"qc": qc, "target": target})
        self.solver.reset_initial_seed({f"{self.name}/q": qc})
        ref = PointStamped()
        ref.header.stamp = self.rosapi.Time.from_sec(now + self.dt)
        ref.point.x, ref.point.y, ref.point.z = (float(v) for v in target)
        self._ref_pub.publish(ref)

    def get_target(self):
        """The joint positions of the solution (``ndof × 1``)."""
        assert self.solution is not None  # read after a solve
        return self.solution[f"{self.name}/q"]
