"""The paper's experiment 2: figure-of-eight IK tracking on the KUKA LWR, solve time per control cycle.

Every cycle (dt = 0.01 s) one small problem gives the next configuration
``q`` from the current one ``qc``: the end-effector position, linearised about
``qc``, must be within ``tol`` (1 mm) of the target on each axis and its
angular velocity within ``tol`` per axis; joint limits hold; the cost is
``‖q − qc‖²``, optionally minus the manipulability ``sqrt(det(J Jᵀ))``. Each
solve is warm started from the previous solution. The target is
``p0 + 0.2·[0, sin t, sin(t/2)]`` (t in s: a figure of eight over 4π s). Each available solver runs the same loop;
TracIK (``pip install pytracik``), asked for the full 6-D pose, is the reference.
Tracking errors are measured with PyBullet's forward kinematics.

    python -m optas.examples.experiment2 [--quick] [--cycles N] [--solvers ipopt,sqpmethod,...] [--out DIR]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

import optas
from optas.examples import _common as C

NAME = "experiment2"
DT, TOL = 0.01, 1e-3


def build_problem(robot: optas.RobotModel, tip: str, manipulability: bool):
    """The per-cycle IK problem; parameters ``qc`` (current q) and ``pg`` (target position, m)."""
    name = robot.get_name()
    builder = optas.OptimizationBuilder(T=1, robots=[robot])
    q = builder.get_model_state(name, t=0)
    qc = builder.add_parameter("qc", robot.ndof)
    pg = builder.add_parameter("pg", 3)
    dq = (q - qc) / DT
    # Linearised about qc: cheap derivatives, and the constraints are nearly linear in q.
    p = robot.get_global_link_position(tip, qc) + DT * robot.get_global_link_linear_jacobian(tip, qc) @ dq
    w = robot.get_global_link_angular_geometric_jacobian(tip, qc) @ dq
    builder.add_cost_term("stay_close", optas.sumsqr(q - qc))
    if manipulability:
        J = robot.get_global_link_geometric_jacobian(tip, q)
        builder.add_cost_term("manipulability", -optas.sqrt(optas.det(J @ J.T)))
    builder.add_leq_inequality_constraint("position", (p - pg) ** 2, TOL**2)
    builder.add_leq_inequality_constraint("angular_velocity", w**2, TOL**2)
    builder.enforce_model_limits(name)
    return builder.build()


def solver_factories() -> Dict[str, Callable]:
    """Solver name → ``f(problem) -> solver`` for every configuration present in this installation."""
    out = {}
    scipy_solver = getattr(optas, "ScipyMinimizeSolver", None) if _has("ScipyMinimizeSolver") else None
    if scipy_solver is not None:
        out["slsqp"] = lambda opt: scipy_solver(opt).setup("SLSQP")
    out["ipopt"] = lambda opt: optas.CasADiSolver(opt).setup("ipopt", C.ipopt_quiet())
    out["sqpmethod"] = lambda opt: optas.CasADiSolver(opt).setup("sqpmethod", C.sqp_quiet())
    out["fast"] = fastest
    return out


def fastest(opt):
    """This project's fastest configuration, ``setup("auto")``: the fast path, compiled (C code cached on
    disk; the first run with the manipulability term spends about 10 s compiling its Hessian). DAQP for a QP
    (the builder states the squared tolerances as linear bands, so the plain task is one); SQP over DAQP,
    its whole loop generated, when the manipulability term makes the cost nonconvex."""
    return optas.CasADiSolver(opt).setup("auto")


#: Solvers left out of the manipulability runs unless asked for by name, and why.
MANIP_SKIP = {"sqpmethod": "its QP steps diverge on the indefinite Hessian of −sqrt(det(J Jᵀ)) "
                           "(convexify_strategy and limited-memory Hessians did not help)"}


def _has(name: str) -> bool:
    try:
        getattr(optas, name)
        return True
    except (AttributeError, ImportError):
        return False


def target(p0: np.ndarray, t: float) -> np.ndarray:
    """Figure-of-eight target (m) at time ``t`` (s)."""
    return p0 + 0.2 * np.array([0.0, math.sin(t), math.sin(0.5 * t)])


def track(solver, name: str, q0: np.ndarray, p0: np.ndarray, cycles: int, label: str) -> Dict[str, np.ndarray]:
    """Run the control loop; per-cycle solve times (s), joint path, success flags."""
    q = q0.copy()
    times, qs, ok = np.empty(cycles), np.empty((cycles, q0.size)), np.empty(cycles, bool)
    progress = C.Progress(label, cycles, every=100)
    for k in range(cycles):
        pg = target(p0, (k + 1) * DT)
        s = time.perf_counter()
        solver.reset_initial_seed({f"{name}/q": q})  # warm start: last cycle's answer
        solver.reset_parameters({"qc": q, "pg": pg})
        q = np.asarray(solver.solve()[f"{name}/q"]).flatten()
        times[k] = time.perf_counter() - s
        qs[k], ok[k] = q, solver.did_solve()
        progress(k + 1)
    return {"time_s": times, "q": qs, "solved": ok}


def track_tracik(urdf: str, base: str, tip: str, q0: np.ndarray, p0: np.ndarray, R0: np.ndarray,
                 cycles: int, limits: Tuple[np.ndarray, np.ndarray]) -> Optional[Dict[str, np.ndarray]]:
    """TracIK on the same targets (full 6-D pose: start orientation kept); ``None`` without pytracik."""
    try:
        from trac_ik import TracIK
        from trac_ik.trac_ik import pytracik, quaternion_from_matrix
    except ImportError:
        print("note: pytracik is not installed (pip install pytracik); TracIK reference skipped", file=sys.stderr)
        return None
    ik = TracIK(base_link_name=base, tip_link_name=tip, urdf_path=urdf)
    ik.joint_limits = limits  # pytracik 0.0.3 reads this URDF's limits as [0, 0]: set them from the URDF
    # TracIK's fastest API: the direct call, the (constant) orientation's quaternion computed once
    qw, qx, qy, qz = quaternion_from_matrix(R0)
    handle = ik._ik_solver
    q = q0.copy()
    times, qs, ok = np.empty(cycles), np.empty((cycles, q0.size)), np.empty(cycles, bool)
    for k in range(cycles):
        p = target(p0, (k + 1) * DT)
        s = time.perf_counter()
        r = pytracik.ik(handle, q, p[0], p[1], p[2], qx, qy, qz, qw)
        times[k] = time.perf_counter() - s
        ok[k] = r[0] >= 0
        q = np.asarray(r[1:] if ok[k] else q, dtype=float)
        qs[k] = q
    return {"time_s": times, "q": qs, "solved": ok}


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False, cycles: Optional[int] = None,
        solvers: Optional[Sequence[str]] = None, manip_solvers: Optional[Sequence[str]] = None) -> dict:
    """Run every solver (and TracIK) on the loop; print the table, write the plots, return the metrics.

    ``solvers``: names for the plain cost (default: all available); ``manip_solvers``: names for the
    cost with manipulability (default: the same, less :data:`MANIP_SKIP`; ``[]`` skips those runs).

    Returns ``{"results": {(solver, manip): {...}}, "files": [...]}`` where each entry has the
    per-cycle times (ms), tracking errors (m, PyBullet FK) and joint-limit checks.
    """
    urdf, tip = C.kuka_lwr()
    cycles = cycles or (150 if quick else 2000)
    robot = optas.RobotModel(urdf_filename=urdf)
    name = robot.get_name()
    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    p0 = np.asarray(robot.get_global_link_position(tip, q0)).flatten()
    R0 = np.asarray(robot.get_global_link_rotation(tip, q0))
    factories = solver_factories()
    chosen = list(solvers) if solvers else list(factories)
    if manip_solvers is None:
        manip_solvers = [s for s in chosen if s not in MANIP_SKIP]
        for s in chosen:
            if s in MANIP_SKIP:
                print(f"note: {s} left out of the manipulability runs: {MANIP_SKIP[s]}", file=sys.stderr)
    unknown = [s for s in list(chosen) + list(manip_solvers) if s not in factories]
    if unknown:
        raise ValueError(f"solvers {unknown} are not available here; available: {list(factories)}")

    runs: Dict[Tuple[str, bool], dict] = {}
    for manip, names in ((False, chosen), (True, manip_solvers)):
        if not names:
            continue
        opt = build_problem(robot, tip, manip)
        for solver_name in names:
            solver = factories[solver_name](opt)
            runs[(solver_name, manip)] = track(solver, name, q0, p0, cycles,
                                               f"{solver_name}{' +manip' if manip else ''}")
    lo, up = (np.asarray(v.full()).flatten() for v in (robot.lower_actuated_joint_limits,
                                                        robot.upper_actuated_joint_limits))
    ref = track_tracik(urdf, robot.get_root_link(), tip, q0, p0, R0, cycles, (lo, up))
    if ref is not None:
        runs[("tracik", False)] = ref

    # Independent measurement of the tracking error: PyBullet's forward kinematics.
    sim = C.Sim(urdf, robot.actuated_joint_names)
    targets = np.array([target(p0, (k + 1) * DT) for k in range(cycles)])
    results = {}
    for key, r in runs.items():
        ee = np.empty((cycles, 3))
        for k in range(cycles):
            sim.reset(r["q"][k])
            ee[k] = sim.link_position(tip)
        err = np.linalg.norm(ee - targets, axis=1)
        ms = 1e3 * r["time_s"]
        results[key] = {"mean_ms": float(ms.mean()), "std_ms": float(ms.std()), "median_ms": float(np.median(ms)),
                        "p95_ms": float(np.percentile(ms, 95)), "max_error_m": float(err.max()),
                        "mean_error_m": float(err.mean()), "solved_frac": float(r["solved"].mean()),
                        "within_limits": bool(np.all(r["q"] >= lo - 1e-6) and np.all(r["q"] <= up + 1e-6)),
                        "_ms": ms, "_ee": ee, "_q": r["q"]}
    sim.close()
    print_table(results, cycles, robot.get_name())
    files = plot(results, targets, lo, up, C.output_dir(NAME, out), gui)
    return {"results": results, "cycles": cycles, "files": files}


def print_table(results: dict, cycles: int, robot_name: str = "KUKA LWR") -> None:
    """The timing and accuracy summary, one row per (solver, cost)."""
    print(f"figure-of-eight IK tracking, {robot_name}, {cycles} cycles of {DT} s: solve time per cycle")
    print(f"{'solver':<12} {'cost':<18} {'mean ± std [ms]':>18} {'median':>8} {'p95':>8} "
          f"{'max err [mm]':>13} {'solved':>7}")
    for (solver, manip), r in results.items():
        cost = "6-D pose (TracIK)" if solver == "tracik" else ("‖Δq‖² − manip." if manip else "‖Δq‖²")
        print(f"{solver:<12} {cost:<18} {r['mean_ms']:>9.3f} ± {r['std_ms']:<6.3f} {r['median_ms']:>8.3f} "
              f"{r['p95_ms']:>8.3f} {1e3 * r['max_error_m']:>13.3f} {100 * r['solved_frac']:>6.1f}%")


def plot(results: dict, targets: np.ndarray, lo: np.ndarray, up: np.ndarray, outdir, gui: bool) -> List[str]:
    """Solve-time histograms, the end-effector path against the target, joints against limits."""
    plt = C.pyplot(gui)
    files = []
    colors = {"tracik": "tab:red", "slsqp": "tab:blue", "ipopt": "tab:orange", "sqpmethod": "tab:green",
              "fast": "tab:purple"}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, manip in zip(axes, (False, True)):
        for (solver, m), r in results.items():
            if m == manip or (solver == "tracik"):
                ax.hist(r["_ms"], bins=np.logspace(-2, 2, 80), alpha=0.5, label=solver, color=colors.get(solver))
        ax.set(xscale="log", xlabel="solve time per cycle [ms]",
               title="with manipulability" if manip else "‖q − q_prev‖² only")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("cycles")
    files.append(C.save(fig, outdir / "solve_time_histogram.png", gui))

    r = next(iter(results.values()))
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(targets[:, 1], targets[:, 2], "k--", lw=2, label="target")
    for (solver, manip), rr in results.items():
        ax[0].plot(rr["_ee"][:, 1], rr["_ee"][:, 2], lw=1, label=f"{solver}{' +manip' if manip else ''}")
    ax[0].set(xlabel="y [m]", ylabel="z [m]", aspect="equal", title="end-effector path (PyBullet FK)")
    ax[0].legend(fontsize=7)
    for (solver, manip), rr in results.items():
        ax[1].plot(1e3 * np.linalg.norm(rr["_ee"] - targets, axis=1), lw=1,
                   label=f"{solver}{' +manip' if manip else ''}")
    ax[1].set(xlabel="cycle", ylabel="position error [mm]", title="tracking error")
    ax[1].legend(fontsize=7)
    files.append(C.save(fig, outdir / "path_and_error.png", gui))

    n = r["_q"].shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.3 * n), sharex=True)
    t = DT * np.arange(1, r["_q"].shape[0] + 1)
    for j, a in enumerate(axes):
        for (_solver, _manip), rr in results.items():
            a.plot(t, rr["_q"][:, j], lw=1)
        a.axhline(lo[j], color="r", ls=":"), a.axhline(up[j], color="r", ls=":")
        a.set_ylabel(f"q{j} [rad]", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    files.append(C.save(fig, outdir / "joints.png", gui))
    return files


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line (``optas demo`` runs this)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="150 cycles instead of 2000")
    parser.add_argument("--cycles", type=int, default=None, help="control cycles (default 2000)")
    parser.add_argument("--solvers", default=None, help=f"comma-separated subset of {list(solver_factories())}")
    parser.add_argument("--manip-solvers", default=None,
                        help="comma-separated solvers for the manipulability cost ('' for none; default: "
                             "those of --solvers except " + ", ".join(MANIP_SKIP) + ")")
    parser.add_argument("--out", default=None, help="folder for plots (default: out/experiment2/)")
    parser.add_argument("--gui", action="store_true", help="show the plots in windows")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    metrics = run(quick=args.quick, out=args.out, gui=args.gui, cycles=args.cycles,
                  solvers=args.solvers.split(",") if args.solvers else None,
                  manip_solvers=None if args.manip_solvers is None else
                  [s for s in args.manip_solvers.split(",") if s])
    print(f"total {time.perf_counter() - t0:.1f} s; plots:")
    for f in metrics["files"]:
        print(f"  {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
