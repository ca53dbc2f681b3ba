"""Plan a point mass around a circular obstacle to a goal (a task model, no robot).

``TaskModel("point_mass", 2, time_derivs=[0, 1])`` gives positions ``y`` and
velocities ``dy`` as decision variables; velocity limits come from its ``dlim``.

    python -m optas.examples.point_mass_planner [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "point_mass_planner"
VMAX = 1.0  # speed limit per axis (m/s)


def build_planner(T: int, dt: float) -> optas.CasADiSolver:
    """Minimum-effort plan from ``start`` to ``goal`` keeping ``r`` away from ``obstacle`` (all parameters)."""
    pm = optas.TaskModel("point_mass", 2, time_derivs=[0, 1], dlim={1: [-VMAX, VMAX]})
    builder = optas.OptimizationBuilder(T=T, tasks=pm)
    start, goal = builder.add_parameter("start", 2), builder.add_parameter("goal", 2)
    obstacle, radius = builder.add_parameter("obstacle", 2), builder.add_parameter("radius")
    Y = builder.get_model_states("point_mass")
    dY = builder.get_model_states("point_mass", time_deriv=1)
    builder.add_cost_term("effort", optas.sumsqr(dY))
    builder.integrate_model_states("point_mass", time_deriv=1, dt=dt)
    builder.initial_configuration("point_mass", start)
    builder.fix_configuration("point_mass", goal, t=-1)
    builder.enforce_model_limits("point_mass", time_deriv=1)
    builder.add_geq_inequality_constraint("avoid", optas.sum1((Y - obstacle) ** 2), radius**2)
    return optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet())


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Plan once; return final error, clearance (m) and peak speed (m/s) computed from the plan."""
    T, dt = (25 if quick else 50), 0.1
    solver = build_planner(T, dt)
    start, goal, obstacle, radius = np.array([0.0, 0.0]), np.array([1.5, 0.2]), np.array([0.75, 0.1]), 0.3
    solver.reset_parameters({"start": start, "goal": goal, "obstacle": obstacle, "radius": radius})
    # A straight line through the obstacle is a bad seed (zero gradient at its centre): bend it upward.
    s = np.linspace(0, 1, T)
    seed = np.outer(start, 1 - s) + np.outer(goal, s) + np.outer([0, 0.8], np.sin(np.pi * s))
    solver.reset_initial_seed({"point_mass/y": seed})
    sol = solver.solve()
    Y, dY = np.asarray(sol["point_mass/y"]), np.asarray(sol["point_mass/dy"])
    clearance = np.linalg.norm(Y - obstacle[:, None], axis=0) - radius

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.add_patch(plt.Circle(obstacle, radius, color="tab:red", alpha=0.3, label="obstacle"))
    ax.plot(Y[0], Y[1], "o-", ms=3, label="plan")
    ax.plot(*start, "go", label="start"), ax.plot(*goal, "k*", ms=12, label="goal")
    ax.set(aspect="equal", xlabel="x [m]", ylabel="y [m]")
    ax.legend()
    files = [C.save(fig, outdir / "plan.png", gui)]
    return {"solved": solver.did_solve(), "final_error_m": float(np.linalg.norm(Y[:, -1] - goal)),
            "start_error_m": float(np.linalg.norm(Y[:, 0] - start)), "min_clearance_m": float(clearance.min()),
            "max_speed_axis": float(np.abs(dY).max()),
            "euler_residual": float(np.abs(Y[:, 1:] - Y[:, :-1] - dt * dY).max()), "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
