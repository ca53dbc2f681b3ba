#!/usr/bin/env python3
"""Collision-free plans on the paper's LWR scene: T = 40 joint trajectories between clear start/goal
pairs whose straight joint line collides.

    python benchmarks/cases/collision_plan.py [--plans 20] [--quick] [--json out.json]

Each plan: the start fixed (the measurement), the goal fixed at the last state, q_{k+1} = q_k + 0.1 s·q̇_k,
the joint limits, every link at least 1 cm from every obstacle and from the arm's own checked links at
every state, the cost Σ‖q̇‖², seeded with the straight line; ``setup("auto")``. Timed: the seed and
parameters set, the solve, the plan read out. A plan passes when the solver says solved and coal's exact
distances of the URDF geometry hold the margin (minus 1e-5 m) at every state and are positive at four
states between each two (joint-space interpolation).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent / "tests"))  # the coal judge (a test helper, shared)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=20)
    ap.add_argument("--quick", action="store_true", help="3 plans")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    n = 3 if args.quick else args.plans

    import coal

    import optas
    from coal_reference import CoalScene, transform
    from optas.collision import Box, Sphere, robot_geometry
    from optas.examples import collision_plan as example, collision_scene as scene

    path = optas.robots.path("kuka_lwr")
    robot = optas.RobotModel(urdf_filename=path, time_derivs=[0, 1])
    name = robot.get_name()
    geometry = robot_geometry(robot)
    obstacles = scene.obstacles()
    t0 = time.perf_counter()
    solver = example.build(robot, obstacles)
    build_setup_s = time.perf_counter() - t0
    pairs = example.colliding_pairs(robot, geometry, n, seed=4)
    judge = CoalScene(path, robot.actuated_joint_names)
    shapes = []
    for o in obstacles:
        if isinstance(o, Box):
            shapes.append((coal.Box(*(2 * o.numbers("half_extents"))), transform(o.numbers("position"),
                                                                                  o.numbers("rotation"))))
        elif isinstance(o, Sphere):
            shapes.append((coal.Sphere(float(o.numbers("radius"))), transform(o.numbers("position"))))
    checked = geometry.self_pairs()

    def exact(q):
        judge.pose(q)
        return min(min(judge.link_distance(link, s, T) for link in geometry.links for s, T in shapes),
                   min(judge.pair_distance(a, b) for a, b in checked))

    T = example.T
    rows = []
    for k, (a, b) in enumerate(pairs):
        t = time.perf_counter()
        solver.reset_initial_seed({f"{name}/q": np.linspace(a, b, T).T})
        solver.reset_parameters({"start": a, "goal": b})
        Q = np.asarray(solver.solve()[f"{name}/q"])
        dt = time.perf_counter() - t
        states = min(exact(Q[:, i]) for i in range(T))
        between = min(exact((1 - s) * Q[:, i] + s * Q[:, i + 1]) for i in range(T - 1) for s in (0.2, 0.4, 0.6, 0.8))
        ok = solver.did_solve() and states >= scene.MARGIN - 1e-5 and between > 0.0
        rows.append({"seconds": dt, "solved": solver.did_solve(), "states_m": states, "between_m": between,
                     "ok": bool(ok), "iterations": solver.number_of_iterations()})
        print(f"  plan {k + 1}/{n}: {dt * 1e3:.0f} ms, {'clear' if ok else 'NOT clear'} "
              f"(states {states * 1e3:.1f} mm, between {between * 1e3:.1f} mm)", file=sys.stderr, flush=True)
    times = np.array([r["seconds"] for r in rows]) * 1e3
    passed = sum(r["ok"] for r in rows)
    print(f"collision plans, LWR scene, T = {T}, {n} plans, one core: {passed}/{n} clear (coal), median "
          f"{np.median(times):.0f} ms a plan (p90 {np.percentile(times, 90):.0f} ms); build + setup "
          f"{build_setup_s:.1f} s; {solver.picked}")
    if args.json:
        Path(args.json).write_text(json.dumps({"case": "collision_plan", "status": "ok", "passed": passed, "n": n,
                                               "median_ms": float(np.median(times)),
                                               "build_setup_s": build_setup_s, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
