"""The README's first example runs as copied, and its plan does what the README says."""

from __future__ import annotations

import pathlib
import re

import numpy as np

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def first_example() -> str:
    """The first ``python`` block of the README's "A problem in a few lines"."""
    text = README.read_text()
    section = text[text.index("## A problem in a few lines"):]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "the README's first example is not a python block"
    return match.group(1)


def test_the_readme_example_runs_as_copied_and_reaches_its_goal(capsys):
    scope: dict = {}
    exec(compile(first_example(), str(README), "exec"), scope)  # as a user pastes it
    solver, plan, robot = scope["solver"], scope["plan"], scope["robot"]
    assert solver.did_solve(), solver.status
    assert capsys.readouterr().out.strip() == str(solver.picked)  # what auto picked, and why
    Q = np.asarray(plan)
    assert Q.shape == (robot.ndof, 20)
    np.testing.assert_allclose(Q[:, 0], scope["q_now"], atol=1e-9)  # the plan starts at the measurement
    # PyBullet's forward kinematics (an independent reference) of the first and last configurations
    import pybullet as pb

    import optas

    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(optas.robots.path("kuka_lwr"), useFixedBase=True, physicsClientId=client)
        joints = [j for j in range(pb.getNumJoints(body, physicsClientId=client))
                  if pb.getJointInfo(body, j, physicsClientId=client)[2] != pb.JOINT_FIXED]
        link = next(j for j in range(pb.getNumJoints(body, physicsClientId=client))
                    if pb.getJointInfo(body, j, physicsClientId=client)[12].decode() == "end_effector_ball")

        def tip(q: np.ndarray) -> np.ndarray:
            for j, qj in zip(joints, q):
                pb.resetJointState(body, j, float(qj), physicsClientId=client)
            return np.asarray(pb.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)[4])

        start, end = tip(Q[:, 0]), tip(Q[:, -1])
    finally:
        pb.disconnect(client)
    goal = np.array([0.5, 0.0, 0.6])
    # the goal is a cost traded against smoothness (1e-3 ‖dq‖²), not a constraint: the tip gets within a few
    # centimetres of it from more than 20 cm away
    assert np.linalg.norm(start - goal) > 0.2
    assert np.linalg.norm(end - goal) < 0.05
