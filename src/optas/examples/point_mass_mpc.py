"""Model predictive control of a point mass: a moving obstacle and a goal that changes, in closed loop.

Every cycle: measure the state, set it and the obstacle's predicted path and
the current goal as parameters, warm start from the previous solution shifted
by one step, solve, and apply only the first velocity to the simulated point
mass (which also suffers a small unmodelled drift, so the loop must correct).

    python -m optas.examples.point_mass_mpc [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
import time
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "point_mass_mpc"
VMAX, RADIUS, T, DT = 0.6, 0.25, 15, 0.1


def build_mpc() -> optas.CasADiSolver:
    """The MPC problem over ``T`` steps; obstacle path (2×T) and goal are parameters."""
    pm = optas.TaskModel("point_mass", 2, time_derivs=[0, 1], dlim={1: [-VMAX, VMAX]})
    builder = optas.OptimizationBuilder(T=T, tasks=pm)
    state, goal = builder.add_parameter("state", 2), builder.add_parameter("goal", 2)
    obstacle = builder.add_parameter("obstacle", 2, T)  # predicted obstacle positions
    Y = builder.get_model_states("point_mass")
    dY = builder.get_model_states("point_mass", time_deriv=1)
    builder.add_cost_term("reach_goal", optas.sumsqr(Y - goal))  # every step: head there now
    builder.add_cost_term("effort", 0.01 * optas.sumsqr(dY))
    builder.integrate_model_states("point_mass", time_deriv=1, dt=DT)
    builder.initial_configuration("point_mass", state)
    builder.enforce_model_limits("point_mass", time_deriv=1)
    # Keep a margin: the plant drifts between samples.
    builder.add_geq_inequality_constraint("avoid", optas.sum1((Y - obstacle) ** 2), (RADIUS + 0.02) ** 2)
    return optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet(**{"ipopt.max_iter": 200}))


def obstacle_at(t) -> np.ndarray:
    """Obstacle centre (m) at times ``t`` (s): it sweeps up and down across the route."""
    t = np.atleast_1d(t)
    return np.vstack([0.8 + 0 * t, 0.4 * np.sin(0.8 * (t - 1.3))])  # crosses the route as we arrive


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Run the closed loop; return the final goal distance and the minimum true clearance (m), the
    failed cycles (index, status), and the cycles whose measured state had drifted into the margin
    (no decision could change that row: the plan holds the rest, and the status names the row)."""
    solver = build_mpc()
    goals = [(0.0, np.array([1.6, 0.0])), (6.0, np.array([1.6, 0.6]))]  # (from time, goal)
    duration = 10.0 if quick else 14.0
    y = np.array([0.0, 0.0])
    rng = np.random.default_rng(0)
    prev = None
    log_t, log_y, log_obs, times, failed, drifted = [], [], [], [], [], []
    progress = C.Progress(NAME, int(duration / DT), every=20)
    for k in range(int(duration / DT)):
        t = k * DT
        goal = [g for t0, g in goals if t >= t0][-1]
        solver.reset_parameters({"state": y, "goal": goal, "obstacle": obstacle_at(t + DT * np.arange(T))})
        if prev is None:
            solver.reset_initial_seed({"point_mass/y": np.tile(y[:, None], (1, T))})
        else:  # shift the last plan by one step: most of it is still right
            solver.reset_initial_seed({"point_mass/y": np.hstack([prev["y"][:, 1:], prev["y"][:, -1:]]),
                                       "point_mass/dy": np.hstack([prev["dy"][:, 1:], prev["dy"][:, -1:]])})
        s = time.perf_counter()
        sol = solver.solve()
        times.append(time.perf_counter() - s)
        status = solver.status
        assert status is not None  # every solve leaves one
        if status.failure == "broken by the measurement":  # drift into the margin: the plan still holds
            drifted.append((k, status.status))
        elif not solver.did_solve():
            failed.append((k, status.status))
        prev = {"y": np.asarray(sol["point_mass/y"]), "dy": np.asarray(sol["point_mass/dy"])}
        # The plant: first velocity only, plus a little drift the model does not know.
        y = y + DT * prev["dy"][:, 0] + rng.normal(0.0, 0.002, 2)
        log_t.append(t + DT)
        log_y.append(y.copy())
        log_obs.append(obstacle_at(t + DT).flatten())
        progress(k + 1)
    log_y, log_obs = np.array(log_y), np.array(log_obs)
    clearance = np.linalg.norm(log_y - log_obs, axis=1) - RADIUS

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(log_y[:, 0], log_y[:, 1], ".-", ms=3, label="point mass (closed loop)")
    ax[0].plot(log_obs[:, 0], log_obs[:, 1], color="tab:red", alpha=0.5, label="obstacle centre")
    for _t0, g in goals:
        ax[0].plot(*g, "k*", ms=12)
    ax[0].set(aspect="equal", xlabel="x [m]", ylabel="y [m]")
    ax[0].legend(fontsize=8)
    ax[1].plot(log_t, clearance, label="clearance")
    ax[1].axhline(0, color="r", ls=":")
    ax[1].set(xlabel="t [s]", ylabel="distance to obstacle surface [m]")
    files = [C.save(fig, outdir / "mpc.png", gui)]
    return {"final_goal_error_m": float(np.linalg.norm(y - goals[-1][1])),
            "min_clearance_m": float(clearance.min()), "cycles": len(times), "failed_cycles": failed,
            "measured_in_margin_cycles": drifted,
            "median_solve_ms": float(1e3 * np.median(times)), "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
