"""A pose-IK data set on every core: many targets, multi-start, throughput per engine beside TracIK.

The KUKA LWR's end effector to N random reachable poses (forward kinematics
of random joint positions within the limits): cost ``100‖p − p*‖² +
10‖R − R*‖²_F``, joint limits, sqpmethod over qrqp with eigen-reflect
convexification, its whole loop compiled (:mod:`optas.solvers.whole_loop`).
Each entry starts from the sampled configuration whose pose is nearest its
target (:func:`nearest_seeds`; ``--seeding middle``: the middle of the joint
ranges), and optas's throughput includes finding those seeds. A cost-only IK
can stop at a local minimum on a joint limit, so an entry counts as solved
only when its pose is reached (position within 1e-5 m, rotation within 1e-4,
the accuracy TracIK is asked for); such entries are restarted from fresh
random seeds (``multistart``). TracIK (``pip install pytracik``) solves the
same targets from the same seeds, called directly (quaternions computed before
the clock starts; its seeds come free).

    python -m optas.examples.ik_dataset [--quick] [--targets N] [--engines serial,threads,processes]
                                        [--seeding nearest|middle] [--multistart K] [--out DIR]
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

import optas
from optas.codegen import compile_function
from optas.examples import _common as C
from optas.solvers._numeric import BufferedFunction

NAME = "ik_dataset"
#: reached: position error (m) and rotation error (‖R − R*‖_F) within these
POS_TOL, ROT_TOL = 1e-5, 1e-4
SQP_OPTIONS = {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect", "max_iter": 50}
#: how entries are seeded (run's ``seeding``)
SEEDINGS = {"nearest": "the nearest of 20000 sampled poses", "middle": "the middle of the joint ranges"}


def pose_ik_problem(urdf: str, ee: str) -> Tuple[optas.RobotModel, "optas.optimization.Optimization"]:
    """The pose IK: parameters ``p_target`` (3, m, world frame) and ``R_target`` (3×3)."""
    robot = optas.RobotModel(urdf_filename=urdf)
    name = robot.get_name()
    b = optas.OptimizationBuilder(1, robots=robot)
    q = b.get_model_state(name, 0)
    pt, Rt = b.add_parameter("p_target", 3), b.add_parameter("R_target", 3, 3)
    T = robot.get_global_link_transform(ee, q)
    b.add_cost_term("pos", 100 * optas.sumsqr(T[:3, 3] - pt))
    b.add_cost_term("rot", 10 * optas.sumsqr(T[:3, :3] - Rt))
    b.enforce_model_limits(name)
    return robot, b.build()


def _transforms(robot: optas.RobotModel, ee: str, Q: np.ndarray) -> np.ndarray:
    """World transforms of ``ee`` (n×4×4) at the rows of ``Q`` (n×ndof, rad), in one mapped call."""
    cached = _FK.get((id(robot), ee))
    if cached is None:  # the entry keeps the robot alive, so its id names no other robot while cached
        cached = _FK[(id(robot), ee)] = (robot, compile_function(robot.get_global_link_transform_function(ee)), {})
    _, single, mapped = cached
    fk = mapped.get(Q.shape[0])
    if fk is None:  # CasADi's map over the compiled single-configuration function: one native call for all rows
        fk = mapped[Q.shape[0]] = BufferedFunction(single.map(Q.shape[0]))  # DM in and out: 5× the FK's cost
    fk.inputs[0][:] = Q.ravel()  # the n×ndof rows are the 7×n input's columns, column-major
    fk.run()
    # the map puts the n 4×4 blocks side by side (4 × 4n), column-major: block i, column c, row r
    T: np.ndarray = fk.outputs[0].reshape(Q.shape[0], 4, 4).transpose(0, 2, 1).copy()
    return T


#: (robot, ee) → (the robot, its compiled single-configuration FK, that FK mapped over n rows by n)
_FK: Dict[Tuple[int, str], Tuple[optas.RobotModel, Any, Dict[int, BufferedFunction]]] = {}


def random_targets(robot: optas.RobotModel, ee: str, n: int, seed: int = 0) -> Dict[str, np.ndarray]:
    """``{"p_target": n×3, "R_target": n×3×3}``: poses of ``ee`` at random joint positions within the limits."""
    rng = np.random.default_rng(seed)
    lo, up = joint_limits(robot)
    T = _transforms(robot, ee, rng.uniform(lo, up, (n, robot.ndof)))
    return {"p_target": T[:, :3, 3].copy(), "R_target": T[:, :3, :3].copy()}


def joint_limits(robot: optas.RobotModel) -> Tuple[np.ndarray, np.ndarray]:
    """Lower and upper actuated joint limits (rad, m), as flat arrays."""
    lo, up = (np.asarray(v, dtype=float).ravel() for v in (robot.lower_actuated_joint_limits,
                                                           robot.upper_actuated_joint_limits))
    return lo, up


def nearest_seeds(robot: optas.RobotModel, ee: str, targets: Dict[str, np.ndarray], samples: int = 20_000,
                  seed: int = 123) -> np.ndarray:
    """Seeds (n×ndof) for ``targets``: of ``samples`` random joint positions within the limits, the one
    whose end-effector pose is nearest each target (a k-d tree on position [m] and 0.3 × rotation matrix;
    approximately nearest, within twice the distance).

    Measured on the KUKA LWR: from these seeds sqpmethod reaches 92 % of the poses in its first try
    (76 % from the middle of the joint ranges) in about half the iterations.
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    lo, up = joint_limits(robot)
    Q = rng.uniform(lo, up, (samples, robot.ndof))
    T = _transforms(robot, ee, Q)

    def features(p: np.ndarray, R: np.ndarray) -> np.ndarray:
        return np.hstack([p, 0.3 * R.reshape(len(p), 9)])

    # eps=1: an approximate nearest pose (within twice the nearest distance), 4× faster in 12-D and as good
    # a seed (mean distance 0.200 against 0.199)
    _, nearest = cKDTree(features(T[:, :3, 3], T[:, :3, :3])).query(
        features(targets["p_target"], targets["R_target"]), eps=1.0, workers=-1)
    seeds: np.ndarray = Q[nearest]
    return seeds


_ROBOTS: Dict[str, optas.RobotModel] = {}  # the robot of each URDF, in the processes that test poses


def pose_reached(x: np.ndarray, p: np.ndarray, urdf: str, ee: str) -> np.ndarray:
    """For stacked answers ``x`` (n×7, the joint positions) and parameters ``p`` (n×12,
    ``p_target`` then ``R_target`` column-major): True where the pose is reached."""
    robot = _ROBOTS.get(urdf)
    if robot is None:
        robot = _ROBOTS[urdf] = optas.RobotModel(urdf_filename=urdf)
    T = _transforms(robot, ee, x)
    R_target = p[:, 3:12].reshape(-1, 3, 3).transpose(0, 2, 1)  # column-major 3×3 blocks
    pos = np.linalg.norm(T[:, :3, 3] - p[:, :3], axis=1)
    rot = np.linalg.norm(T[:, :3, :3] - R_target, axis=(1, 2))
    reached: np.ndarray = (pos <= POS_TOL) & (rot <= ROT_TOL)
    return reached


def make_solver(opt) -> optas.CasADiSolver:
    """sqpmethod over qrqp (eigen-reflect), the control-loop fast path with compiled derivatives."""
    return optas.CasADiSolver(opt).setup("sqpmethod", SQP_OPTIONS, fast=True, compile=True)


def tracik_on(urdf: str, base: str, ee: str, targets: Dict[str, np.ndarray], seed_q: np.ndarray,
              limits: Tuple[np.ndarray, np.ndarray]) -> Optional[Dict[str, Any]]:
    """TracIK on the same targets from ``seed_q`` (one seed, or one row per target; ``None`` without
    pytracik): time and joints per target."""
    try:
        import trac_ik
        from trac_ik.trac_ik import pytracik, quaternion_from_matrix
    except ImportError:
        print("note: pytracik is not installed (pip install pytracik); TracIK skipped", file=sys.stderr)
        return None
    ik = trac_ik.TracIK(base_link_name=base, tip_link_name=ee, urdf_path=urdf)
    ik.joint_limits = limits
    handle = ik._ik_solver
    quats = [quaternion_from_matrix(R) for R in targets["R_target"]]  # before the clock: w, x, y, z
    n = len(quats)
    seeds = np.ascontiguousarray(np.broadcast_to(seed_q, (n, np.shape(seed_q)[-1])))
    q = np.empty(seeds.shape)
    ok = np.zeros(n, dtype=bool)
    start = time.perf_counter()
    for i, ((w, qx, qy, qz), p, s) in enumerate(zip(quats, targets["p_target"], seeds)):
        r = pytracik.ik(handle, s, p[0], p[1], p[2], qx, qy, qz, w)
        ok[i] = r[0] >= 0
        q[i] = r[1:] if ok[i] else s
    return {"wall_s": time.perf_counter() - start, "q": q, "found": ok}


def errors(robot: optas.RobotModel, ee: str, Q: np.ndarray,
           targets: Dict[str, np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
    """Position (m) and rotation (‖R − R*‖_F) errors of joint positions ``Q`` (n×7)."""
    T = _transforms(robot, ee, Q)
    pos = np.linalg.norm(T[:, :3, 3] - targets["p_target"], axis=1)
    rot = np.linalg.norm(T[:, :3, :3] - targets["R_target"], axis=(1, 2))
    return pos, rot


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False, targets: Optional[int] = None,
        engines: Sequence[str] = ("serial", "threads", "processes"), multistart: int = 6,
        seeding: str = "nearest") -> dict:
    """Build the data set with each engine; print the table; plot success and errors; return the metrics.

    ``seeding``: ``"nearest"`` (:func:`nearest_seeds`) or ``"middle"`` (the middle of the joint ranges);
    TracIK starts from the same seeds.
    """
    if seeding not in SEEDINGS:
        raise ValueError(f"seeding must be one of {', '.join(SEEDINGS)}, got {seeding!r}")
    urdf, ee = C.kuka_lwr()
    n = targets or (400 if quick else 10_000)
    robot, opt = pose_ik_problem(urdf, ee)
    solver = make_solver(opt)
    name = robot.get_name()
    data = random_targets(robot, ee, n, seed=1)
    lo, up = joint_limits(robot)
    start = time.perf_counter()
    seed_q = nearest_seeds(robot, ee, data) if seeding == "nearest" else np.tile(0.5 * (lo + up), (n, 1))
    seeding_s = time.perf_counter() - start
    seeds = {f"{name}/q": seed_q}
    # by its importable name: run as ``python -m``, this module is __main__, whose functions workers get
    # by value, with the robots they cached
    from optas.examples.ik_dataset import pose_reached as importable

    accept = functools.partial(importable, urdf=urdf, ee=ee)
    rows: List[Tuple[str, float, float, int]] = []
    results = {}
    for engine in engines:
        r = solver.solve_batch(data, seeds, engine=engine, multistart=multistart, accept=accept, progress=not quick)
        results[engine] = r
        rate = n / (r.stats["wall_time"] + seeding_s)  # the seeds are part of the work
        rows.append((f"optas {engine} ({r.stats['workers']} workers)", rate,
                     100 * r.solved_fraction, r.stats["restarts"]))
    ref = tracik_on(urdf, robot.get_root_link(), ee, data, seed_q, (lo, up))
    tracik_errors = None
    if ref is not None:
        tracik_errors = errors(robot, ee, ref["q"], data)
        reached = ref["found"] & (tracik_errors[0] <= POS_TOL) & (tracik_errors[1] <= ROT_TOL)
        rows.append(("TracIK, one core (direct call)", n / ref["wall_s"], 100 * reached.mean(), 0))
    print(f"\npose-IK data set: {n} targets, KUKA LWR, reached = position ≤ {POS_TOL:g} m and rotation ≤ {ROT_TOL:g}, "
          f"seeds: {SEEDINGS[seeding]} (TracIK too)")
    print(f"{'solver':42s} {'targets/s':>10s} {'reached %':>10s} {'restarts':>9s}")
    for label, rate, pct, restarts in rows:
        print(f"{label:42s} {rate:10.0f} {pct:10.2f} {restarts:9d}")

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].bar([r[0].replace(" (", "\n(") for r in rows], [r[2] for r in rows], color="tab:blue")
    ax[0].set(ylabel="targets reached [%]", ylim=(min(90.0, min(r[2] for r in rows) - 1), 100.5),
              title="success per engine")
    ax[0].tick_params(axis="x", labelsize=7)
    best = max(results.values(), key=lambda r: r.solved_fraction)
    pos, rot = errors(robot, ee, best.stack(f"{name}/q"), data)
    bins = np.logspace(-12, 0, 49)
    ax[1].hist(np.clip(pos, 1e-12, 1), bins=bins, alpha=0.6, label="optas: position [m]")
    ax[1].hist(np.clip(rot, 1e-12, 1), bins=bins, alpha=0.6, label="optas: rotation ‖R − R*‖")
    if tracik_errors is not None:
        ax[1].hist(np.clip(tracik_errors[0], 1e-12, 1), bins=bins, histtype="step", color="k", label="TracIK: position")
    ax[1].axvline(POS_TOL, color="r", ls=":", label="reached below")
    ax[1].set(xscale="log", xlabel="error", ylabel="targets", title="pose errors")
    ax[1].legend(fontsize=7)
    files = [C.save(fig, outdir / "ik_dataset.png", gui)]
    np.savez(outdir / "ik_dataset.npz", q=best.stack(f"{name}/q"), reached=best.success,
             **data)  # type: ignore[arg-type]  # mypy checks **data against allow_pickle
    files.append(str(outdir / "ik_dataset.npz"))
    return {"targets": n, "rows": rows, "reached": {e: r.solved_fraction for e, r in results.items()},
            "answers_identical": all(np.array_equal(r.x, results[engines[0]].x) for r in results.values()),
            "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="400 targets")
    parser.add_argument("--targets", type=int, default=None, help="number of targets (default 10000)")
    parser.add_argument("--engines", default="serial,threads,processes",
                        help="comma-separated: serial, threads, processes, ray, dask")
    parser.add_argument("--multistart", type=int, default=6)
    parser.add_argument("--seeding", choices=sorted(SEEDINGS), default="nearest")
    parser.add_argument("--out", default=None)
    parser.add_argument("--gui", action="store_true")
    args = parser.parse_args(argv)
    m = run(args.quick, args.out, args.gui, args.targets, args.engines.split(","), args.multistart, args.seeding)
    print("\n".join(f"wrote {f}" for f in m["files"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
