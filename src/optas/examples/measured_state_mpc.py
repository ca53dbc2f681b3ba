"""A controller fed its measured state: point-mass MPC whose velocity rides its limit.

Each cycle the measured position and velocity become the first node of the
plan (``initial_configuration`` for the position, ``fix_configuration`` for
the velocity), a moving obstacle's predicted path and the goal are set, the
previous plan seeds the solve, and the plant moves to the plan's next state.
The velocity limit is active for long stretches, so the measured velocity is
often at, or (after noise or a solver's bound relaxation) just past, its
limit: a fixed value within ``feasibility_tol`` of its limit is accepted, so
no cycle fails for it.

    python -m optas.examples.measured_state_mpc [--quick] [--out DIR]
"""

from __future__ import annotations

import sys
import time
from typing import Callable, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

import optas
from optas.examples import _common as C

NAME = "measured_state_mpc"
T, DT, VMAX, AMAX, RADIUS = 20, 0.1, 1.0, 2.0, 0.3  # steps, s, m/s, m/s², m
GOALS = (np.array([2.0, 0.0]), np.array([-2.0, 0.5]))  # m, alternating every HOLD cycles
HOLD = 100


def build_problem() -> optas.optimization.Optimization:
    """The MPC over ``T`` steps: parameters ``y0``, ``v0`` (measured state), ``goal`` (2×1, m) and
    ``obs`` (2×T, the obstacle's predicted centres, m)."""
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={0: ([-3, -3], [3, 3]), 1: ([-VMAX] * 2, [VMAX] * 2)})
    b = optas.OptimizationBuilder(T=T, tasks=pm, derivs_align=True)
    y0, v0 = b.add_parameter("y0", 2), b.add_parameter("v0", 2)
    goal, obs = b.add_parameter("goal", 2), b.add_parameter("obs", 2, T)
    Y, dY = b.get_model_states("pm"), b.get_model_states("pm", 1)
    b.initial_configuration("pm", y0)
    b.fix_configuration("pm", v0, time_deriv=1, t=0)
    b.integrate_model_states("pm", 1, dt=DT)
    b.enforce_model_limits("pm", 0)
    b.enforce_model_limits("pm", 1)
    b.add_bound_inequality_constraint("acc", -AMAX, (dY[:, 1:] - dY[:, :-1]) / DT, AMAX)
    b.add_geq_inequality_constraint("avoid", optas.sum1((Y - obs) ** 2), RADIUS ** 2)
    b.add_cost_term("goal", optas.sumsqr(Y - goal))
    b.add_cost_term("effort", 0.01 * optas.sumsqr(dY))
    return b.build()


def obstacle_path(t: float) -> np.ndarray:
    """The obstacle's centres (2×T, m) at ``t, t + DT, …`` seconds."""
    ts = t + DT * np.arange(T)
    return np.vstack([0.3 * np.sin(0.5 * ts), 0.2 * np.cos(0.3 * ts)])


class LoopResult(NamedTuple):
    """What a closed loop did.

    Attributes:
        failed: ``(cycle, status)`` of every cycle that did not solve.
        goals_reached: goals within 2 cm at the end of their ``HOLD`` cycles.
        goals: goals set.
        path: positions of the plant, ``cycles × 2`` (m).
        min_clearance: smallest distance of the plant to the obstacle's surface (m).
        solve_ms: time of each ``solve()`` (ms).
    """

    failed: List[Tuple[int, str]]
    goals_reached: int
    goals: int
    path: np.ndarray
    min_clearance: float
    solve_ms: np.ndarray


def closed_loop(cycles: int, solver: Optional[optas.solver.Solver] = None, noise: float = 1e-6,
                edge_every: int = 25, seed: int = 0,
                on_cycle: Optional[Callable[[int, np.ndarray, np.ndarray, np.ndarray], None]] = None,
                progress: Optional[Callable[[int], None]] = None) -> LoopResult:
    """Run the loop for ``cycles`` cycles (IPOPT unless ``solver`` is given).

    The measured velocity is the plan's plus uniform noise of up to ``noise`` (m/s), clipped to
    ``noise`` past the limit, and every ``edge_every``-th cycle exactly ``noise`` past the limit
    where the velocity is at it. The measured position moves with it so that the predicted path
    ``y₁ = y₀ + dt·v₀`` stays the plan's: a shifted path would put an obstacle row active at the
    next step out of reach by ~1e-7 (truly infeasible, and IPOPT says so).
    ``on_cycle(k, plan_y, plan_dy, obstacle)`` sees every plan.
    """
    solver = solver or optas.CasADiSolver(build_problem()).setup("ipopt")
    rng = np.random.default_rng(seed)
    y, v = np.array([-2.0, 0.0]), np.zeros(2)
    failed: List[Tuple[int, str]] = []
    # preallocated, so a soak of many cycles measures the controller's memory, not its log's
    path, clearance, times = np.zeros((cycles, 2)), np.zeros(cycles), np.zeros(cycles)
    reached, plan = 0, None
    for k in range(cycles):
        goal = GOALS[(k // HOLD) % 2]
        obs = obstacle_path(k * DT)
        v_meas = v + rng.uniform(-noise, noise, 2)
        if edge_every and k % edge_every == 0:
            v_meas = np.where(np.abs(v) > VMAX - 1e-3, np.sign(v) * (VMAX + noise), v_meas)
        v_meas = np.clip(v_meas, -VMAX - noise, VMAX + noise)
        solver.reset_parameters({"y0": y - DT * (v_meas - v), "v0": v_meas, "goal": goal, "obs": obs})
        if plan is not None:  # the previous plan, shifted by one step
            solver.reset_initial_seed({"pm/y": np.hstack([plan[0][:, 1:], plan[0][:, -1:]]),
                                       "pm/dy": np.hstack([plan[1][:, 1:], plan[1][:, -1:]])})
        start = time.perf_counter()
        sol = solver.solve()
        times[k] = 1e3 * (time.perf_counter() - start)
        if not solver.did_solve():
            failed.append((k, str(solver.stats()["return_status"])))
        plan = (sol["pm/y"].full(), sol["pm/dy"].full())
        if on_cycle is not None:
            on_cycle(k, plan[0], plan[1], obs)
        y, v = plan[0][:, 1].copy(), plan[1][:, 1].copy()
        path[k] = y
        clearance[k] = np.linalg.norm(y - obstacle_path((k + 1) * DT)[:, 0]) - RADIUS
        if k % HOLD == HOLD - 1 and np.linalg.norm(y - goal) < 0.02:
            reached += 1
        if progress is not None:
            progress(k + 1)
    return LoopResult(failed, reached, cycles // HOLD, path, float(np.min(clearance)), times)


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Run the loop (400 cycles quick, else 2000); plot the path and the velocity; return the metrics."""
    cycles = 400 if quick else 2000
    result = closed_loop(cycles, progress=C.Progress(NAME, cycles, every=100))
    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(result.path[:, 0], result.path[:, 1], ".-", ms=2, lw=0.5, label="point mass (closed loop)")
    for g in GOALS:
        ax[0].plot(*g, "k*", ms=12)
    ax[0].set(aspect="equal", xlabel="x [m]", ylabel="y [m]", title="path")
    speed = np.linalg.norm(np.diff(result.path, axis=0), axis=1, ord=np.inf) / DT
    ax[1].plot(DT * np.arange(1, cycles), speed, lw=0.8, label="largest velocity component")
    ax[1].axhline(VMAX, color="r", ls=":", label="limit")
    ax[1].set(xlabel="t [s]", ylabel="m/s", title=f"{len(result.failed)} of {cycles} cycles failed")
    ax[1].legend(fontsize=8)
    files = [C.save(fig, outdir / "measured_state_mpc.png", gui)]
    return {"cycles": cycles, "failed_cycles": result.failed, "goals_reached": result.goals_reached,
            "goals": result.goals, "min_clearance_m": result.min_clearance,
            "median_solve_ms": float(np.median(result.solve_ms)), "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
