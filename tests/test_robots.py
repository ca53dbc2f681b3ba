"""The robot descriptions optas ships (optas.robots) and the KUKA LWR 4 against the paper's description.

References: Pinocchio's URDF parser and algorithms (independent of optas),
the LWR 4 data sheet's segment lengths, and — where it is present beside the
project root — the description published with the paper
(``../shared/robots/kuka_lwr.urdf``), which the shipped file must match in
kinematics, limits and inertias.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import optas
import optas.robots
import robot_paths
from optas.exceptions import UnknownNameError, UnknownRobotError

TOL = 1e-9
N_CONFIGS = 20
REFERENCE = robot_paths.KUKA_LWR_REFERENCE
needs_reference = pytest.mark.skipif(not REFERENCE.is_file(),
                                     reason=f"the paper's description is not beside the project ({REFERENCE})")


def test_shipped_names_and_paths():
    assert optas.robots.names() == ["kuka_lwr"]
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    assert robot.ndof == 7
    assert robot.get_root_link() == "lwr_arm_0_link"
    assert robot.actuated_joint_names == [f"lwr_arm_{i}_joint" for i in range(7)]
    for link in [f"lwr_arm_{i}_link" for i in range(8)] + ["end_effector_ball"]:
        assert link in robot.link_names
    assert "end_effector_ball" in optas.robots.describe("kuka_lwr")


def test_unknown_robot_names_the_shipped_ones():
    with pytest.raises(UnknownRobotError, match="'kuka_lwr'") as e:
        optas.robots.path("kuka_lbr")
    assert isinstance(e.value, UnknownNameError) and isinstance(e.value, KeyError)
    assert "'kuka_lbr'" in str(e.value)


def test_generator_reproduces_the_shipped_file():
    script = robot_paths.PROJECT_ROOT / "scripts" / "make_kuka_lwr_urdf.py"
    done = subprocess.run([sys.executable, str(script), "--check", "--out", optas.robots.path("kuka_lwr")],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def _pinocchio(path: str):
    import pinocchio as pin

    model = pin.buildModelFromUrdf(path)
    return pin, model, model.createData()


def test_segment_lengths_of_the_data_sheet():
    # LWR 4 data sheet: 0.31 m base to shoulder (A2), 0.40 m to the elbow (A4), 0.39 m to the
    # wrist (A6), 0.078 m to the flange; stretched out (q = 0) the arm stands along +z.
    pin, model, data = _pinocchio(optas.robots.path("kuka_lwr"))
    pin.forwardKinematics(model, data, pin.neutral(model))
    pin.updateFramePlacements(model, data)
    z = {name: data.oMf[model.getFrameId(name, pin.BODY)].translation for name in
         ("lwr_arm_2_link", "lwr_arm_4_link", "lwr_arm_6_link", "lwr_arm_7_link")}
    np.testing.assert_allclose(z["lwr_arm_2_link"], [0, 0, 0.31], atol=1e-12)
    np.testing.assert_allclose(z["lwr_arm_4_link"], [0, 0, 0.71], atol=1e-12)
    np.testing.assert_allclose(z["lwr_arm_6_link"], [0, 0, 1.10], atol=1e-12)
    np.testing.assert_allclose(z["lwr_arm_7_link"], [0, 0, 1.178], atol=1e-12)
    # Joint ranges of the data sheet: ±170° (A1, A3, A5, A7), ±120° (A2, A4, A6).
    np.testing.assert_allclose(np.rad2deg(model.upperPositionLimit), [170, 120, 170, 120, 170, 120, 170], atol=1e-9)
    np.testing.assert_allclose(model.lowerPositionLimit, -model.upperPositionLimit, atol=0)


def test_loads_in_pybullet():
    import pybullet as pb

    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(optas.robots.path("kuka_lwr"), useFixedBase=True, physicsClientId=client)
        names = [pb.getJointInfo(body, i, physicsClientId=client)[1].decode()
                 for i in range(pb.getNumJoints(body, physicsClientId=client))]
    finally:
        pb.disconnect(client)
    assert names[:7] == [f"lwr_arm_{i}_joint" for i in range(7)] and "end_effector_ball" in names


def _urdf(path: str):
    from urdf_parser_py.urdf import URDF

    with open(path) as f:
        return URDF.from_xml_string(f.read())


@needs_reference
def test_joints_links_limits_and_inertias_match_the_paper():
    ours, ref = _urdf(optas.robots.path("kuka_lwr")), _urdf(str(REFERENCE))
    assert [j.name for j in ours.joints] == [j.name for j in ref.joints]
    assert sorted(link.name for link in ours.links) == sorted(link.name for link in ref.links)
    by_name = {j.name: j for j in ref.joints}
    for j in ours.joints:
        r = by_name[j.name]
        assert (j.type, j.parent, j.child) == (r.type, r.parent, r.child), j.name
        if j.type == "fixed":
            continue
        np.testing.assert_allclose(j.axis, r.axis, atol=0, err_msg=j.name)
        for field in ("lower", "upper", "velocity", "effort"):
            assert abs(getattr(j.limit, field) - getattr(r.limit, field)) < TOL, (j.name, field)
    ref_links = {link.name: link for link in ref.links}
    for link in ours.links:
        a, b = link.inertial, ref_links[link.name].inertial
        assert abs(a.mass - b.mass) < TOL, link.name
        np.testing.assert_allclose(a.origin.xyz, b.origin.xyz, atol=TOL, err_msg=link.name)
        np.testing.assert_allclose([a.inertia.ixx, a.inertia.iyy, a.inertia.izz, a.inertia.ixy, a.inertia.ixz,
                                    a.inertia.iyz],
                                   [b.inertia.ixx, b.inertia.iyy, b.inertia.izz, b.inertia.ixy, b.inertia.ixz,
                                    b.inertia.iyz], atol=TOL, err_msg=link.name)


def kinematics_errors(n_configs: int = N_CONFIGS, seed: int = 5):
    """Largest differences (FK: transform entries, m and unitless; Jacobians) over every link, both files."""
    pin, m_ours, d_ours = _pinocchio(optas.robots.path("kuka_lwr"))
    _, m_ref, d_ref = _pinocchio(str(REFERENCE))
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    links = [f.name for f in m_ref.frames if f.type == pin.BODY]
    assert sorted(links) == sorted(robot.link_names)
    rng = np.random.default_rng(seed)
    lo, up = m_ref.lowerPositionLimit, m_ref.upperPositionLimit
    worst = {"fk_pinocchio": 0.0, "jac_pinocchio": 0.0, "fk_optas": 0.0, "jac_optas": 0.0}
    for _ in range(n_configs):
        q = rng.uniform(lo, up)
        for model, data in ((m_ours, d_ours), (m_ref, d_ref)):
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacements(model, data)
            pin.computeJointJacobians(model, data, q)
        for link in links:
            f_ours, f_ref = m_ours.getFrameId(link, pin.BODY), m_ref.getFrameId(link, pin.BODY)
            T_ref = d_ref.oMf[f_ref].homogeneous
            J_ref = pin.getFrameJacobian(m_ref, d_ref, f_ref, pin.LOCAL_WORLD_ALIGNED)
            J_ours = pin.getFrameJacobian(m_ours, d_ours, f_ours, pin.LOCAL_WORLD_ALIGNED)
            worst["fk_pinocchio"] = max(worst["fk_pinocchio"], np.abs(d_ours.oMf[f_ours].homogeneous - T_ref).max())
            worst["jac_pinocchio"] = max(worst["jac_pinocchio"], np.abs(J_ours - J_ref).max())
            T = robot.get_global_link_transform(link, q).full()
            J = robot.get_global_link_geometric_jacobian(link, q).full()
            worst["fk_optas"] = max(worst["fk_optas"], np.abs(T - T_ref).max())
            worst["jac_optas"] = max(worst["jac_optas"], np.abs(J - J_ref).max())
    return worst


@needs_reference
def test_kinematics_of_every_link_match_the_paper():
    # Both files through Pinocchio, and optas's model of the shipped file against Pinocchio's of the paper's.
    worst = kinematics_errors()
    assert max(worst.values()) < TOL, worst


@needs_reference
def test_inverse_dynamics_match_the_paper():
    import pinocchio as pin

    _, m_ours, d_ours = _pinocchio(optas.robots.path("kuka_lwr"))
    _, m_ref, d_ref = _pinocchio(str(REFERENCE))
    rng = np.random.default_rng(11)
    for _ in range(5):
        q, v, a = rng.uniform(-2, 2, 7), rng.normal(size=7), rng.normal(size=7)
        np.testing.assert_allclose(pin.rnea(m_ours, d_ours, q, v, a), pin.rnea(m_ref, d_ref, q, v, a), atol=1e-9)


def test_cli_info_takes_a_shipped_name(capsys):
    from optas.cli import main

    assert main(["info", "kuka_lwr"]) == 0
    out = capsys.readouterr().out
    assert "degrees of freedom: 7" in out and "root link: lwr_arm_0_link" in out
    assert optas.robots.path("kuka_lwr") in out and "end_effector_ball" in out
    assert main(["info", "kuka_lbr"]) == 2
    assert "'kuka_lwr'" in capsys.readouterr().err


def test_cli_kinematics_demo_on_the_shipped_arm(capsys):
    from optas.cli import main

    assert main(["demo", "kinematics"]) == 0
    out = capsys.readouterr().out
    # Pinocchio's tip position at the same configuration (the demo's q, degrees).
    pin, model, data = _pinocchio(optas.robots.path("kuka_lwr"))
    pin.forwardKinematics(model, data, np.deg2rad([0, 30, 0, -90, 0, -30, 0]))
    pin.updateFramePlacements(model, data)
    tip = data.oMf[model.getFrameId("end_effector_ball", pin.BODY)].translation
    assert str(np.round(tip, 4).tolist()) in out
