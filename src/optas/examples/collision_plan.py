"""Collision-free plans for the paper's KUKA LWR among a table, a post and two spheres.

Each plan is a joint trajectory of T = 40 states from a clear start to a clear goal whose straight
joint line passes through an obstacle. Every state keeps every link (the URDF's collision geometry,
fitted with balls by :mod:`optas.collision`) at least 1 cm from every obstacle and from the arm's own
links; the cost is the sum of squared joint velocities; the seed is the straight line.
``setup("auto")`` picks IPOPT for a plan with collision rows. PyBullet, with the URDF's own shapes,
checks every state and four states between each two (joint-space interpolation).

    python -m optas.examples.collision_plan [--quick] [--out DIR] [--render] [--view]
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, List, Optional, Sequence, Tuple

import numpy as np

import optas
from optas.collision import robot_geometry
from optas.examples import _common as C, collision_scene as scene

if TYPE_CHECKING:
    from optas.collision import RobotGeometry

NAME = "collision_plan"
T = 40
DT = 0.1  # s per step


def build(robot: optas.RobotModel, obstacles: list) -> optas.CasADiSolver:
    """The plan from the parameter ``"start"`` to ``"goal"`` (joint vectors, rad)."""
    name = robot.get_name()
    builder = optas.OptimizationBuilder(T=T, robots=[robot])
    start, goal = builder.add_parameter("start", robot.ndof), builder.add_parameter("goal", robot.ndof)
    builder.initial_configuration(name, start)
    builder.fix_configuration(name, goal, t=T - 1)
    builder.integrate_model_states(name, time_deriv=1, dt=DT)
    builder.enforce_model_limits(name)
    builder.add_cost_term("smooth", optas.sumsqr(builder.get_model_states(name, time_deriv=1)))
    builder.add_collision_avoidance(name, obstacles, margin=scene.MARGIN)
    return optas.CasADiSolver(builder.build()).setup("auto")


def colliding_pairs(robot: optas.RobotModel, geometry: "RobotGeometry", n: int,
                    seed: int = 0) -> List[Tuple[np.ndarray, np.ndarray]]:
    """``n`` (start, goal) joint vectors, each clear of the scene by 2 cm, whose straight line is not."""
    rng = np.random.default_rng(seed)
    lo = 0.8 * np.asarray(robot.lower_actuated_joint_limits.full()).ravel()
    hi = 0.8 * np.asarray(robot.upper_actuated_joint_limits.full()).ravel()
    dist = geometry.distance_function(scene.obstacles())
    self_dist = geometry.self_distance_function()

    def clear(q: np.ndarray) -> bool:
        return bool(np.asarray(dist(q)).min() > 0.02 and np.asarray(self_dist(q)).min() > 0.02)

    pairs: List[Tuple[np.ndarray, np.ndarray]] = []
    while len(pairs) < n:
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        if clear(a) and clear(b) and min(np.asarray(dist(q)).min() for q in np.linspace(a, b, 12)) < 0:
            pairs.append((a, b))
    return pairs


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Plan between start/goal pairs; return how many plans are clear (PyBullet), the plan times and
    the smallest clearance at the states and between them (m)."""
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"), time_derivs=[0, 1])
    name = robot.get_name()
    geometry = robot_geometry(robot)
    obstacles = scene.obstacles()
    solver = build(robot, obstacles)
    n = 2 if quick else 20
    pairs = colliding_pairs(robot, geometry, n, seed=4)
    sim = C.Sim(optas.robots.path("kuka_lwr"), robot.actuated_joint_names, gui=gui)
    bodies = [sim.add_obstacle(o) for o in obstacles]
    checked = geometry.self_pairs()

    def clearance(q: np.ndarray) -> float:
        sim.reset(q)
        return sim.clearance(geometry.links, bodies, checked)

    plans, times, solved, at_states, between = [], [], [], [], []
    progress = C.Progress(NAME, n, every=1)
    for k, (a, b) in enumerate(pairs):
        t0 = time.perf_counter()
        solver.reset_initial_seed({f"{name}/q": np.linspace(a, b, T).T})
        solver.reset_parameters({"start": a, "goal": b})
        Q = np.asarray(solver.solve()[f"{name}/q"])
        times.append(time.perf_counter() - t0)
        plans.append(Q)
        solved.append(solver.did_solve())
        at_states.append(min(clearance(Q[:, t]) for t in range(T)))
        between.append(min(clearance((1 - s) * Q[:, t] + s * Q[:, t + 1]) for t in range(T - 1)
                           for s in (0.2, 0.4, 0.6, 0.8)))
        progress(k + 1)
    sim.close()
    ok = np.array(solved) & (np.array(at_states) >= scene.MARGIN - 1e-5) & (np.array(between) >= 0.0)

    outdir = C.output_dir(NAME, out)
    best = int(np.flatnonzero(ok)[0]) if ok.any() else 0
    from optas.visualize import clearance_plot

    files = [clearance_plot(geometry, plans[best], np.arange(T) * DT, obstacles, margin=scene.MARGIN,
                            png=str(outdir / "clearance.png"),
                            title=f"plan {best}: clearance over time (fitted balls)")]
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(1e2 * np.array(at_states), "o", label="at the states")
    ax.plot(1e2 * np.array(between), "x", label="between the states")
    ax.axhline(1e2 * scene.MARGIN, color="r", ls=":", label="margin")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set(xlabel="plan", ylabel="smallest clearance [cm]", title=f"{ok.sum()}/{n} plans clear (PyBullet)")
    ax.legend(fontsize=8)
    files.append(C.save(fig, outdir / "plans.png", gui))
    return {"clear_plans": int(ok.sum()), "plans": n, "solved": int(np.sum(solved)),
            "median_s": float(np.median(times)), "picked": str(solver.picked),
            "min_clearance_states_m": float(np.min(at_states)), "min_clearance_between_m": float(np.min(between)),
            "files": files,
            "view": dict(C.plan_view(robot, plans[best], np.arange(T) * DT, obstacles=obstacles), geometry=geometry)}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
