"""RobotModel's names, limits, tree editing, sampling, loading options, CLI and error messages.

Names and limits are checked against the URDF parsed independently with
``xml.etree``; poses against Pinocchio (see test_models_kinematics.py).
"""

from __future__ import annotations

import os
import sys
import xml.etree.ElementTree as ET

import casadi as cs
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import optas
import robot_paths
from optas.exceptions import JointTypeNotSupported, ShapeError, UnknownNameError, URDFError
from robot_paths import PinocchioReference

TOL = 1e-9


def _T(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF rpy: Rz(y) Ry(p) Rx(r)
    T[:3, 3] = xyz
    return T


def _urdf_joints(path):
    """(name, type, lower, upper, velocity, mimic) of every joint, straight from the XML."""
    out = []
    for j in ET.parse(path).getroot().findall("joint"):
        lim = j.find("limit")
        get = lambda k: None if lim is None or lim.get(k) is None else float(lim.get(k))  # noqa: E731, B023  (used in this iteration)
        out.append((j.get("name"), j.get("type"), get("lower"), get("upper"), get("velocity"),
                    j.find("mimic") is not None))
    return out


@pytest.mark.parametrize("getter", [robot_paths.KUKA_IIWA, robot_paths.PANDA, robot_paths.TIAGO],
                         ids=["kuka_iiwa", "panda_mimic", "tiago_continuous"])
def test_names_indexes_limits_match_urdf(getter):
    path = getter()
    robot = optas.RobotModel(urdf_filename=path)
    root = ET.parse(path).getroot()
    joints = _urdf_joints(path)
    assert robot.joint_names == [j[0] for j in joints]
    assert robot.link_names == [e.get("name") for e in root.findall("link")]
    actuated = [j for j in joints if j[1] in ("revolute", "continuous", "prismatic") and not j[5]]
    assert robot.actuated_joint_names == [j[0] for j in actuated]
    assert robot.ndof == len(actuated) == robot.dim
    children = {j.find("child").get("link") for j in root.findall("joint")}
    assert robot.get_root_link() == next(e.get("name") for e in root.findall("link") if e.get("name") not in children)
    lo = robot.lower_actuated_joint_limits.full().ravel()
    hi = robot.upper_actuated_joint_limits.full().ravel()
    vel = robot.velocity_actuated_joint_limits.full().ravel()
    for i, (name, jtype, lower, upper, velocity, _) in enumerate(actuated):
        assert robot.get_actuated_joint_index(name) == i
        if jtype == "continuous":  # fix: unbounded, never locked at 0
            assert lo[i] == -np.inf and hi[i] == np.inf
            assert robot.get_joint_lower_limit(name) == -np.inf and robot.get_joint_upper_limit(name) == np.inf
        else:
            assert lo[i] == lower and hi[i] == upper
            assert robot.get_joint_lower_limit(name) == lower and robot.get_joint_upper_limit(name) == upper
        assert vel[i] == (velocity if velocity is not None else np.inf)
        assert robot.get_velocity_joint_limit(name) == vel[i]
    lo0, hi0 = robot.get_limits(0)
    np.testing.assert_array_equal(lo0.full().ravel(), lo)
    np.testing.assert_array_equal(hi0.full().ravel(), hi)
    lo1, hi1 = robot.get_limits(1)
    np.testing.assert_array_equal(hi1.full().ravel(), vel)
    np.testing.assert_array_equal(lo1.full().ravel(), -vel)
    # origins and axes
    for j in root.findall("joint"):
        o, a = j.find("origin"), j.find("axis")
        xyz, rpy = robot.get_joint_origin(j.get("name"))
        exp_xyz = [float(v) for v in o.get("xyz", "0 0 0").split()] if o is not None else [0, 0, 0]
        exp_rpy = [float(v) for v in o.get("rpy", "0 0 0").split()] if o is not None else [0, 0, 0]
        np.testing.assert_allclose(xyz.full().ravel(), exp_xyz)
        np.testing.assert_allclose(rpy.full().ravel(), exp_rpy)
        if j.get("type") != "fixed" and a is not None:
            axis = np.array([float(v) for v in a.get("xyz").split()])
            np.testing.assert_allclose(robot.get_joint_axis(j.get("name")).full().ravel(), axis / np.linalg.norm(axis))


def test_model_labels():
    robot = optas.RobotModel(urdf_filename=robot_paths.KUKA_IIWA(), name="kuka", time_derivs=[0, 1])
    assert robot.get_name() == "kuka"
    assert robot.state_name(1) == "kuka/dq"
    assert robot.state_optimized_name(0) == "kuka/q/x"
    assert robot.state_parameter_name(1) == "kuka/dq/p"
    assert robot.get_urdf().name == "lbr_iiwa"
    assert robot.get_urdf_dirname().name == "kuka_iiwa"  # a pathlib.Path, as published


def test_param_joints_split():
    names = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
    robot = optas.RobotModel(urdf_filename=robot_paths.KUKA_IIWA(), param_joints=["lbr_iiwa_joint_6", names[1]])
    assert robot.parameter_joint_names == [names[1], names[5]]  # in the order of q
    assert robot.parameter_joint_indexes == [1, 5]
    assert robot.optimized_joint_indexes == [0, 2, 3, 4, 6]
    assert robot.optimized_joint_names == [names[i] for i in (0, 2, 3, 4, 6)]
    assert robot.num_opt_joints == 5 and robot.num_param_joints == 2
    v = np.arange(7.0)
    np.testing.assert_array_equal(robot.extract_optimized_dimensions(v).full().ravel(), [0, 2, 3, 4, 6])
    np.testing.assert_array_equal(robot.extract_parameter_dimensions(v).full().ravel(), [1, 5])
    V = np.arange(14.0).reshape(7, 2)
    np.testing.assert_array_equal(robot.extract_parameter_dimensions(V).full(), V[[1, 5]])
    lo, hi = robot.get_limits(0)
    assert lo.shape == (5, 1)
    np.testing.assert_array_equal(hi.full().ravel(), robot.upper_optimized_joint_limits.full().ravel())
    np.testing.assert_array_equal(robot.upper_optimized_joint_limits.full().ravel(),
                                  robot.upper_actuated_joint_limits.full().ravel()[[0, 2, 3, 4, 6]])


def test_qddlim_scalar_and_vector():
    path = robot_paths.KUKA_IIWA()
    robot = optas.RobotModel(urdf_filename=path, qddlim=4.0, param_joints=["lbr_iiwa_joint_7"])
    lo, hi = robot.get_limits(2)
    np.testing.assert_array_equal(hi.full().ravel(), [4.0] * 6)
    np.testing.assert_array_equal(lo.full().ravel(), [-4.0] * 6)
    a = np.arange(1.0, 8.0)
    lo, hi = optas.RobotModel(urdf_filename=path, qddlim=a).dlim[2]
    np.testing.assert_array_equal(hi.full().ravel(), a)
    np.testing.assert_array_equal(lo.full().ravel(), -a)
    with pytest.raises(ValueError, match="qddlim"):
        optas.RobotModel(urdf_filename=path).get_limits(2)
    with pytest.raises(ShapeError, match="ndof=7"):
        optas.RobotModel(urdf_filename=path, qddlim=[1.0, 2.0])


def test_add_base_frame_moves_every_link():
    path = robot_paths.UR5()
    robot = optas.RobotModel(urdf_filename=path)
    ref = PinocchioReference(path, robot.actuated_joint_names)
    xyz, rpy = [0.4, -0.2, 0.9], [0.1, -0.3, 1.2]
    old_root = robot.get_root_link()
    robot.add_base_frame("pedestal", xyz=xyz, rpy=rpy)
    assert robot.get_root_link() == "pedestal" and "pedestal" in robot.link_names
    assert robot.ndof == 6
    Tb = _T(xyz, rpy)
    q = np.random.default_rng(3).uniform(-2, 2, 6)
    ref.placements(q)
    np.testing.assert_allclose(robot.get_global_link_transform(old_root, q).full(), Tb, atol=TOL)
    for link in robot.link_names:
        if link == "pedestal":
            continue
        np.testing.assert_allclose(robot.get_global_link_transform(link, q).full(), Tb @ ref.transform(link),
                                   atol=TOL, err_msg=link)
    tip = "tool0"
    J = robot.get_global_link_geometric_jacobian(tip, q).full()
    Jref = ref.jacobian(tip)
    R = Tb[:3, :3]
    np.testing.assert_allclose(J, np.vstack([R @ Jref[:3], R @ Jref[3:]]), atol=TOL)
    # gravity stays along -z of the new root, which is tilted with respect to the old one
    ref.model.gravity.linear = R.T @ np.array([0, 0, -9.81])
    np.testing.assert_allclose(robot.gravity_torques(q).full().ravel(),
                               ref.from_v(ref.pin.computeGeneralizedGravity(ref.model, ref.data, ref.q(q))), atol=1e-8)
    with pytest.raises(ValueError, match="already exists"):
        robot.add_base_frame("pedestal")


def test_add_fixed_link_tool_tip():
    path = robot_paths.KUKA_IIWA()
    robot = optas.RobotModel(urdf_filename=path)
    ref = PinocchioReference(path, robot.actuated_joint_names)
    pin = ref.pin
    offset = _T([0.0, 0.02, 0.15], [0.0, np.pi / 2, 0.3])
    robot.add_fixed_link("tool_tip", "lbr_iiwa_link_7", xyz=[0.0, 0.02, 0.15], rpy=[0.0, np.pi / 2, 0.3])
    assert "tool_tip" in robot.link_names and robot.ndof == 7
    ee = ref.model.frames[ref.frame("lbr_iiwa_link_7")]
    ref.model.addFrame(pin.Frame("tool_tip", ee.parentJoint, ref.frame("lbr_iiwa_link_7"),
                                 ee.placement * pin.SE3(offset), pin.FrameType.OP_FRAME))
    ref.data = ref.model.createData()
    fid = ref.model.getFrameId("tool_tip")
    for q in np.random.default_rng(4).uniform(-2, 2, (3, 7)):
        ref.placements(q)
        np.testing.assert_allclose(robot.get_global_link_transform("tool_tip", q).full(),
                                   ref.data.oMf[fid].homogeneous, atol=TOL)
        Jref = pin.getFrameJacobian(ref.model, ref.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(robot.get_global_link_geometric_jacobian("tool_tip", q).full(), Jref, atol=TOL)
    with pytest.raises(UnknownNameError, match="lbr_iiwa_link_7"):
        robot.add_fixed_link("other", "lbr_iiwa_link_77")


def test_several_instances_of_one_urdf():
    path = robot_paths.KUKA_IIWA()
    left = optas.RobotModel(urdf_filename=path, name="left")
    right = optas.RobotModel(urdf_filename=path, name="right")
    left.add_base_frame("world", xyz=[0, 0.5, 0])
    right.add_base_frame("world", xyz=[0, -0.5, 0], rpy=[0, 0, np.pi])
    assert left.state_name(0) == "left/q" and right.state_name(0) == "right/q"
    q = np.full(7, 0.3)
    pl = left.get_global_link_position("lbr_iiwa_link_7", q).full().ravel()
    pr = right.get_global_link_position("lbr_iiwa_link_7", q).full().ravel()
    np.testing.assert_allclose(pl - [0, 0.5, 0], [-1, -1, 1] * (pr - [0, -0.5, 0]), atol=TOL)
    fresh = optas.RobotModel(urdf_filename=path)  # the edits above do not leak into new instances
    assert fresh.get_root_link() == "lbr_iiwa_link_0"
    np.testing.assert_allclose(fresh.get_global_link_position("lbr_iiwa_link_7", q).full().ravel(), pl - [0, 0.5, 0],
                               atol=TOL)


def test_random_joint_positions_within_limits():
    np.random.seed(0)
    robot = optas.RobotModel(urdf_filename=robot_paths.TIAGO())
    Q = robot.get_random_joint_positions(n=200).full()
    assert Q.shape == (robot.ndof, 200)
    lo = robot.lower_actuated_joint_limits.full()
    hi = robot.upper_actuated_joint_limits.full()
    assert np.all(Q >= lo) and np.all(Q <= hi)
    cont = [i for i, j in enumerate(robot.actuated_joint_names) if robot._tree.joints[j].type == "continuous"]
    assert cont and np.all(np.abs(Q[cont]) <= np.pi)
    assert robot.get_random_joint_positions().shape == (robot.ndof, 1)


def test_random_joint_positions_box_filter():
    np.random.seed(1)
    path = robot_paths.KUKA_IIWA()
    robot = optas.RobotModel(urdf_filename=path)
    ref = PinocchioReference(path, robot.actuated_joint_names)
    box = {"xlim": (-0.05, 1.5), "ylim": (-0.05, 1.5), "zlim": (-0.1, 1.5)}

    def inside(q):
        ref.placements(q)
        P = np.array([ref.transform(link)[:3, 3] for link in robot.link_names])
        return bool(np.all((P >= [b[0] for b in box.values()]) & (P <= [b[1] for b in box.values()])))

    unfiltered = robot.get_random_joint_positions(n=30).full()
    assert not all(inside(q) for q in unfiltered.T)  # the box really excludes configurations
    Q = robot.get_random_joint_positions(n=15, **box).full()
    assert Q.shape == (7, 15)
    assert all(inside(q) for q in Q.T)
    # in another frame: the box is expressed in base_link's frame
    Qb = robot.get_random_joint_positions(n=5, zlim=(-1.0, 0.2), base_link="lbr_iiwa_link_2").full()
    for q in Qb.T:
        ref.placements(q)
        Tb = np.linalg.inv(ref.transform("lbr_iiwa_link_2"))
        z = [(Tb @ ref.transform(link))[2, 3] for link in robot.link_names]
        assert min(z) >= -1.0 and max(z) <= 0.2
    T = robot.get_random_pose_in_global_link("lbr_iiwa_link_7").full()
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    with pytest.raises(RuntimeError, match="inside the box"):
        robot.get_random_joint_positions(n=1, zlim=(5.0, 6.0), max_tries=20)


def test_xacro_file(tmp_path):
    import xacro  # noqa: F401

    xacro_file = tmp_path / "arm.urdf.xacro"
    xacro_file.write_text("""<?xml version="1.0"?>
<robot name="tiny" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="L" value="0.25"/>
  <xacro:macro name="segment" params="i parent">
    <joint name="joint_${i}" type="revolute">
      <parent link="${parent}"/><child link="link_${i}"/>
      <origin xyz="0 0 ${L}" rpy="0 0 0"/><axis xyz="0 1 0"/>
      <limit lower="-1" upper="1" effort="1" velocity="2"/>
    </joint>
    <link name="link_${i}"/>
  </xacro:macro>
  <link name="base"/>
  <xacro:segment i="1" parent="base"/>
  <xacro:segment i="2" parent="link_1"/>
</robot>
""")
    robot = optas.RobotModel(xacro_filename=str(xacro_file))
    assert robot.actuated_joint_names == ["joint_1", "joint_2"]
    assert robot.get_urdf_dirname() == tmp_path
    q1, q2 = 0.3, -0.8
    # rotations about y: a point at +z by L swings to (L sin q, 0, L cos q)
    expected = [0.25 * np.sin(q1), 0.0, 0.25 + 0.25 * np.cos(q1)]
    np.testing.assert_allclose(robot.get_global_link_position("link_2", [q1, q2]).full().ravel(), expected, atol=TOL)


def test_floating_base():
    path = robot_paths.KUKA_IIWA()
    fixed = PinocchioReference(path, optas.RobotModel(urdf_filename=path).actuated_joint_names)
    robot = optas.RobotModel(urdf_filename=path, floating_base=True)
    assert robot.ndof == 13
    assert robot.actuated_joint_names[:6] == ["floating_base_x", "floating_base_y", "floating_base_z",
                                              "floating_base_yaw", "floating_base_pitch", "floating_base_roll"]
    lo = robot.lower_actuated_joint_limits.full().ravel()
    assert np.all(lo[:6] == -np.inf)
    rng = np.random.default_rng(8)
    for _ in range(3):
        base = rng.uniform(-1, 1, 6)
        qa = rng.uniform(-2, 2, 7)
        q = np.concatenate([base, qa])
        x, y, z, yaw, pitch, roll = base
        Tb = _T([x, y, z], [roll, pitch, yaw])
        fixed.placements(qa)
        for link in ("lbr_iiwa_link_0", "lbr_iiwa_link_4", "lbr_iiwa_link_7"):
            np.testing.assert_allclose(robot.get_global_link_transform(link, q).full(), Tb @ fixed.transform(link),
                                       atol=TOL)
        # the base twist columns: translation rows are the identity for a point on the body
        J = robot.get_global_link_geometric_jacobian("lbr_iiwa_link_7", q).full()
        np.testing.assert_allclose(J[:3, :3], np.eye(3), atol=TOL)
        np.testing.assert_allclose(J[3:, :3], np.zeros((3, 3)), atol=TOL)


def test_pr2_with_ros1_transmissions_loads():
    """urdf_parser_py rejects the PR2's ROS-1 <transmission> blocks; they are dropped, not fatal."""
    path = robot_paths.example_robot("pr2_description/urdf/pr2.urdf")
    robot = optas.RobotModel(urdf_filename=path)
    ref = PinocchioReference(path, robot.actuated_joint_names)
    q = np.random.default_rng(11).uniform(-0.2, 0.2, robot.ndof)
    ref.placements(q)
    for link in ("r_gripper_l_finger_tip_link", "l_gripper_r_finger_tip_link", "head_tilt_link"):
        np.testing.assert_allclose(robot.get_global_link_transform(link, q).full(), ref.transform(link), atol=TOL)


def test_mimic_chain_resolved():
    urdf = """<robot name="chain"><link name="a"/><link name="b"/><link name="c"/><link name="d"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="1 0 0"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="j1" multiplier="2" offset="0.1"/></joint>
      <joint name="j3" type="revolute"><parent link="c"/><child link="d"/><origin xyz="1 0 0"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="j2" multiplier="-1" offset="0.5"/></joint>
      </robot>"""
    robot = optas.RobotModel(urdf_string=urdf)
    assert robot.actuated_joint_names == ["j1"]
    q1 = 0.3
    q2 = 2 * q1 + 0.1
    q3 = -q2 + 0.5
    yaw = q1 + q2 + q3
    T = robot.get_global_link_transform("d", [q1]).full()
    np.testing.assert_allclose(T[:2, 3], [np.cos(q1) + np.cos(q1 + q2), np.sin(q1) + np.sin(q1 + q2)], atol=TOL)
    np.testing.assert_allclose(T[:2, 0], [np.cos(yaw), np.sin(yaw)], atol=TOL)
    J = robot.get_global_link_geometric_jacobian("d", [q1]).full()
    np.testing.assert_allclose(J[5, 0], 1 + 2 - 2, atol=TOL)  # d(yaw)/dq1


def test_cli_info(capsys):
    from optas.cli import main

    path = robot_paths.PANDA()
    assert main(["info", path]) == 0
    out = capsys.readouterr().out
    assert "degrees of freedom: 8" in out
    assert "root link: panda_link0" in out
    assert "panda_finger_joint2" in out and "mimics panda_finger_joint1" in out
    for j in _urdf_joints(path):
        assert j[0] in out
    assert "panda_hand" in out


# --------------------------------------------------------------------------- errors


def test_error_missing_file(tmp_path):
    missing = tmp_path / "nowhere" / "robot.urdf"
    with pytest.raises(FileNotFoundError) as e:
        optas.RobotModel(urdf_filename=str(missing))
    assert str(missing) in str(e.value)


def test_error_malformed_xml(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="x"><link name="a"></robot>')
    with pytest.raises(URDFError) as e:
        optas.RobotModel(urdf_filename=str(bad))
    msg = str(e.value)
    assert str(bad) in msg and "malformed XML" in msg and "mismatched tag" in msg


def test_error_not_a_robot(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/></joint></robot>')
    with pytest.raises(URDFError, match="bad.urdf"):
        optas.RobotModel(urdf_filename=str(bad))


def test_error_unsupported_joint_type():
    urdf = """<robot name="p"><link name="a"/><link name="b"/>
      <joint name="slider_plane" type="planar"><parent link="a"/><child link="b"/></joint></robot>"""
    with pytest.raises(JointTypeNotSupported) as e:
        optas.RobotModel(urdf_string=urdf)
    assert "slider_plane" in str(e.value) and "planar" in str(e.value)


def test_error_unknown_link_and_joint_names():
    robot = optas.RobotModel(urdf_filename=robot_paths.KUKA_IIWA())
    q = np.zeros(7)
    with pytest.raises(UnknownNameError) as e:
        robot.get_global_link_position("lbr_iiwa_link_77", q)
    assert "'lbr_iiwa_link_77'" in str(e.value) and "'lbr_iiwa_link_7'" in str(e.value)
    with pytest.raises(UnknownNameError, match="'lbr_iiwa_link_7'"):
        robot.get_link_transform("lbr_iiwa_link_7", q, "lbr_iiwa_lnk_7")
    with pytest.raises(UnknownNameError, match="'lbr_iiwa_link_3'"):
        robot.get_global_link_geometric_jacobian_function("lbr_iiwa_link_3x")
    with pytest.raises(UnknownNameError) as e:
        robot.get_joint_lower_limit("lbr_iiwa_joint_9")
    assert "'lbr_iiwa_joint_9'" in str(e.value) and "'lbr_iiwa_joint_" in str(e.value)
    with pytest.raises(UnknownNameError, match="'lbr_iiwa_joint_2'"):
        robot.get_actuated_joint_index("lbr_iiwa_joint_22")
    with pytest.raises(ValueError, match="'x', 'y', 'z' or a"):
        robot.get_global_link_axis("lbr_iiwa_link_7", q, "w")


def test_error_wrong_joint_vector_length():
    robot = optas.RobotModel(urdf_filename=robot_paths.KUKA_IIWA())
    for call in (lambda: robot.get_global_link_position("lbr_iiwa_link_7", np.zeros(6)),
                 lambda: robot.get_global_link_geometric_jacobian("lbr_iiwa_link_7", cs.SX.sym("q", 8)),
                 lambda: robot.rnea(np.zeros(7), np.zeros(7), np.zeros(5)),
                 lambda: robot.mass_matrix([0.0] * 3)):
        with pytest.raises(ShapeError) as e:
            call()
        assert "7" in str(e.value) and "expects 7 rows" in str(e.value)


def test_error_unknown_param_joint():
    path = robot_paths.PANDA()
    with pytest.raises(UnknownNameError) as e:
        optas.RobotModel(urdf_filename=path, param_joints=["panda_joint44"])
    assert "'panda_joint44'" in str(e.value) and "'panda_joint4'" in str(e.value)
    with pytest.raises(ValueError, match="mimic"):
        optas.RobotModel(urdf_filename=path, param_joints=["panda_finger_joint2"])
    with pytest.raises(ValueError, match="fixed"):
        optas.RobotModel(urdf_filename=path, param_joints=["panda_joint8"])


def test_error_xacro_not_installed(tmp_path, monkeypatch):
    f = tmp_path / "r.urdf.xacro"
    f.write_text('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro"><link name="a"/></robot>')
    monkeypatch.setitem(sys.modules, "xacro", None)  # makes `import xacro` raise ImportError
    with pytest.raises(ImportError) as e:
        optas.RobotModel(xacro_filename=str(f))
    assert "pip install xacro" in str(e.value) and str(f) in str(e.value)


def test_error_mimic_of_unknown_joint():
    urdf = """<robot name="m"><link name="a"/><link name="b"/>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="jx"/></joint></robot>"""
    with pytest.raises(UnknownNameError, match="'jx'"):
        optas.RobotModel(urdf_string=urdf)


def test_deprecated_names_forward_with_a_warning():
    import pybullet_data

    robot = optas.RobotModel(os.path.join(pybullet_data.getDataPath(), "kuka_iiwa", "model.urdf"))
    q = np.linspace(0.1, 0.7, robot.ndof)
    tip = robot.link_names[-1]
    with pytest.warns(DeprecationWarning, match="get_global_link_linear_jacobian"):
        old = robot.get_global_linear_jacobian(tip, q)
    np.testing.assert_allclose(old.full(), robot.get_global_link_geometric_jacobian(tip, q).full()[:3], atol=1e-12)
    with pytest.warns(DeprecationWarning):
        f = robot.get_global_angular_geometric_jacobian_function(tip)
    np.testing.assert_allclose(f(q).full(), robot.get_global_link_geometric_jacobian(tip, q).full()[3:], atol=1e-12)


def test_link_axis_as_a_direction_in_the_link_frame():
    import pybullet_data

    robot = optas.RobotModel(os.path.join(pybullet_data.getDataPath(), "kuka_iiwa", "model.urdf"))
    q = np.linspace(-0.5, 0.5, robot.ndof)
    tip = robot.link_names[-1]
    R = robot.get_global_link_rotation(tip, q).full()
    d = np.array([1.0, 2.0, -2.0])
    np.testing.assert_allclose(robot.get_global_link_axis(tip, q, d).full().ravel(), R @ d / 3.0, atol=1e-12)
    np.testing.assert_allclose(robot.get_global_link_axis(tip, q, "y").full().ravel(), R[:, 1], atol=1e-12)
    with pytest.raises(ValueError, match="axis"):
        robot.get_global_link_axis(tip, q, [0.0, 0.0, 0.0])
