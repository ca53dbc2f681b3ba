"""Symbolic forward kinematics of a whole kinematic tree in one pass.

:class:`TreeKinematics` computes, once per model, the pose of every link as a
CasADi SX expression of the actuated joint vector ``q`` (``ndof``×1), plus what
the Jacobians need: each moving joint's world axis and position. Every link
function of :class:`~optas.models.robot.RobotModel` is cut out of these shared
expressions, so building many link functions costs one FK pass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Tuple, cast

import casadi as cs
import numpy as np

from .kinematic_tree import Joint, KinematicTree

_PRINCIPAL_AXES = {
    (1.0, 0.0, 0.0): ("x", 1.0),
    (-1.0, 0.0, 0.0): ("x", -1.0),
    (0.0, 1.0, 0.0): ("y", 1.0),
    (0.0, -1.0, 0.0): ("y", -1.0),
    (0.0, 0.0, 1.0): ("z", 1.0),
    (0.0, 0.0, -1.0): ("z", -1.0),
}


def _axis_rotation(axis: np.ndarray, angle: cs.SX) -> cs.SX:
    """3×3 rotation by ``angle`` about a unit ``axis`` (numeric), with few SX nodes."""
    c, s = cs.cos(angle), cs.sin(angle)
    key = tuple(float(a) for a in np.round(axis, 15))
    if key in _PRINCIPAL_AXES:
        name, sign = _PRINCIPAL_AXES[key]
        s = sign * s
        if name == "x":
            rows = [[1, 0, 0], [0, c, -s], [0, s, c]]
        elif name == "y":
            rows = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        else:
            rows = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        return cs.vertcat(*(cs.horzcat(*r) for r in rows))
    x, y, z = (float(a) for a in axis)
    t = 1 - c
    return cs.vertcat(
        cs.horzcat(c + x * x * t, x * y * t - z * s, x * z * t + y * s),
        cs.horzcat(y * x * t + z * s, c + y * y * t, y * z * t - x * s),
        cs.horzcat(z * x * t - y * s, z * y * t + x * s, c + z * z * t),
    )


def quat_mul(a: cs.SX, b: cs.SX) -> cs.SX:
    """Hamilton product ``a ⊗ b`` of xyzw quaternions (rotation ``R(a) @ R(b)``)."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return cs.vertcat(
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_conj(a: cs.SX) -> cs.SX:
    """Conjugate (inverse of a unit quaternion), xyzw."""
    return cs.vertcat(-a[0], -a[1], -a[2], a[3])


def _matrix_to_quat(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return cast(np.ndarray, Rotation.from_matrix(R).as_quat())  # xyzw


@dataclass
class JointFrame:
    """World-frame data of one moving joint for Jacobians."""

    joint: Joint
    axis: cs.SX  # 3×1, world frame
    position: cs.SX  # 3×1, world frame, origin of the joint frame
    columns: List[Tuple[int, float]]  # (index in q, d(joint value)/d(q[index]))


class TreeKinematics:
    """World poses of every link as SX expressions of the symbol ``q``."""

    def __init__(self, tree: KinematicTree, actuated: List[str]):
        self.tree = tree
        self.q = cs.SX.sym("q", len(actuated))
        index = {name: i for i, name in enumerate(actuated)}
        self.rotation: Dict[str, cs.SX] = {}
        self.position: Dict[str, cs.SX] = {}
        self.quaternion: Dict[str, cs.SX] = {}
        self.joint_frames: Dict[str, JointFrame] = {}
        root = tree.root
        self.rotation[root] = cs.SX.eye(3)
        self.position[root] = cs.SX.zeros(3, 1)
        self.quaternion[root] = cs.SX(cs.DM([0.0, 0.0, 0.0, 1.0]))
        for joint in tree.traversal_joints():
            self._add_joint(joint, index)

    def _joint_value(self, joint: Joint, index: Dict[str, int]) -> Tuple[cs.SX, List[Tuple[int, float]]]:
        if joint.mimic is None:
            i = index[joint.name]
            return self.q[i], [(i, 1.0)]
        i = index[joint.mimic.joint]
        return joint.mimic.multiplier * self.q[i] + joint.mimic.offset, [(i, joint.mimic.multiplier)]

    def _add_joint(self, joint: Joint, index: Dict[str, int]) -> None:
        Rp, pp, qp = self.rotation[joint.parent], self.position[joint.parent], self.quaternion[joint.parent]
        Ro, po = joint.origin[:3, :3], joint.origin[:3, 3]
        Rj = Rp @ cs.DM(Ro)  # joint frame in world
        pj = pp + Rp @ cs.DM(po)
        qj = quat_mul(qp, cs.DM(_matrix_to_quat(Ro)))
        if not joint.is_moving:
            self.rotation[joint.child], self.position[joint.child], self.quaternion[joint.child] = Rj, pj, qj
            return
        value, columns = self._joint_value(joint, index)
        axis_world = Rj @ cs.DM(joint.axis)
        self.joint_frames[joint.name] = JointFrame(joint, axis_world, pj, columns)
        if joint.type == "prismatic":
            self.rotation[joint.child] = Rj
            self.position[joint.child] = pj + axis_world * value
            self.quaternion[joint.child] = qj
        else:
            self.rotation[joint.child] = Rj @ _axis_rotation(joint.axis, value)
            self.position[joint.child] = pj
            half = 0.5 * value
            a = joint.axis
            dq = cs.vertcat(a[0] * cs.sin(half), a[1] * cs.sin(half), a[2] * cs.sin(half), cs.cos(half))
            self.quaternion[joint.child] = quat_mul(qj, dq)

    def transform(self, link: str) -> cs.SX:
        """World transform (4×4) of ``link``."""
        return cs.vertcat(cs.horzcat(self.rotation[link], self.position[link]), cs.DM([[0.0, 0.0, 0.0, 1.0]]))

    def geometric_jacobian(self, link: str) -> cs.SX:
        """6×ndof geometric Jacobian of ``link`` in the world frame (rows: linear, angular)."""
        n = self.q.numel()
        J = cs.SX.zeros(6, n)
        p = self.position[link]
        for joint in self.tree.chain_joints(link):
            frame = self.joint_frames.get(joint.name)
            if frame is None:
                continue
            z = frame.axis
            if joint.type == "prismatic":
                col = cs.vertcat(z, cs.SX.zeros(3, 1))
            else:
                col = cs.vertcat(cs.cross(z, p - frame.position), z)
            for i, k in frame.columns:
                J[:, i] += k * col
        return J
