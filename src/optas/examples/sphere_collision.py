"""Sphere collision avoidance for several links: the arm moves past a ball without touching it.

``builder.sphere_collision_avoidance_constraints`` puts a sphere on each listed
link's origin and keeps it out of each spherical obstacle at every time step.
It adds the parameters ``"<link>_radii"``, ``"<obstacle>_position"`` and
``"<obstacle>_radii"``, set with ``reset_parameters`` like any other.

    python -m optas.examples.sphere_collision [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "sphere_collision"


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Plan past the ball; return the smallest gap between link spheres and the ball (m, PyBullet FK)."""
    urdf, tip = C.kuka_lwr()
    T = 15 if quick else 30
    robot = optas.RobotModel(urdf_filename=urdf, time_derivs=[0, 1])
    name = robot.get_name()
    links = robot.link_names[3:8] + [tip]  # forearm, wrist and tool
    builder = optas.OptimizationBuilder(T=T, robots=robot)
    qc, pg = builder.add_parameter("qc", robot.ndof), builder.add_parameter("pg", 3)
    Q = builder.get_model_states(name)
    builder.add_cost_term("goal", optas.sumsqr(robot.get_global_link_position(tip, Q[:, -1]) - pg))
    builder.add_cost_term("smooth", 1e-4 * optas.sumsqr(builder.get_model_states(name, time_deriv=1)))
    builder.integrate_model_states(name, time_deriv=1, dt=0.1)
    builder.initial_configuration(name, qc)
    builder.enforce_model_limits(name)
    builder.sphere_collision_avoidance_constraints(name, ["ball"], link_names=links)
    solver = optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet())

    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    p0 = np.asarray(robot.get_global_link_position(tip, q0)).flatten()
    goal = p0 + np.array([0.0, 0.6, 0.0])
    ball, ball_r, link_r = p0 + np.array([0.15, 0.3, 0.05]), 0.12, 0.06
    params = {"qc": q0, "pg": goal, "ball_position": ball, "ball_radii": ball_r}
    params.update({f"{link}_radii": link_r for link in links})
    solver.reset_parameters(params)
    solver.reset_initial_seed({f"{name}/q": np.tile(q0[:, None], (1, T))})
    plan = np.asarray(solver.solve()[f"{name}/q"])

    sim = C.Sim(urdf, robot.actuated_joint_names, gui=gui)
    gaps, tip_path = [], []
    for k in range(T):
        sim.reset(plan[:, k])
        gaps.append([np.linalg.norm(sim.link_position(link) - ball) - ball_r - link_r for link in links])
        tip_path.append(sim.link_position(tip))
    sim.close()
    gaps, tip_path = np.array(gaps), np.array(tip_path)

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, link in enumerate(links):
        ax.plot(1e2 * gaps[:, i], label=link)
    ax.axhline(0, color="r", ls=":")
    ax.set(xlabel="time step", ylabel="gap to the ball [cm]", title="link spheres vs obstacle (PyBullet FK)")
    ax.legend(fontsize=7)
    files = [C.save(fig, outdir / "gaps.png", gui)]
    return {"solved": solver.did_solve(), "min_gap_m": float(gaps.min()),
            "goal_error_m": float(np.linalg.norm(tip_path[-1] - goal)), "links": links, "files": files,
            "view": C.plan_view(robot, plan, np.arange(T) * 0.1, obstacles=[(ball, ball_r)],
                                paths={"goal": np.column_stack([p0, goal])}, trace_link=tip)}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
