"""The paper's code example: a collision-free plan to an end-effector goal around a sphere.

Joint positions ``q_t`` are states and joint velocities ``dq_t`` controls over
``T`` steps; the cost is the squared distance of the final end-effector
position to the goal; constraints are the start configuration, joint limits,
Euler integration and ``‖p(q_t) − o‖² ≥ r²`` at every step.

    python -m optas.examples.code_example [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "code_example"


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Plan, check the plan in PyBullet, plot it; return goal error and clearance (m)."""
    urdf, tip = C.kuka_lwr()
    T = 15 if quick else 30
    robot = optas.RobotModel(urdf_filename=urdf, time_derivs=[0, 1])
    name = robot.get_name()
    builder = optas.OptimizationBuilder(T=T, robots=[robot])

    # Everything that changes between queries is a parameter: one build, many solves.
    qc = builder.add_parameter("qc", robot.ndof)  # current configuration
    pg = builder.add_parameter("pg", 3)  # goal position (m)
    o = builder.add_parameter("o", 3)  # obstacle centre (m)
    r = builder.add_parameter("r")  # obstacle radius (m)
    dt = builder.add_parameter("dt")  # time step (s)

    Q = builder.get_model_states(name)
    pos = robot.get_global_link_position_function(tip, n=T)  # FK of every column at once
    P = pos(Q)
    builder.add_cost_term("goal", optas.sumsqr(P[:, -1] - pg))
    builder.add_cost_term("smooth", 1e-5 * optas.sumsqr(builder.get_model_states(name, time_deriv=1)))
    builder.integrate_model_states(name, time_deriv=1, dt=dt)
    builder.initial_configuration(name, qc)
    builder.enforce_model_limits(name)
    builder.add_geq_inequality_constraint("avoid", optas.sum1((P - o) ** 2), r**2)
    solver = optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet())

    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    p0 = np.asarray(robot.get_global_link_position(tip, q0)).flatten()
    goal = p0 + np.array([0.0, 0.5, 0.0])
    obstacle, radius = 0.5 * (p0 + goal), 0.1  # right on the straight line
    solver.reset_parameters({"qc": q0, "pg": goal, "o": obstacle, "r": radius, "dt": 0.1})
    # Start every state at q0 (feasible w.r.t. the obstacle) and let the solver move.
    solver.reset_initial_seed({f"{name}/q": np.tile(q0[:, None], (1, T))})
    solution = solver.solve()
    plan = np.asarray(solution[f"{name}/q"])

    # Check the plan with PyBullet's own forward kinematics.
    sim = C.Sim(urdf, robot.actuated_joint_names, gui=gui)
    path = []
    for k in range(T):
        sim.reset(plan[:, k])
        path.append(sim.link_position(tip))
    sim.close()
    path = np.array(path)
    clearance = np.linalg.norm(path - obstacle, axis=1) - radius

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.add_patch(plt.Circle((obstacle[1], obstacle[2]), radius, color="tab:red", alpha=0.3, label="obstacle"))
    ax.plot(path[:, 1], path[:, 2], "o-", label="end-effector (PyBullet FK)")
    ax.plot(goal[1], goal[2], "k*", ms=12, label="goal")
    ax.set(xlabel="y [m]", ylabel="z [m]", aspect="equal", title="plan around a sphere (y–z view)")
    ax.legend()
    files = [C.save(fig, outdir / "path.png", gui)]
    return {"solved": solver.did_solve(), "goal_error_m": float(np.linalg.norm(path[-1] - goal)),
            "min_clearance_m": float(clearance.min()), "start_error_m": float(np.linalg.norm(path[0] - p0)),
            "files": files,
            "view": C.plan_view(robot, plan, np.arange(T) * 0.1, obstacles=[(obstacle, radius)],
                                paths={"goal": np.column_stack([p0, goal])}, trace_link=tip)}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
