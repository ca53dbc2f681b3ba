"""Rigid-body dynamics of RobotModel against Pinocchio (rnea, crba, gravity, aba).

Random configurations, velocities and accelerations with a fixed seed; the
tolerance is 1e-8 relative to the size of the reference quantity. Mimic joints
(Panda fingers, Baxter grippers) are built into Pinocchio with ``mimic=True``;
both sides map a mimic joint's force onto its parent DoF
(``tau[parent] += multiplier * tau[mimic]``), so the results must agree.
Pinocchio 4's ``aba`` refuses mimic joints ("does not support Joint Mimic"),
so for those robots the forward-dynamics reference is Pinocchio's own
``M⁻¹ (tau − nonLinearEffects)`` from ``crba``.
"""

from __future__ import annotations

import casadi as cs
import numpy as np
import pytest

import optas
import robot_paths
from robot_paths import PinocchioReference

RTOL = 1e-8
N_CONFIGS = 3

ROBOTS = {
    "kuka_iiwa": robot_paths.KUKA_IIWA,
    "ur5": robot_paths.UR5,
    "panda_mimic": robot_paths.PANDA,
    "kuka_lwr": robot_paths.kuka_lwr,
    "baxter_tree": robot_paths.BAXTER,
    "tiago_tree": robot_paths.TIAGO,
}


def close(actual, expected, rtol=RTOL):
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    scale = max(1.0, np.abs(expected).max())
    err = np.abs(actual - expected).max() / scale
    assert err < rtol, f"relative error {err:.3g} (scale {scale:.3g})"


@pytest.fixture(scope="module", params=list(ROBOTS))
def setup(request):
    path = ROBOTS[request.param]()
    robot = optas.RobotModel(urdf_filename=path)
    ref = PinocchioReference(path, robot.actuated_joint_names)
    rng = np.random.default_rng(2024)
    n = robot.ndof
    lo = np.array(robot.lower_actuated_joint_limits.full()).ravel()
    hi = np.array(robot.upper_actuated_joint_limits.full()).ravel()
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    states = [(rng.uniform(lo, hi), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)) for _ in range(N_CONFIGS)]
    return robot, ref, states


def pinocchio_forward_dynamics(ref: PinocchioReference, q, qd, tau) -> np.ndarray:
    """Pinocchio's qdd in optas ordering: ``aba``, or M⁻¹(τ − h) where aba cannot handle mimic joints."""
    pin, model, data = ref.pin, ref.model, ref.data
    if model.njoints - 1 == len(ref.joints):  # no mimic joints in the Pinocchio model
        return ref.from_v(pin.aba(model, data, ref.q(q), ref.v(qd), ref.v(tau)))
    M = pin.crba(model, data, ref.q(q))
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(model, data, ref.q(q), ref.v(qd))
    return ref.from_v(np.linalg.solve(M, ref.v(tau) - h))


def test_rnea(setup):
    robot, ref, states = setup
    pin = ref.pin
    for q, qd, qdd in states:
        tau = robot.rnea(q, qd, qdd)
        assert isinstance(tau, cs.DM) and tau.shape == (robot.ndof, 1)
        expected = pin.rnea(ref.model, ref.data, ref.q(q), ref.v(qd), ref.v(qdd))
        close(tau.full().ravel(), ref.from_v(expected))


def test_rnea_custom_gravity(setup):
    robot, ref, states = setup
    pin = ref.pin
    g = np.array([0.3, -1.2, -3.7])
    ref.model.gravity.linear = g
    try:
        for q, qd, qdd in states[:1]:
            expected = pin.rnea(ref.model, ref.data, ref.q(q), ref.v(qd), ref.v(qdd))
            close(robot.rnea(q, qd, qdd, gravity=g).full().ravel(), ref.from_v(expected))
            expected_g = pin.computeGeneralizedGravity(ref.model, ref.data, ref.q(q))
            close(robot.gravity_torques(q, gravity=list(g)).full().ravel(), ref.from_v(expected_g))
    finally:
        ref.model.gravity.linear = np.array([0.0, 0.0, -9.81])


def test_mass_matrix(setup):
    robot, ref, states = setup
    pin = ref.pin
    for q, _, _ in states:
        M = robot.mass_matrix(q).full()
        Mp = pin.crba(ref.model, ref.data, ref.q(q))
        Mp = np.triu(Mp) + np.triu(Mp, 1).T  # Pinocchio fills the upper triangle only
        close(M, Mp[np.ix_(ref.v_index, ref.v_index)])
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0


def test_gravity_and_coriolis(setup):
    robot, ref, states = setup
    pin = ref.pin
    for q, qd, _ in states:
        g = pin.computeGeneralizedGravity(ref.model, ref.data, ref.q(q))
        close(robot.gravity_torques(q).full().ravel(), ref.from_v(g))
        nle = pin.nonLinearEffects(ref.model, ref.data, ref.q(q), ref.v(qd))  # C(q, qd) qd + g(q)
        close(robot.coriolis_centrifugal_torques(q, qd).full().ravel(), ref.from_v(nle - g))


def test_forward_dynamics(setup):
    robot, ref, states = setup
    rng = np.random.default_rng(5)
    for q, qd, _ in states:
        tau = rng.uniform(-10, 10, robot.ndof)
        qdd = robot.forward_dynamics(q, qd, tau).full().ravel()
        close(qdd, pinocchio_forward_dynamics(ref, q, qd, tau))
        close(robot.rnea(q, qd, qdd).full().ravel(), tau)  # and it inverts the inverse dynamics


def test_symbolic_evaluation_matches(setup):
    robot, ref, states = setup
    pin = ref.pin
    n = robot.ndof
    q, qd, qdd, tau = (cs.SX.sym(s, n) for s in ("q", "qd", "qdd", "tau"))
    exprs = [robot.rnea(q, qd, qdd), robot.mass_matrix(q), robot.gravity_torques(q),
             robot.coriolis_centrifugal_torques(q, qd)]
    assert all(isinstance(e, cs.SX) for e in exprs)
    f = cs.Function("dyn", [q, qd, qdd], exprs)
    qn, qdn, qddn = states[0]
    out = f(qn, qdn, qddn)
    close(out[0].full().ravel(), ref.from_v(pin.rnea(ref.model, ref.data, ref.q(qn), ref.v(qdn), ref.v(qddn))))
    Mp = pin.crba(ref.model, ref.data, ref.q(qn))
    close(out[1].full(), (np.triu(Mp) + np.triu(Mp, 1).T)[np.ix_(ref.v_index, ref.v_index)])
    close(out[2].full().ravel(), ref.from_v(pin.computeGeneralizedGravity(ref.model, ref.data, ref.q(qn))))
    # MX arguments go through the same cached functions
    qm = cs.MX.sym("q", n)
    assert isinstance(robot.gravity_torques(qm), cs.MX)
    if n <= 17:  # a symbolic solve of the 48-DoF Tiago is large; the numeric path covers it
        fd = cs.Function("fd", [q, qd, tau], [robot.forward_dynamics(q, qd, tau)])
        taun = np.linspace(-5, 5, n)
        close(fd(qn, qdn, taun).full().ravel(), pinocchio_forward_dynamics(ref, qn, qdn, taun))


def test_several_columns_evaluated_per_column(setup):
    robot, ref, states = setup
    Q = np.column_stack([s[0] for s in states])
    Qd = np.column_stack([s[1] for s in states])
    Qdd = np.column_stack([s[2] for s in states])
    tau = robot.rnea(Q, Qd, Qdd).full()
    assert tau.shape == (robot.ndof, len(states))
    for k, (q, qd, qdd) in enumerate(states):
        close(tau[:, k], robot.rnea(q, qd, qdd).full().ravel(), 1e-12)


def test_functions_are_cached():
    robot = optas.RobotModel(urdf_filename=robot_paths.KUKA_IIWA())
    robot.rnea(np.zeros(7), np.zeros(7), np.zeros(7))
    dyn = robot._dyn()
    f = dyn.function("rnea")
    robot.rnea(np.ones(7), np.ones(7), np.ones(7))
    assert dyn.function("rnea") is f and robot._dyn() is dyn


# ------------------------------------------------------------- analytic references


def _pendulum_urdf(first_joint: str = "revolute", fixed_tool: bool = True) -> str:
    tool = """
  <joint name="tool_joint" type="fixed"><parent link="l2"/><child link="tool"/>
    <origin xyz="0 0 -1.0" rpy="0.3 0 0"/></joint>
  <link name="tool"><inertial><mass value="0.5"/><origin xyz="0 0 0"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>""" if fixed_tool else ""
    return f"""<robot name="pendulum">
  <link name="world"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/><origin xyz="0 0 1"/></joint>
  <link name="base"/>
  <joint name="j1" type="{first_joint}"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <link name="l1"><inertial><mass value="2"/><origin xyz="0 0 -0.5"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 -1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <link name="l2"><inertial><mass value="1"/><origin xyz="0 0 -0.5"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>{tool}
</robot>"""


def test_double_pendulum_closed_form():
    """Point masses: m1 at 0.5 m on link 1, m2 at 0.5 m and a 0.5 kg tool at 1 m on link 2."""
    robot = optas.RobotModel(urdf_string=_pendulum_urdf())
    m1, m2, mt, l1 = 2.0, 1.0, 0.5, 1.0
    # link 2 lumps m2 (at 0.5) and the tool (at 1.0): mass, first moment, second moment
    M2, H2, J2 = m2 + mt, m2 * 0.5 + mt * 1.0, m2 * 0.25 + mt * 1.0
    g = 9.81
    for q1, q2, qd1, qd2 in [(0.3, -0.7, 0.5, 1.5), (2.0, 1.0, -1.0, 0.2)]:
        c2, s2 = np.cos(q2), np.sin(q2)
        M = np.array([[m1 * 0.25 + M2 * l1 ** 2 + J2 + 2 * H2 * l1 * c2, J2 + H2 * l1 * c2],
                      [J2 + H2 * l1 * c2, J2]])
        C = np.array([-H2 * l1 * s2 * (2 * qd1 * qd2 + qd2 ** 2), H2 * l1 * s2 * qd1 ** 2])
        # rotation about +y by q swings a point at -z towards -x; the height is -l cos(q)
        G = np.array([g * ((m1 * 0.5 + M2 * l1) * np.sin(q1) + H2 * np.sin(q1 + q2)), g * H2 * np.sin(q1 + q2)])
        q, qd = [q1, q2], [qd1, qd2]
        close(robot.mass_matrix(q).full(), M)
        close(robot.coriolis_centrifugal_torques(q, qd).full().ravel(), C)
        close(robot.gravity_torques(q).full().ravel(), G)
        qdd = np.array([0.4, -0.9])
        close(robot.rnea(q, qd, qdd).full().ravel(), M @ qdd + C + G)
        close(robot.forward_dynamics(q, qd, M @ qdd + C + G).full().ravel(), qdd)


def test_prismatic_first_joint_carries_everything():
    """A vertical prismatic first joint holds the total mass against gravity."""
    urdf = _pendulum_urdf().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 1"/>', 1).replace(
        'name="j1" type="revolute"', 'name="j1" type="prismatic"')
    robot = optas.RobotModel(urdf_string=urdf)
    for q in ([0.1, 0.5], [-0.4, 2.0]):
        tau = robot.gravity_torques(q).full().ravel()
        close(tau[0], 9.81 * 3.5)
        assert robot.mass_matrix(q).full()[0, 0] == pytest.approx(3.5, rel=1e-12)


def test_mimic_joint_chain_rule():
    """A joint mimicking j1 with multiplier k behaves like the system written with q2 = k q1 + c."""
    k, c = -0.7, 0.2
    urdf = _pendulum_urdf(fixed_tool=False).replace(
        '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 -1"/>'
        '<axis xyz="0 1 0"/>',
        f'<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 -1"/>'
        f'<axis xyz="0 1 0"/><mimic joint="j1" multiplier="{k}" offset="{c}"/>')
    mimic = optas.RobotModel(urdf_string=urdf)
    free = optas.RobotModel(urdf_string=_pendulum_urdf(fixed_tool=False))
    assert mimic.ndof == 1 and mimic.actuated_joint_names == ["j1"]
    Gm = np.array([[1.0], [k]])
    for q1, qd1, qdd1 in [(0.3, 0.8, -1.1), (-1.2, -0.4, 2.0)]:
        qf, qdf, qddf = [q1, k * q1 + c], [qd1, k * qd1], [qdd1, k * qdd1]
        close(mimic.rnea([q1], [qd1], [qdd1]).full().ravel(), Gm.T @ free.rnea(qf, qdf, qddf).full().ravel())
        close(mimic.mass_matrix([q1]).full(), Gm.T @ free.mass_matrix(qf).full() @ Gm)
        close(mimic.gravity_torques([q1]).full().ravel(), Gm.T @ free.gravity_torques(qf).full().ravel())


def test_floating_base_dynamics_free_fall():
    """With no joint torque on a floating body, gravity gives a straight fall (linear part)."""
    urdf = """<robot name="box"><link name="box"><inertial><mass value="3"/><origin xyz="0 0 0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.3"/></inertial></link></robot>"""
    robot = optas.RobotModel(urdf_string=urdf, floating_base=True)
    assert robot.ndof == 6
    q = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6]
    qdd = robot.forward_dynamics(q, np.zeros(6), np.zeros(6)).full().ravel()
    close(qdd, [0, 0, -9.81, 0, 0, 0])
    close(robot.gravity_torques(q).full().ravel(), [0, 0, 3 * 9.81, 0, 0, 0])
