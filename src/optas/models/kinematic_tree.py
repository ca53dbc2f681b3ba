"""The kinematic tree of a URDF robot: joints, links, and their ordering.

Frames follow the URDF: a joint's frame is its parent link's frame moved by
the joint ``origin`` (xyz in metres, rpy in radians); the child link's frame is
the joint frame moved by the joint motion (rotation about ``axis`` for
revolute/continuous joints, translation along ``axis`` for prismatic ones).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np
from scipy.spatial.transform import Rotation

from ..exceptions import JointTypeNotSupported, URDFError, unknown_name

MOVING_JOINT_TYPES = ("revolute", "continuous", "prismatic")
SUPPORTED_JOINT_TYPES = MOVING_JOINT_TYPES + ("fixed", "floating")


def origin_matrix(xyz, rpy) -> np.ndarray:
    """4×4 homogeneous transform of a URDF origin (xyz metres, rpy radians)."""
    T = np.eye(4)
    if rpy is not None:
        T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic xyz == Rz Ry Rx
    if xyz is not None:
        T[:3, 3] = xyz
    T[np.abs(T) < 1e-15] = 0.0
    return T


@dataclass
class Mimic:
    """The joint follows ``joint`` as ``multiplier * q[joint] + offset``."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass
class Inertial:
    """Rigid-body inertia of a link: mass (kg), centre of mass and inertia in the link frame."""

    mass: float
    com: np.ndarray  # 3, metres, link frame
    com_rotation: np.ndarray  # 3×3, link frame ← inertia frame
    inertia: np.ndarray  # 3×3, kg m², about the com, inertia frame


@dataclass
class Joint:
    """One joint of the tree (types: revolute, continuous, prismatic, fixed)."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # 4×4, parent link frame ← joint frame
    axis: np.ndarray  # unit 3-vector in the joint frame
    lower: float = -np.inf
    upper: float = np.inf
    velocity: float = np.inf
    effort: float = np.inf
    mimic: Optional[Mimic] = None

    @property
    def is_moving(self) -> bool:
        """True for revolute, continuous and prismatic joints."""
        return self.type in MOVING_JOINT_TYPES

    @property
    def is_actuated(self) -> bool:
        """True for moving joints that are a degree of freedom (not mimic)."""
        return self.is_moving and self.mimic is None


@dataclass
class KinematicTree:
    """Links and joints of a robot, with the traversal order used for kinematics."""

    root: str
    joints: Dict[str, Joint]  # in URDF order
    parent_joint: Dict[str, Optional[str]]  # link -> joint whose child it is
    children: Dict[str, List[str]]  # link -> joints whose parent it is
    inertials: Dict[str, Inertial] = field(default_factory=dict)

    @property
    def link_names(self) -> List[str]:
        """Every link, in traversal order from the root."""
        return self.traversal_links()

    def traversal_links(self) -> List[str]:
        order, stack = [], [self.root]
        while stack:
            link = stack.pop(0)
            order.append(link)
            stack += [self.joints[j].child for j in self.children.get(link, [])]
        return order

    def traversal_joints(self) -> List[Joint]:
        """Joints ordered so that a joint comes after the joint of its parent link."""
        return [self.joints[j] for j in (self.parent_joint[link] for link in self.traversal_links()) if j]

    def chain_joints(self, link: str) -> List[Joint]:
        """Joints from the root down to ``link`` (root first)."""
        self.check_link(link)
        chain = []
        parent = self.parent_joint[link]
        while parent is not None:
            j = self.joints[parent]
            chain.append(j)
            parent = self.parent_joint[j.parent]
        return chain[::-1]

    def check_link(self, link: str) -> None:
        if link not in self.parent_joint:
            raise unknown_name("link", link, self.parent_joint.keys())

    def check_joint(self, joint: str) -> None:
        if joint not in self.joints:
            raise unknown_name("joint", joint, self.joints.keys())


def _inertial_of(link) -> Optional[Inertial]:
    inertial = getattr(link, "inertial", None)
    if inertial is None:
        return None
    origin = getattr(inertial, "origin", None)
    T = origin_matrix(getattr(origin, "xyz", None), getattr(origin, "rpy", None))
    i = inertial.inertia
    if i is None:
        I = np.zeros((3, 3))  # noqa: E741  (the inertia tensor)
    else:
        I = np.array(  # noqa: E741  (the inertia tensor)
            [[i.ixx, i.ixy, i.ixz], [i.ixy, i.iyy, i.iyz], [i.ixz, i.iyz, i.izz]], dtype=float
        )
    return Inertial(float(inertial.mass or 0.0), T[:3, 3].copy(), T[:3, :3].copy(), I)


def build_tree(urdf, source: str = "<urdf>") -> KinematicTree:
    """Build a :class:`KinematicTree` from a ``urdf_parser_py.urdf.Robot``.

    ``source`` (a file path or ``"<string>"``) appears in every error message.
    """
    links = [link.name for link in urdf.links]
    if not links:
        raise URDFError(f"{source}: the robot {urdf.name!r} has no links")
    joints: Dict[str, Joint] = {}
    parent_joint: Dict[str, Optional[str]] = {link: None for link in links}
    children: Dict[str, List[str]] = {link: [] for link in links}
    for uj in urdf.joints:
        if uj.type not in SUPPORTED_JOINT_TYPES:
            raise JointTypeNotSupported(
                f"{source}: joint {uj.name!r} has type {uj.type!r}; optas supports "
                f"{', '.join(SUPPORTED_JOINT_TYPES[:-1])} (and 'floating' through floating_base=True)"
            )
        if uj.type == "floating":
            raise JointTypeNotSupported(
                f"{source}: joint {uj.name!r} is 'floating'; remove it and load the model with "
                "RobotModel(..., floating_base=True) to get a 6-DoF floating base"
            )
        for end in (uj.parent, uj.child):
            if end not in parent_joint:
                raise URDFError(f"{source}: joint {uj.name!r} refers to link {end!r}, which is not defined")
        if parent_joint[uj.child] is not None:
            raise URDFError(f"{source}: link {uj.child!r} is the child of two joints")
        origin = getattr(uj, "origin", None)
        axis = np.array(uj.axis if uj.axis is not None else [1.0, 0.0, 0.0], dtype=float)
        if uj.type != "fixed":
            norm = np.linalg.norm(axis)
            if norm == 0:
                raise URDFError(f"{source}: joint {uj.name!r} has a zero axis")
            axis = axis / norm
        lim = getattr(uj, "limit", None)
        lower, upper = -np.inf, np.inf
        velocity, effort = np.inf, np.inf
        if lim is not None:
            if uj.type in ("revolute", "prismatic"):
                lower = float(lim.lower) if lim.lower is not None else 0.0
                upper = float(lim.upper) if lim.upper is not None else 0.0
            if lim.velocity is not None:
                velocity = float(lim.velocity)
            if lim.effort is not None:
                effort = float(lim.effort)
        mimic = None
        if getattr(uj, "mimic", None) is not None:
            m = uj.mimic
            mimic = Mimic(m.joint, float(m.multiplier if m.multiplier is not None else 1.0),
                          float(m.offset if m.offset is not None else 0.0))
        joints[uj.name] = Joint(
            name=uj.name,
            type=uj.type,
            parent=uj.parent,
            child=uj.child,
            origin=origin_matrix(getattr(origin, "xyz", None), getattr(origin, "rpy", None)),
            axis=axis,
            lower=lower,
            upper=upper,
            velocity=velocity,
            effort=effort,
            mimic=mimic,
        )
        parent_joint[uj.child] = uj.name
        children[uj.parent].append(uj.name)
    roots = [link for link in links if parent_joint[link] is None]
    if len(roots) != 1:
        raise URDFError(f"{source}: expected one root link, found {len(roots)}: {roots}")
    for j in joints.values():
        if j.mimic is None or not j.is_moving:
            continue  # a <mimic> on a fixed joint has no effect
        # Resolve chains (a mimics b mimics c) so that every mimic refers to a degree of freedom.
        seen = [j.name]
        while True:
            target = joints.get(j.mimic.joint)
            if target is None:
                raise unknown_name("mimicked joint", j.mimic.joint, joints.keys())
            if not target.is_moving:
                raise URDFError(f"{source}: joint {j.name!r} mimics {target.name!r}, which is a "
                                f"{target.type} joint, not a moving one")
            if target.mimic is None:
                break
            if target.name in seen:
                raise URDFError(f"{source}: mimic joints form a cycle: {' -> '.join(seen + [target.name])}")
            seen.append(target.name)
            j.mimic = Mimic(target.mimic.joint, j.mimic.multiplier * target.mimic.multiplier,
                            j.mimic.multiplier * target.mimic.offset + j.mimic.offset)
    inertials = {link.name: _inertial_of(link) for link in urdf.links}
    tree = KinematicTree(roots[0], joints, parent_joint, children, {k: v for k, v in inertials.items() if v})
    if len(tree.traversal_links()) != len(links):
        raise URDFError(f"{source}: the joints do not connect every link to the root {roots[0]!r}")
    return tree
