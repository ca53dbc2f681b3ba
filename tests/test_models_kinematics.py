"""Forward kinematics and Jacobians of RobotModel against Pinocchio and PyBullet.

References are independent implementations (Pinocchio's URDF parser and
algorithms; PyBullet's own forward kinematics), evaluated at random joint
configurations with a fixed seed. Tolerance 1e-9.

Mimic joints: Pinocchio 4 is built with ``mimic=True``, so it moves a mimic
joint as ``multiplier * q[parent] + offset`` and credits its motion to the
parent's column of the Jacobian, which is what optas does. PyBullet ignores
``<mimic>``, so there the test sets each mimic joint's state itself.

PyBullet keeps parts of its link poses in single precision (its quaternions
are off unit norm by ~2e-8 and positions differ from Pinocchio's by up to
~1e-7), so it is checked to 1e-6; Pinocchio is the 1e-9 reference.
"""

from __future__ import annotations

import casadi as cs
import numpy as np
import pytest

import optas
import robot_paths
from robot_paths import PinocchioReference

TOL = 1e-9
PYBULLET_TOL = 1e-6
N_CONFIGS = 3

ROBOTS = {
    "kuka_iiwa": robot_paths.KUKA_IIWA,
    "franka_panda_pybullet": robot_paths.FRANKA_PANDA_PB,
    "ur5": robot_paths.UR5,
    "panda_mimic": robot_paths.PANDA,
    "baxter_tree": robot_paths.BAXTER,
    "tiago_tree_continuous": robot_paths.TIAGO,
    "pr2_tree_mimic": robot_paths.PR2,
    "kuka_lwr": robot_paths.kuka_lwr,
}


def random_q(robot: optas.RobotModel, rng: np.random.Generator) -> np.ndarray:
    lo = np.array(robot.lower_actuated_joint_limits.full()).ravel()
    hi = np.array(robot.upper_actuated_joint_limits.full()).ravel()
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    return rng.uniform(lo, hi)


@pytest.fixture(scope="module", params=list(ROBOTS))
def setup(request):
    path = ROBOTS[request.param]()
    robot = optas.RobotModel(urdf_filename=path)
    ref = PinocchioReference(path, robot.actuated_joint_names)
    rng = np.random.default_rng(1234)
    return request.param, path, robot, ref, [random_q(robot, rng) for _ in range(N_CONFIGS)]


def _links_for_jacobians(robot: optas.RobotModel, count: int = 6):
    """A spread of links: the leaves (end effectors) first, then some inner links."""
    tree = robot._tree
    leaves = [link for link in tree.link_names if not tree.children.get(link)]
    inner = [link for link in tree.link_names if link not in leaves]
    picked = leaves[:count] + inner[1::max(1, len(inner) // 3)]
    return list(dict.fromkeys(picked))


def test_every_link_world_transform(setup):
    _, _, robot, ref, configs = setup
    for q in configs:
        ref.placements(q)
        for link in robot.link_names:
            T = robot.get_global_link_transform(link, q)
            assert isinstance(T, cs.DM) and T.shape == (4, 4)
            np.testing.assert_allclose(T.full(), ref.transform(link), atol=TOL, err_msg=link)
            np.testing.assert_allclose(robot.get_global_link_position(link, q).full().ravel(),
                                       ref.transform(link)[:3, 3], atol=TOL)
            np.testing.assert_allclose(robot.get_global_link_rotation(link, q).full(),
                                       ref.transform(link)[:3, :3], atol=TOL)


def test_relative_transforms(setup):
    _, _, robot, ref, configs = setup
    links = robot.link_names
    rng = np.random.default_rng(7)
    for q in configs:
        ref.placements(q)
        for _ in range(8):
            link, base = (links[i] for i in rng.choice(len(links), 2, replace=False))
            expected = np.linalg.inv(ref.transform(base)) @ ref.transform(link)
            np.testing.assert_allclose(robot.get_link_transform(link, q, base).full(), expected, atol=TOL)
            np.testing.assert_allclose(robot.get_link_position(link, q, base).full().ravel(), expected[:3, 3],
                                       atol=TOL)
            np.testing.assert_allclose(robot.get_link_rotation(link, q, base).full(), expected[:3, :3], atol=TOL)
            for axis, col in zip("xyz", range(3)):
                np.testing.assert_allclose(robot.get_link_axis(link, q, axis, base).full().ravel(),
                                           expected[:3, col], atol=TOL)


def _quat_to_matrix(x, y, z, w):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _same_up_to_sign(a, b):
    a, b = np.ravel(a), np.ravel(b)
    return min(np.abs(a - b).max(), np.abs(a + b).max())


def test_quaternions_and_rpy(setup):
    _, _, robot, ref, configs = setup
    pin = ref.pin
    links = robot.link_names
    for q in configs:
        ref.placements(q)
        for link in links:
            Tref = ref.transform(link)
            quat = robot.get_global_link_quaternion(link, q).full().ravel()
            assert abs(np.linalg.norm(quat) - 1) < TOL
            assert _same_up_to_sign(quat, pin.Quaternion(Tref[:3, :3]).coeffs()) < TOL  # coeffs() is xyzw
            np.testing.assert_allclose(_quat_to_matrix(*quat), Tref[:3, :3], atol=TOL)
            # rpy is the URDF convention R = Rz(yaw) Ry(pitch) Rx(roll)
            rpy = robot.get_global_link_rpy(link, q).full().ravel()
            np.testing.assert_allclose(pin.rpy.rpyToMatrix(*rpy), Tref[:3, :3], atol=1e-8)
        base = links[len(links) // 2]
        link = links[-1]
        quat = robot.get_link_quaternion(link, q, base).full().ravel()
        Rrel = Tref_rel = (np.linalg.inv(ref.transform(base)) @ ref.transform(link))[:3, :3]
        np.testing.assert_allclose(_quat_to_matrix(*quat), Rrel, atol=TOL)
        np.testing.assert_allclose(robot.get_link_rotation(link, q, base).full(), Tref_rel, atol=TOL)


def test_geometric_jacobian_vs_pinocchio(setup):
    _, _, robot, ref, configs = setup
    links = _links_for_jacobians(robot)
    for q in configs:
        ref.placements(q)
        for link in links:
            J = robot.get_global_link_geometric_jacobian(link, q).full()
            assert J.shape == (6, robot.ndof)
            Jref = ref.jacobian(link)
            np.testing.assert_allclose(J, Jref, atol=TOL, err_msg=link)
            np.testing.assert_allclose(robot.get_global_link_linear_jacobian(link, q).full(), Jref[:3], atol=TOL)
            np.testing.assert_allclose(robot.get_global_link_angular_geometric_jacobian(link, q).full(), Jref[3:],
                                       atol=TOL)
            # Yoshikawa manipulability from Pinocchio's Jacobian (singular values: no determinant at all);
            # 0, not NaN, for links with fewer than six joints before them (sqrt magnifies round-off there)
            w = float(np.prod(np.linalg.svd(Jref, compute_uv=False)[:6])) if robot.ndof >= 6 else 0.0
            assert float(robot.get_global_link_manipulability(link, q)) == pytest.approx(w, rel=1e-7, abs=1e-6)


def _rpy_rate_matrix(rpy):
    """E with ω = E · d(roll, pitch, yaw)/dt for R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cy, sy, cp, sp = np.cos(y), np.sin(y), np.cos(p), np.sin(p)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def test_analytical_jacobian(setup):
    _, _, robot, ref, configs = setup
    links = _links_for_jacobians(robot, 3)
    for q in configs:
        ref.placements(q)
        for link in links:
            JA = robot.get_global_link_analytical_jacobian(link, q).full()
            Jref = ref.jacobian(link)
            rpy = robot.get_global_link_rpy(link, q).full().ravel()
            E = _rpy_rate_matrix(rpy)
            if abs(np.cos(rpy[1])) < 1e-3:
                continue  # gimbal lock: d(rpy)/dq is unbounded
            np.testing.assert_allclose(JA[:3], Jref[:3], atol=TOL)
            np.testing.assert_allclose(JA[3:], np.linalg.solve(E, Jref[3:]), atol=1e-8)
            np.testing.assert_allclose(robot.get_global_link_angular_analytical_jacobian(link, q).full(), JA[3:],
                                       atol=TOL)
            # and against central finite differences of rpy (wrapped to (-pi, pi])
            h = 1e-6
            fd = np.zeros((3, robot.ndof))
            for i in range(robot.ndof):
                dq = np.zeros(robot.ndof)
                dq[i] = h
                d = (robot.get_global_link_rpy(link, q + dq).full() - robot.get_global_link_rpy(link, q - dq).full())
                fd[:, i] = ((d.ravel() + np.pi) % (2 * np.pi) - np.pi) / (2 * h)
            np.testing.assert_allclose(JA[3:], fd, atol=1e-6)


def test_base_frame_jacobians(setup):
    _, _, robot, ref, configs = setup
    links = robot.link_names
    tree = robot._tree
    # a moving base (an inner link of a chain) exercises the d(base)/dq terms
    base = [link for link in links if tree.parent_joint[link] and tree.joints[tree.parent_joint[link]].is_moving][1]
    tip = _links_for_jacobians(robot, 1)[0]
    qs = cs.SX.sym("q", robot.ndof)
    dpos = cs.Function("dpos", [qs], [cs.jacobian(robot.get_link_position(tip, qs, base), qs)])
    drpy = cs.Function("drpy", [qs], [cs.jacobian(robot.get_link_rpy(tip, qs, base), qs)])
    for q in configs:
        ref.placements(q)
        J = robot.get_link_geometric_jacobian(tip, q, base).full()
        np.testing.assert_allclose(J[:3], dpos(q).full(), atol=TOL)
        # Pinocchio: relative twist of tip w.r.t. base, expressed in the base frame
        Tb, Tt = ref.transform(base), ref.transform(tip)
        Jb, Jt = ref.jacobian(base), ref.jacobian(tip)
        d = Tt[:3, 3] - Tb[:3, 3]
        lin = Tb[:3, :3].T @ (Jt[:3] - Jb[:3] + np.cross(d, Jb[3:].T).T)
        ang = Tb[:3, :3].T @ (Jt[3:] - Jb[3:])
        np.testing.assert_allclose(J, np.vstack([lin, ang]), atol=TOL)
        np.testing.assert_allclose(robot.get_link_linear_jacobian(tip, q, base).full(), lin, atol=TOL)
        np.testing.assert_allclose(robot.get_link_angular_geometric_jacobian(tip, q, base).full(), ang, atol=TOL)
        JA = robot.get_link_analytical_jacobian(tip, q, base).full()
        np.testing.assert_allclose(JA[:3], lin, atol=TOL)
        np.testing.assert_allclose(JA[3:], drpy(q).full(), atol=TOL)
        np.testing.assert_allclose(robot.get_link_angular_analytical_jacobian(tip, q, base).full(), JA[3:],
                                   atol=TOL)


def test_function_twins_mapped_and_numpy(setup):
    _, _, robot, ref, configs = setup
    tip = _links_for_jacobians(robot, 1)[0]
    base = robot.link_names[1]
    Q = np.column_stack(configs)
    n = Q.shape[1]
    refs = []
    for q in configs:
        ref.placements(q)
        refs.append((ref.transform(tip), ref.jacobian(tip), np.linalg.inv(ref.transform(base)) @ ref.transform(tip)))

    fpos = robot.get_global_link_position_function(tip, n=n)
    assert isinstance(fpos, cs.Function)
    np.testing.assert_allclose(fpos(Q).full(), np.column_stack([r[0][:3, 3] for r in refs]), atol=TOL)
    # the plain methods also evaluate column by column
    np.testing.assert_allclose(robot.get_global_link_position(tip, Q).full(), fpos(Q).full(), atol=TOL)

    # Matrix quantities over several columns: a list, one matrix per column (the published contract).
    fT = robot.get_global_link_transform_function(tip, n=n)
    for got, r in zip(fT(Q), refs):
        np.testing.assert_allclose(got.full(), r[0], atol=TOL)
    fJ = robot.get_global_link_geometric_jacobian_function(tip, n=n)
    for got, r in zip(fJ(Q), refs):
        np.testing.assert_allclose(got.full(), r[1], atol=TOL)
    fTb = robot.get_link_transform_function(tip, base, n=n)
    for got, r in zip(fTb(Q), refs):
        np.testing.assert_allclose(got.full(), r[2], atol=TOL)
    direct = robot.get_global_link_transform(tip, Q)
    assert isinstance(direct, list) and len(direct) == n
    for got, r in zip(direct, refs):
        np.testing.assert_allclose(got.full(), r[0], atol=TOL)

    q0 = configs[0]
    fp_np = robot.get_global_link_position_function(tip, numpy_output=True)
    out = fp_np(q0)
    assert isinstance(out, np.ndarray) and out.shape == (3,)
    np.testing.assert_allclose(out, refs[0][0][:3, 3], atol=TOL)
    fJ_np = robot.get_global_link_geometric_jacobian_function(tip, numpy_output=True)
    assert isinstance(fJ_np(q0), np.ndarray)
    np.testing.assert_allclose(fJ_np(q0), refs[0][1], atol=TOL)
    fq_np = robot.get_link_quaternion_function(tip, base, numpy_output=True)
    assert _same_up_to_sign(fq_np(q0), ref.pin.Quaternion(refs[0][2][:3, :3]).coeffs()) < TOL
    fR_np = robot.get_global_link_rotation_function(tip, n=n, numpy_output=True)
    for got, r in zip(fR_np(Q), refs):
        assert isinstance(got, np.ndarray)
        np.testing.assert_allclose(got, r[0][:3, :3], atol=TOL)


def test_symbolic_input_gives_same_numbers(setup):
    _, _, robot, ref, configs = setup
    tip = _links_for_jacobians(robot, 1)[0]
    qs = cs.SX.sym("q", robot.ndof)
    T = robot.get_global_link_transform(tip, qs)
    assert isinstance(T, cs.SX)
    f = cs.Function("f", [qs], [T, robot.get_global_link_geometric_jacobian(tip, qs)])
    qm = cs.MX.sym("q", robot.ndof)
    assert isinstance(robot.get_global_link_position(tip, qm), cs.MX)
    for q in configs[:1]:
        ref.placements(q)
        Tn, Jn = f(q)
        np.testing.assert_allclose(Tn.full(), ref.transform(tip), atol=TOL)
        np.testing.assert_allclose(Jn.full(), ref.jacobian(tip), atol=TOL)
        # list input
        np.testing.assert_allclose(robot.get_global_link_transform(tip, list(q)).full(), ref.transform(tip), atol=TOL)


# ---------------------------------------------------------------------------- PyBullet


def _without_meshes(path: str, tmp_path) -> str:
    """Copy of a URDF without visual/collision elements (PyBullet refuses missing mesh files)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    out = tmp_path / "no_meshes.urdf"
    ET.ElementTree(root).write(out)
    return str(out)


def _pybullet_fk(path, robot, configs):
    """World frames (URDF link frames) of every non-base link from PyBullet's own FK."""
    import pybullet as p

    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(path, useFixedBase=True, physicsClientId=client)
        info = [p.getJointInfo(body, i, physicsClientId=client)
                for i in range(p.getNumJoints(body, physicsClientId=client))]
        tree = robot._tree
        out = []
        for q in configs:
            value = dict(zip(robot.actuated_joint_names, q))
            for j in tree.joints.values():  # PyBullet ignores <mimic>: drive mimic joints by hand
                if j.is_moving and j.mimic is not None:
                    value[j.name] = j.mimic.multiplier * value[j.mimic.joint] + j.mimic.offset
            for i, ji in enumerate(info):
                name = ji[1].decode()
                if name in value:
                    p.resetJointState(body, i, value[name], physicsClientId=client)
            frames = {}
            for i, ji in enumerate(info):
                st = p.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=client)
                frames[ji[12].decode()] = (np.array(st[4]), np.array(st[5]))  # worldLinkFrame position, xyzw
            out.append(frames)
        return out
    finally:
        p.disconnect(physicsClientId=client)


@pytest.mark.parametrize("name", ["kuka_iiwa", "franka_panda_pybullet", "kuka_lwr"])
def test_against_pybullet_fk(name, tmp_path):
    path = ROBOTS[name]()
    robot = optas.RobotModel(urdf_filename=path)
    rng = np.random.default_rng(99)
    configs = [random_q(robot, rng) for _ in range(N_CONFIGS)]
    frames = _pybullet_fk(_without_meshes(path, tmp_path), robot, configs)
    assert frames and len(frames[0]) == len(robot.link_names) - 1
    for q, fr in zip(configs, frames):
        for link, (pos, quat) in fr.items():
            np.testing.assert_allclose(robot.get_global_link_position(link, q).full().ravel(), pos,
                                       atol=PYBULLET_TOL, err_msg=link)
            ours = robot.get_global_link_quaternion(link, q).full().ravel()
            assert _same_up_to_sign(ours, quat) < PYBULLET_TOL, link
