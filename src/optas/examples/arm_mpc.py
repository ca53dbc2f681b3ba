"""Arm MPC around an obstacle: IPOPT, converged SQP and one real-time SQP step per cycle.

The KUKA LWR's end effector tracks a moving figure of eight (period 4 s) that
passes through a sphere (radius 0.08 m): horizon T = 20 at dt = 0.05 s,
states q and dq fixed at t = 0 to the measured state, Euler integration,
position and velocity limits, cost Σ‖p(q_t) − target_t‖² (10× on the last
step) + 1e-3‖dq‖², the end effector outside the sphere at every step. Each
cycle the previous plan, shifted by one step, seeds the solve, and the plant
moves to the plan's q₁, dq₁. Three controllers run the same loop:

* IPOPT, solved to convergence (the reference);
* ``setup("auto")``: SQP over qrqp on the compiled fast path, to convergence;
* ``setup("auto", real_time_iterations=1)``: one SQP step per cycle.

Plotted: tracking error, clearance to the sphere and time per cycle.

    python -m optas.examples.arm_mpc [--quick] [--out DIR]
"""

from __future__ import annotations

import math
import sys
import time
from typing import Dict, NamedTuple, Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "arm_mpc"
T, DT, RADIUS = 20, 0.05, 0.08  # steps, s, m
PERIOD = 4.0  # s, of the figure of eight


def figure_eight(t: float, centre: np.ndarray) -> np.ndarray:
    """The target at ``t`` seconds (m, in the base frame)."""
    phase = 2 * math.pi * t / PERIOD
    target: np.ndarray = np.asarray(centre, dtype=float) + [0.0, 0.15 * math.sin(phase), 0.08 * math.sin(2 * phase)]
    return target


def build_problem(robot: optas.RobotModel, ee: str) -> optas.optimization.Optimization:
    """The MPC over ``T`` steps: parameters ``q0``, ``dq0`` (measured state, rad, rad/s), ``target``
    (3×T, m) and ``obs`` (3×1, the sphere's centre, m)."""
    name = robot.get_name()
    b = optas.OptimizationBuilder(T=T, robots=[robot], derivs_align=True)
    q0, dq0 = b.add_parameter("q0", robot.ndof), b.add_parameter("dq0", robot.ndof)
    target, obs = b.add_parameter("target", 3, T), b.add_parameter("obs", 3)
    b.initial_configuration(name, q0)
    b.initial_configuration(name, dq0, time_deriv=1)
    b.integrate_model_states(name, 1, dt=DT)
    b.enforce_model_limits(name, 0)
    b.enforce_model_limits(name, 1)
    Q, dQ = b.get_model_states(name), b.get_model_states(name, 1)
    P = robot.get_global_link_position_function(ee, n=T)(Q)
    weights = optas.DM(np.r_[np.ones(T - 1), 10.0]).T
    b.add_cost_term("track", optas.sum2(optas.sum1((P - target) ** 2) * weights))
    b.add_cost_term("smooth", 1e-3 * optas.sumsqr(dQ))
    b.add_geq_inequality_constraint("obstacle", optas.sum1((P - optas.repmat(obs, 1, T)) ** 2), RADIUS ** 2)
    return b.build()


class LoopResult(NamedTuple):
    """One controller's closed loop.

    Attributes:
        cycle_ms: time of each cycle (the reset calls, ``solve()`` and the plan read out), ms.
        solved: ``did_solve()`` of each cycle.
        error_m: distance of the end effector to the target after each cycle, m.
        clearance_m: distance of the end effector to the sphere's surface after each cycle, m.
        position_m: the end effector after each cycle, ``cycles × 3``, m.
        converged: cycles whose solve converged (``status.converged``).
        shadow_gap: for each cycle, ``(f_shadow − f) / f`` of the ``shadow`` solver given the same seed
            and parameters (> 0: the shadow's optimum is worse); empty without a shadow.
    """

    cycle_ms: np.ndarray
    solved: np.ndarray
    error_m: np.ndarray
    clearance_m: np.ndarray
    position_m: np.ndarray
    converged: int
    shadow_gap: np.ndarray


def closed_loop(solver: optas.CasADiSolver, robot: optas.RobotModel, ee: str, cycles: int,
                shadow: Optional[optas.CasADiSolver] = None) -> LoopResult:
    """Run ``solver`` as the controller for ``cycles`` cycles from the paper's start configuration;
    ``shadow`` solves every cycle's problem too (same seed and parameters), untimed, for
    :attr:`LoopResult.shadow_gap`: two closed loops that pick different local optima once part for
    good, so optima are compared cycle by cycle on one loop."""
    name = robot.get_name()
    fk = robot.get_global_link_position_function(ee)
    q, dq = np.deg2rad(C.KUKA_Q0_DEG), np.zeros(robot.ndof)
    centre = np.asarray(fk(q)).ravel()
    obstacle = figure_eight(1.0, centre)  # on the path
    Qp, dQp = np.tile(q[:, None], (1, T)), np.zeros((robot.ndof, T))
    out = np.zeros((4, cycles))
    position = np.zeros((cycles, 3))
    converged = 0
    gap = np.zeros(cycles if shadow is not None else 0)
    for k in range(cycles):
        t = k * DT
        targets = np.array([figure_eight(t + DT * (i + 1), centre) for i in range(T)]).T
        start = time.perf_counter()
        seed = {f"{name}/q/x": np.hstack([Qp[:, 1:], Qp[:, -1:]]), f"{name}/dq/x": np.hstack([dQp[:, 1:], dQp[:, -1:]])}
        params = {"q0": q, "dq0": dq, "target": targets, "obs": obstacle}
        solver.reset_initial_seed(seed)
        solver.reset_parameters(params)
        sol = solver.solve()
        Qp, dQp = np.asarray(sol[f"{name}/q"]), np.asarray(sol[f"{name}/dq"])
        out[0, k] = 1e3 * (time.perf_counter() - start)
        if shadow is not None:
            shadow.reset_initial_seed(seed)
            shadow.reset_parameters(params)
            other = shadow.solve()
            f, f_other = float(solver.evaluate_cost(sol)), float(shadow.evaluate_cost(other))
            gap[k] = (f_other - f) / max(abs(f), 1e-12) if shadow.did_solve() else np.inf
        out[1, k] = solver.did_solve()
        converged += bool(solver.stats().get("converged", solver.did_solve()))
        q, dq = Qp[:, 1].copy(), dQp[:, 1].copy()
        position[k] = p = np.asarray(fk(q)).ravel()
        out[2, k] = np.linalg.norm(p - figure_eight(t + DT, centre))
        out[3, k] = np.linalg.norm(p - obstacle) - RADIUS
    return LoopResult(out[0], out[1].astype(bool), out[2], out[3], position, converged, gap)


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Run the three controllers (60 cycles quick, else 200); plot; return each one's metrics."""
    cycles = 60 if quick else 200
    urdf, ee = C.kuka_lwr()
    robot = optas.RobotModel(urdf_filename=urdf, time_derivs=[0, 1])
    opt = build_problem(robot, ee)
    controllers = (  # (metrics key, label, solver)
        ("ipopt", "IPOPT", optas.CasADiSolver(opt).setup("ipopt", C.ipopt_quiet())),
        ("auto", 'setup("auto")', optas.CasADiSolver(opt).setup("auto")),
        ("real_time", 'setup("auto", real_time_iterations=1)',
         optas.CasADiSolver(opt).setup("auto", real_time_iterations=1)),
    )
    results: Dict[str, LoopResult] = {}
    shadows = {"ipopt": controllers[1][2]}  # on IPOPT's loop, setup("auto") solves each cycle's problem too
    for key, label, solver in controllers:
        closed_loop(solver, robot, ee, 5)  # warm: the first calls load libraries
        results[key] = closed_loop(solver, robot, ee, cycles, shadow=shadows.get(key))
        print(f"[{NAME}] {label}: median {np.median(results[key].cycle_ms):.2f} ms", file=sys.stderr)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(1, 4, figsize=(19, 4))
    t = DT * np.arange(1, cycles + 1)
    reference = results["ipopt"].position_m
    for key, label, _ in controllers:
        r = results[key]
        ax[0].plot(t, 1e3 * r.error_m, lw=1, label=label)
        ax[1].plot(t, 1e3 * r.clearance_m, lw=1, label=label)
        if key != "ipopt":
            ax[2].semilogy(t, 1e3 * np.linalg.norm(r.position_m - reference, axis=1) + 1e-9, lw=1, label=label)
        ax[3].semilogy(t, r.cycle_ms, ".", ms=3, label=f"{label}: median {np.median(r.cycle_ms):.2f} ms")
    ax[0].set(xlabel="t [s]", ylabel="mm", title="end effector to target")
    ax[1].axhline(0.0, color="r", ls=":")
    ax[1].set(xlabel="t [s]", ylabel="mm", title="clearance to the sphere (< 0: inside)")
    ax[2].set(xlabel="t [s]", ylabel="mm", title="end effector away from IPOPT's loop")
    ax[3].set(xlabel="t [s]", ylabel="ms", title="time per cycle")
    for a in ax:
        a.legend(fontsize=7)
    files = [C.save(fig, C.output_dir(NAME, out) / "arm_mpc.png", gui)]
    metrics: dict = {"cycles": cycles}
    for key, r in results.items():
        metrics[f"{key}_median_ms"] = float(np.median(r.cycle_ms))
        metrics[f"{key}_p99_ms"] = float(np.percentile(r.cycle_ms, 99))
        metrics[f"{key}_solved"] = int(r.solved.sum())
        metrics[f"{key}_converged"] = r.converged
        metrics[f"{key}_mean_error_m"] = float(r.error_m.mean())
        metrics[f"{key}_min_clearance_m"] = float(r.clearance_m.min())
        metrics[f"{key}_max_from_ipopt_m"] = float(np.linalg.norm(r.position_m - reference, axis=1).max())
    metrics["real_time_max_from_auto_m"] = float(np.linalg.norm(
        results["real_time"].position_m - results["auto"].position_m, axis=1).max())
    #: on IPOPT's loop, how much worse setup("auto")'s optimum of the same cycle is (relative cost; ≤ 0: as good)
    metrics["auto_worst_cost_gap_on_ipopt_loop"] = float(results["ipopt"].shadow_gap.max())
    metrics["files"] = files
    return metrics


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
