#!/usr/bin/env python3
"""Collision-free IK on the paper's LWR among a table, a post and two spheres: optas beside Drake.

    python benchmarks/cases/collision_ik.py [--targets 200] [--quick] [--ours auto,ipopt] [--json out.json]

The same problem for every implementation, one core, in one process, target by target in turn
(interleaved, so drift of the machine hits all alike):
  reach   the end-effector ball's centre equals the target (an equality),
  cost    1e-3 ‖q − home‖²,
  limits  the joint limits,
  margin  every link ≥ 1 cm from every obstacle and from every checked link of its own (adjacent
          links, links joined rigidly and links 5 and 7, which always overlap, are not checked),
  seed    home, each time.
optas states the links as its fitted balls (optas.collision); Drake as the URDF's own primitives
(spheres and cylinders) with AddMinimumDistanceLowerBoundConstraint, solved with SNOPT (bundled
in Drake's wheel) and with IPOPT. The timed cycle is what a user waits for: the target set, the solve,
the joint vector read out (Drake: the position constraint's bounds updated, Solve, GetSolution; the
program is built once, as optas's solver is set up once).

One success criterion for all, checked with coal's exact distances of the URDF geometry: the reach
within 1e-5 m, every joint within its limits (1e-6 rad), every obstacle and every checked pair of
links at least the margin minus 1e-5 m apart.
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
LIMIT_TOL = 1e-6  # rad


def optas_solver(robot, obstacles, how: str):
    import optas
    from optas.examples import collision_scene as scene

    name = robot.get_name()
    opt, _ = scene.ik_problem(robot, obstacles)
    configs = {
        "auto": lambda: optas.CasADiSolver(opt).setup("auto"),
        "ipopt": lambda: optas.CasADiSolver(opt).setup("ipopt", fast=True),
        "sqp+ipopt": lambda: optas.CasADiSolver(opt).setup(
            "sqpmethod", {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect"}, fast=True, compile=True,
            rescue="ipopt"),
    }
    solver = configs[how]()
    label = f"{name}/q"

    def solve(target):
        solver.reset_initial_seed({label: scene.HOME})
        solver.reset_parameters({"target": target})
        return np.asarray(solver.solve()[label]).ravel()
    return solve


def drake_solver(urdf_path: str, obstacles, solver_name: str, always_pairs):
    try:
        import pydrake  # noqa: F401
    except ImportError:
        raise SystemExit("the collision IK's peer is Drake: pip install drake (or pip install -e '.[bench]', "
                         "which make bench does)") from None
    from pydrake.geometry import Box as DBox, CollisionFilterDeclaration, GeometrySet, Sphere as DSphere
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
    from pydrake.solvers import IpoptSolver, SnoptSolver
    from pydrake.systems.framework import DiagramBuilder

    from optas.collision import Box, Sphere
    from optas.examples import collision_scene as scene

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    text = Path(urdf_path).read_text()
    Parser(plant).AddModelsFromString(text, "urdf")
    base = plant.GetBodyByName("lwr_arm_0_link")
    plant.WeldFrames(plant.world_frame(), base.body_frame())
    friction = CoulombFriction(0.9, 0.5)
    for o in obstacles:
        if isinstance(o, Box):
            shape = DBox(*(2 * o.numbers("half_extents")))
            X = RigidTransform(RotationMatrix(o.numbers("rotation")), o.numbers("position"))
        elif isinstance(o, Sphere):
            shape, X = DSphere(float(o.numbers("radius"))), RigidTransform(o.numbers("position"))
        else:
            raise TypeError(o)
        plant.RegisterCollisionGeometry(plant.world_body(), X, shape, o.name, friction)
    plant.Finalize()
    manager = scene_graph.collision_filter_manager()
    for a, b in always_pairs:  # the pairs optas does not check either (Drake filters adjacent bodies itself)
        manager.Apply(CollisionFilterDeclaration().ExcludeBetween(
            GeometrySet(plant.GetCollisionGeometriesForBody(plant.GetBodyByName(a))),
            GeometrySet(plant.GetCollisionGeometriesForBody(plant.GetBodyByName(b)))))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    ik = InverseKinematics(plant, plant_context)
    zero = np.zeros(3)
    reach = ik.AddPositionConstraint(plant.GetFrameByName("end_effector_ball"), zero, plant.world_frame(), zero, zero)
    ik.AddMinimumDistanceLowerBoundConstraint(scene.MARGIN, 2 * scene.MARGIN + 0.04)
    prog = ik.get_mutable_prog()
    qv = ik.q()
    prog.AddQuadraticErrorCost(1e-3 * np.eye(len(scene.HOME)), scene.HOME, qv)  # (q − home)ᵀ Q (q − home)
    solver = SnoptSolver() if solver_name == "snopt" else IpoptSolver()
    # joint order: Drake's q is the plant's positions; the LWR's seven revolute joints in tree order
    names = [plant.get_joint(j).name() for j in plant.GetJointIndices() if plant.get_joint(j).num_positions() == 1]

    def solve(target):
        reach.evaluator().UpdateLowerBound(target)
        reach.evaluator().UpdateUpperBound(target)
        result = solver.Solve(prog, scene.HOME, None)
        return result.GetSolution(qv)
    return solve, names


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=200)
    ap.add_argument("--quick", action="store_true", help="20 targets")
    ap.add_argument("--ours", default="auto", help="comma-separated: auto, ipopt, sqp+ipopt")
    ap.add_argument("--peers", default="drake-snopt,drake-ipopt")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    n = 20 if args.quick else args.targets

    import coal

    import optas
    from coal_reference import CoalScene, transform
    from optas.collision import Box, Sphere, robot_geometry
    from optas.examples import collision_scene as scene

    path = optas.robots.path("kuka_lwr")
    robot = optas.RobotModel(urdf_filename=path)
    geometry = robot_geometry(robot)
    obstacles = scene.obstacles()
    targets, _ = scene.reachable_targets(robot, geometry, n, seed=2026)
    always = [p for p, why in geometry.disabled_pairs.items() if why in ("always", "srdf", "user")]
    checked = geometry.self_pairs()

    impls = {}
    setup_s = {}
    for how in [h for h in args.ours.split(",") if h]:
        t0 = time.perf_counter()
        impls[f"optas {how}"] = optas_solver(robot, obstacles, how)
        setup_s[f"optas {how}"] = time.perf_counter() - t0
    for peer in [p for p in args.peers.split(",") if p]:
        t0 = time.perf_counter()
        fn, names = drake_solver(path, obstacles, peer.split("-")[1], always)
        if names != robot.actuated_joint_names:
            raise RuntimeError(f"Drake's joint order {names} differs from optas's {robot.actuated_joint_names}")
        impls[peer] = fn
        setup_s[peer] = time.perf_counter() - t0

    judge = CoalScene(path, robot.actuated_joint_names)
    fk = robot.get_global_link_position_function("end_effector_ball")
    lo = np.asarray(robot.lower_actuated_joint_limits.full()).ravel()
    hi = np.asarray(robot.upper_actuated_joint_limits.full()).ravel()
    shapes = []
    for o in obstacles:
        if isinstance(o, Box):
            shapes.append(((coal.Box(*(2 * o.numbers("half_extents")))),
                           transform(o.numbers("position"), o.numbers("rotation"))))
        elif isinstance(o, Sphere):
            shapes.append((coal.Sphere(float(o.numbers("radius"))), transform(o.numbers("position"))))

    def verdict(q, target):
        reach = float(np.linalg.norm(np.asarray(fk(q)).ravel() - target))
        limits = float(max(np.max(lo - q), np.max(q - hi), 0.0))
        judge.pose(q)
        d_obs = min(judge.link_distance(link, s, T) for link in geometry.links for s, T in shapes)
        d_self = min(judge.pair_distance(a, b) for a, b in checked)
        ok = reach <= REACH_TOL and limits <= LIMIT_TOL and min(d_obs, d_self) >= scene.MARGIN - CLEAR_TOL
        return ok, reach, min(d_obs, d_self)

    rows = {k: {"times": [], "ok": [], "reach": [], "clearance": []} for k in impls}
    for i, target in enumerate(targets):
        for k, fn in impls.items():
            t = time.perf_counter()
            q = np.asarray(fn(target), dtype=float)
            rows[k]["times"].append(time.perf_counter() - t)
            ok, reach, clear = verdict(q, target)
            rows[k]["ok"].append(bool(ok))
            rows[k]["reach"].append(reach)
            rows[k]["clearance"].append(clear)
        if (i + 1) % 20 == 0:
            print(f"  {i + 1}/{n} targets", file=sys.stderr, flush=True)
    ref = next((k for k in impls if k == "drake-snopt"), None)
    print(f"collision IK, LWR scene, {n} targets, one core, seeded at home each time")
    print(f"{'implementation':<18} {'solved':>8} {'median ms':>10} {'p90 ms':>8} {'setup s':>8} {'ratio':>7}")
    summary = {}
    for k, r in rows.items():
        t = np.array(r["times"]) * 1e3
        med = float(np.median(t))
        ratio = med / float(np.median(np.array(rows[ref]["times"]) * 1e3)) if ref else float("nan")
        summary[k] = {"solved": int(sum(r["ok"])), "n": n, "median_ms": med, "p90_ms": float(np.percentile(t, 90)),
                      "setup_s": setup_s[k], "ratio_to_drake_snopt": ratio}
        print(f"{k:<18} {sum(r['ok']):>4}/{n:<3} {med:>10.3f} {np.percentile(t, 90):>8.2f} {setup_s[k]:>8.2f} "
              f"{ratio:>7.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"case": "collision_ik", "status": "ok", "summary": summary,
                                               "raw": rows, "env": {"pid": os.getpid()}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
