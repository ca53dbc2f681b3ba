"""Test robots (optas.robots, pip packages pybullet_data and example-robot-data) and a Pinocchio adapter.

Paths are found through the installed packages, never hard-coded, so the tests
run from any checkout. A missing description fails loudly (no silent skips).
"""

from __future__ import annotations

import sysconfig
from pathlib import Path

import numpy as np

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def pybullet_robot(relative: str) -> str:
    """Path of a URDF shipped in ``pybullet_data`` (e.g. ``"kuka_iiwa/model.urdf"``)."""
    import pybullet_data

    path = Path(pybullet_data.getDataPath()) / relative
    if not path.is_file():
        raise FileNotFoundError(f"pybullet_data has no {relative!r} (looked for {path})")
    return str(path)


def example_robot_data_dir() -> Path:
    """The ``robots/`` directory of the ``example-robot-data`` pip package."""
    candidates = []
    try:  # newer wheels ship a module that knows its data directory
        import example_robot_data  # type: ignore

        getter = getattr(example_robot_data, "getModelPath", None)
        if getter is not None:
            candidates.append(Path(getter("panda_description/urdf/panda.urdf")) / "robots")
    except ImportError:
        pass
    for key in ("purelib", "platlib"):
        candidates.append(Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots")
    for c in candidates:
        if c.is_dir():
            return c
    raise FileNotFoundError(
        "example-robot-data is not installed (pip install example-robot-data); looked in "
        + ", ".join(str(c) for c in candidates)
    )


def example_robot(relative: str) -> str:
    """Path of a URDF in example-robot-data, e.g. ``"ur_description/urdf/ur5_robot.urdf"``."""
    path = example_robot_data_dir() / relative
    if not path.is_file():
        raise FileNotFoundError(f"example-robot-data has no {relative!r} (looked for {path})")
    return str(path)


def kuka_lwr() -> str:
    """The paper's KUKA LWR 4, as optas ships it (``optas.robots.path("kuka_lwr")``)."""
    import optas.robots

    return optas.robots.path("kuka_lwr")


#: A copy of the description published with the paper, beside the project root (``../shared``) on the
#: machines it was developed on. Only tests that compare the shipped description with it read it; they
#: skip where it is absent (a clone on its own).
KUKA_LWR_REFERENCE = PROJECT_ROOT / ".." / "shared" / "robots" / "kuka_lwr.urdf"


# Robots used by the model tests: (id, path getter)
KUKA_IIWA = lambda: pybullet_robot("kuka_iiwa/model.urdf")  # noqa: E731
FRANKA_PANDA_PB = lambda: pybullet_robot("franka_panda/panda.urdf")  # noqa: E731
UR5 = lambda: example_robot("ur_description/urdf/ur5_robot.urdf")  # noqa: E731
PANDA = lambda: example_robot("panda_description/urdf/panda.urdf")  # noqa: E731, finger joint 2 mimics joint 1
BAXTER = lambda: example_robot("baxter_description/urdf/baxter.urdf")  # noqa: E731, tree: two arms, head, grippers
TIAGO = lambda: example_robot("tiago_description/robots/tiago.urdf")  # noqa: E731, tree with continuous wheels
PR2 = lambda: example_robot("pr2_description/urdf/pr2.urdf")  # noqa: E731, tree, mimic grippers, ROS-1 transmissions


class PinocchioReference:
    """Pinocchio (numeric) model of a URDF, with joint vectors mapped from optas's ordering.

    optas's ``q`` lists the actuated joints by name; Pinocchio orders its joints
    by tree depth and stores a continuous joint as ``(cos θ, sin θ)`` (nq=2,
    nv=1). Mimic joints are built with ``mimic=True``, so Pinocchio moves them
    as ``multiplier * q[parent] + offset`` and has no coordinate of their own,
    as optas does.
    """

    def __init__(self, urdf_path: str, actuated_joint_names):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromUrdf(urdf_path, mimic=True)
        self.data = self.model.createData()
        self.names = list(actuated_joint_names)
        self.joints = []
        for name in self.names:
            if not self.model.existJointName(name):
                raise KeyError(f"Pinocchio has no joint {name!r} in {urdf_path}")
            self.joints.append(self.model.joints[self.model.getJointId(name)])
        if self.model.nv != len(self.names):
            raise ValueError(f"Pinocchio has nv={self.model.nv}, optas has ndof={len(self.names)}")
        self.v_index = [j.idx_v for j in self.joints]  # optas DoF i -> Pinocchio velocity index

    def q(self, q):
        """Pinocchio configuration (nq) of an optas joint vector (ndof)."""
        out = self.pin.neutral(self.model)
        for qi, j in zip(q, self.joints):
            if j.nq == 2:  # continuous joint: unit complex number
                out[j.idx_q:j.idx_q + 2] = [np.cos(qi), np.sin(qi)]
            else:
                out[j.idx_q] = qi
        return out

    def v(self, v):
        """Pinocchio tangent vector (nv) of an optas joint-rate vector (ndof)."""
        out = np.zeros(self.model.nv)
        out[self.v_index] = v
        return out

    def from_v(self, x):
        """optas ordering (ndof) of a Pinocchio tangent vector, or the rows of a matrix."""
        return np.asarray(x)[self.v_index, ...]

    def frame(self, link: str) -> int:
        return self.model.getFrameId(link, self.pin.BODY)

    def placements(self, q):
        """Run FK and Jacobians at optas ``q``; returns nothing, read ``self.data``."""
        pin = self.pin
        qp = self.q(q)
        pin.forwardKinematics(self.model, self.data, qp)
        pin.updateFramePlacements(self.model, self.data)
        pin.computeJointJacobians(self.model, self.data, qp)

    def transform(self, link: str) -> np.ndarray:
        return self.data.oMf[self.frame(link)].homogeneous.copy()

    def jacobian(self, link: str) -> np.ndarray:
        """6×ndof world-aligned (LOCAL_WORLD_ALIGNED: link origin, world axes) Jacobian, rows linear then angular,
        optas columns."""
        J = self.pin.getFrameJacobian(self.model, self.data, self.frame(link),
                                      self.pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return J[:, self.v_index]
