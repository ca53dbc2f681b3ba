"""Collision-free IK on the paper's KUKA LWR among a table, a post and two spheres.

Each target is an end-effector position; the answer keeps every link (the URDF's collision geometry,
fitted with balls by :mod:`optas.collision`) at least 1 cm from every obstacle and from the arm's own
links, within the joint limits, as close to home as it can (cost 1e-3 ‖q − home‖²), seeded at home.
``setup("auto")`` picks SQP with elastic equalities (a far target's first step is always a feasible QP)
and IPOPT for what that fails. PyBullet, with the URDF's own shapes, checks every answer.

    python -m optas.examples.collision_ik [--quick] [--out DIR] [--render] [--view]
"""

from __future__ import annotations

import sys
import time
from typing import Optional, Sequence

import numpy as np

import optas
from optas.collision import robot_geometry
from optas.examples import _common as C, collision_scene as scene

NAME = "collision_ik"


def build(robot: optas.RobotModel, obstacles: list) -> optas.CasADiSolver:
    """The IK (:func:`~optas.examples.collision_scene.ik_problem`): reach the parameter ``"target"``
    (m, world frame) with ``end_effector_ball``, ``setup("auto")``."""
    problem, _ = scene.ik_problem(robot, obstacles)
    return optas.CasADiSolver(problem).setup("auto")


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Solve the IK for reachable targets; return how many were solved, the solve times and the
    smallest clearance PyBullet measures on the answers (m)."""
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    name = robot.get_name()
    geometry = robot_geometry(robot)
    obstacles = scene.obstacles()
    solver = build(robot, obstacles)
    n = 8 if quick else 100
    targets, _ = scene.reachable_targets(robot, geometry, n, seed=2026)
    progress = C.Progress(NAME, n, every=10)
    answers, times, solved = [], [], []
    for k, target in enumerate(targets):
        t0 = time.perf_counter()
        solver.reset_initial_seed({f"{name}/q": scene.HOME})
        solver.reset_parameters({"target": target})
        q = np.asarray(solver.solve()[f"{name}/q"]).ravel()
        times.append(time.perf_counter() - t0)
        answers.append(q)
        solved.append(solver.did_solve())
        progress(k + 1)
    times_ms = 1e3 * np.array(times)

    sim = C.Sim(optas.robots.path("kuka_lwr"), robot.actuated_joint_names, gui=gui)
    bodies = [sim.add_obstacle(o) for o in obstacles]
    clear, reach = [], []
    for q, target in zip(answers, targets):
        sim.reset(q)
        clear.append(sim.clearance(geometry.links, bodies, geometry.self_pairs()))
        reach.append(float(np.linalg.norm(sim.link_position("end_effector_ball") - target)))
    sim.close()
    clear_a, ok_a = np.array(clear), np.array(solved)

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    axes[0].hist(times_ms, bins=30, color="tab:blue")
    axes[0].axvline(float(np.median(times_ms)), color="k", ls="--", label=f"median {np.median(times_ms):.2f} ms")
    axes[0].set(xlabel="solve time per target [ms]", ylabel="targets", title=f"{ok_a.sum()}/{n} solved, one core")
    axes[0].legend()
    axes[1].plot(1e2 * clear_a, "o", ms=3, label="answer (PyBullet, URDF shapes)")
    axes[1].axhline(1e2 * scene.MARGIN, color="r", ls=":", label="margin")
    axes[1].set(xlabel="target", ylabel="smallest clearance [cm]", title="every link, obstacle and pair")
    axes[1].legend(fontsize=8)
    files = [C.save(fig, outdir / "collision_ik.png", gui)]
    tour = np.column_stack([a for a, ok in zip(answers, solved) if ok][:12])
    return {"solved": int(ok_a.sum()), "targets": n, "median_ms": float(np.median(times_ms)),
            "p90_ms": float(np.percentile(times_ms, 90)), "picked": str(solver.picked),
            "min_clearance_m": float(clear_a[ok_a].min()) if ok_a.any() else float("nan"),
            "max_reach_error_m": float(np.max(np.array(reach)[ok_a])) if ok_a.any() else float("nan"),
            "files": files,
            "view": dict(C.plan_view(robot, tour, np.arange(tour.shape[1]) * 1.0, obstacles=obstacles),
                         geometry=geometry)}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
