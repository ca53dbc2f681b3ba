#!/usr/bin/env python3
"""Collision-free IK among a point cloud of 10,000 points (a depth sensor's scan) on the paper's LWR.

    python benchmarks/cases/collision_cloud.py [--targets 100] [--points 10000] [--quick] [--json out.json]

The cloud: points on a wall in front of the arm and on a box on the floor beside it, with 2 mm noise,
given to ``reset_parameters`` as an (N, 3) array each solve (as a sensor's scan would come). The
problem: the end-effector ball's centre at the target (an equality), cost 1e-3 ‖q − home‖², the joint
limits, every link 1 cm from every point and from its own checked links; seeded at home each time;
``setup("auto")``. Timed: the cloud, the target and the seed set, the solve, the joint vector read out.

Judged by coal's exact distances of the URDF geometry: the reach within 1e-5 m, every joint within
its limits, and every point at least the margin minus 1e-5 m from every link (the points near each
link found with a k-d tree, then coal's distance to each; the self pairs likewise).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent / "tests"))  # the coal judge (a test helper, shared)

REACH_TOL = 1e-5  # m
CLEAR_TOL = 1e-5  # m
MARGIN = 0.01  # m


def scan(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) points (m, world frame): two thirds on a wall at x = 0.75 m, the rest on a box's top and
    sides beside the arm, 2 mm noise."""
    rng = np.random.default_rng(seed)
    k = 2 * n // 3
    wall = np.c_[np.full(k, 0.75), rng.uniform(-0.6, 0.6, k), rng.uniform(0.0, 1.2, k)]
    m = n - k
    top = np.c_[rng.uniform(-0.1, 0.3, m // 2), rng.uniform(-0.75, -0.45, m // 2), np.full(m // 2, 0.35)]
    side = np.c_[rng.uniform(-0.1, 0.3, m - m // 2), np.full(m - m // 2, -0.45), rng.uniform(0.0, 0.35, m - m // 2)]
    return np.vstack([wall, top, side]) + rng.normal(0.0, 0.002, (n, 3))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=100)
    ap.add_argument("--points", type=int, default=10_000)
    ap.add_argument("--quick", action="store_true", help="10 targets")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    n = 10 if args.quick else args.targets

    import coal
    from scipy.spatial import cKDTree

    import optas
    from coal_reference import CoalScene, transform
    from optas.collision import Points, robot_geometry
    from optas.examples import collision_scene as scene

    path = optas.robots.path("kuka_lwr")
    robot = optas.RobotModel(urdf_filename=path)
    name = robot.get_name()
    geometry = robot_geometry(robot)
    cloud = scan(args.points)
    obstacle = Points("scan", cloud, radius=0.0)

    t0 = time.perf_counter()
    problem, _ = scene.ik_problem(robot, [obstacle], margin=MARGIN)
    solver = optas.CasADiSolver(problem).setup("auto")
    setup_s = time.perf_counter() - t0

    # targets: random joint vectors clear of the cloud and of the arm itself by 2 cm (fitted balls)
    dist = geometry.distance_function([Points("scan", cloud, radius=0.0)])
    self_dist = geometry.self_distance_function()
    fk = robot.get_global_link_position_function("end_effector_ball")
    lo = np.asarray(robot.lower_actuated_joint_limits.full()).ravel()
    hi = np.asarray(robot.upper_actuated_joint_limits.full()).ravel()
    rng = np.random.default_rng(2026)
    targets = []
    while len(targets) < n:
        qr = rng.uniform(lo, hi)
        if np.asarray(dist(qr)).min() > 0.02 and np.asarray(self_dist(qr)).min() > 0.02:
            targets.append(np.asarray(fk(qr)).ravel())

    judge = CoalScene(path, robot.actuated_joint_names)
    tree = cKDTree(cloud)
    point = coal.Sphere(1e-9)
    checked = geometry.self_pairs()

    def cloud_distance(qv: np.ndarray) -> float:
        judge.pose(qv)
        best = np.inf
        for ids in judge.by_link.values():
            for i in ids:
                g = judge.cmodel.geometryObjects[i].geometry
                g.computeLocalAABB()
                M = judge.cdata.oMg[i]
                centre = M.rotation @ np.asarray(g.aabb_center) + M.translation
                near = tree.query_ball_point(centre, float(g.aabb_radius) + MARGIN + 0.05)
                placement = judge._placement(i)
                for j in near:
                    res = coal.DistanceResult()
                    d = coal.distance(g, placement, point, transform(cloud[j]), coal.DistanceRequest(), res)
                    best = min(best, d)
        return float(best)

    times, ok, clearance = [], [], []
    label = f"{name}/q"
    for k, tgt in enumerate(targets):
        t = time.perf_counter()
        solver.reset_initial_seed({label: scene.HOME})
        solver.reset_parameters({"target": tgt, "scan": cloud})
        qv = np.asarray(solver.solve()[label]).ravel()
        times.append(time.perf_counter() - t)
        reach = float(np.linalg.norm(np.asarray(fk(qv)).ravel() - tgt))
        limits = float(max(np.max(lo - qv), np.max(qv - hi), 0.0))
        d = min(cloud_distance(qv), min(judge.pair_distance(a, c) for a, c in checked))
        clearance.append(d)
        ok.append(bool(solver.did_solve() and reach <= REACH_TOL and limits <= 1e-6 and d >= MARGIN - CLEAR_TOL))
        if (k + 1) % 10 == 0:
            print(f"  {k + 1}/{n} targets", file=sys.stderr, flush=True)
    t_ms = np.array(times) * 1e3
    summary = {"points": args.points, "targets": n, "solved": int(sum(ok)), "median_ms": float(np.median(t_ms)),
               "p90_ms": float(np.percentile(t_ms, 90)), "setup_s": setup_s, "min_clearance_m": float(min(clearance)),
               "picked": str(solver.picked)}
    print(f"collision IK among {args.points} points, LWR, {n} targets, one core, seeded at home each time:")
    print(f"  {sum(ok)}/{n} exact-clear (coal), median {summary['median_ms']:.2f} ms (p90 {summary['p90_ms']:.2f}), "
          f"setup {setup_s:.1f} s; {solver.picked}")
    if args.json:
        Path(args.json).write_text(json.dumps({"case": "collision_cloud", "status": "ok", "summary": summary,
                                               "raw": {"times": times, "ok": ok, "clearance": clearance},
                                               "env": {"pid": os.getpid()}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
