"""Runnable examples, each a module with ``run(quick=False, out=None, gui=False) -> dict`` and ``main(argv)``.

Run one with ``optas demo NAME`` or ``python -m optas.examples.NAME``; list them
with ``optas demo --list``. Plots go to ``out/NAME/`` under the current
directory (or ``--out DIR``); ``--quick`` shortens a run, ``--gui`` opens windows.
"""

from __future__ import annotations

from typing import Dict

#: name → one-line description, in the order a new user might read them.
EXAMPLES: Dict[str, str] = {
    "experiment2": "the paper's experiment 2: figure-of-eight IK tracking, solve time per cycle per solver vs TracIK",
    "experiment1": "the paper's experiment 1: 2-D task-space position vs full 6-D pose, reach",
    "code_example": "the paper's code example: collision-free plan to a goal around a sphere",
    "planar_ik": "IK (NLP) and differential IK (QP) on a planar 3-link arm",
    "figure_eight": "figure-of-eight trajectory plan on the 7-DoF KUKA, played back in PyBullet",
    "figure_eight_param": "the same with one joint held as a parameter (param_joints)",
    "dual_arm": "two arms in one problem, placed with base frames",
    "point_mass_planner": "plan a point mass around an obstacle (a task model)",
    "point_mass_mpc": "closed-loop MPC: moving obstacle, changing goal, warm start",
    "measured_state_mpc": "MPC fed its measured state, velocity at and just past its limit: no failed cycle",
    "arm_mpc": "arm MPC around an obstacle: IPOPT, converged SQP and one real-time SQP step per cycle",
    "ik_dataset": "pose-IK data set on every core: multi-start, throughput per engine beside TracIK",
    "mixed_integer": "mixed-integer planner around a box (bonmin, big-M)",
    "pushing": "non-prehensile pushing with complementarity constraints, then arm tracking",
    "sphere_collision": "sphere collision avoidance for several links",
    "collision_ik": "collision-free IK: the LWR's whole geometry clear of a table, a post and two spheres",
    "collision_plan": "collision-free plans whose straight joint line would hit the post",
    "torque_control": "velocity-level IK controller, RNEA torques, PyBullet in torque mode",
    "minimum_time": "minimum-time plan with optimize_time=True",
}

#: the example ``optas demo`` runs with no name
DEFAULT = "experiment2"
