"""A mixed-integer planner (bonmin): a point mass goes around a box obstacle, big-M style.

A box is not a smooth constraint. At each step four binary variables choose
which side of the box the point is on (left, right, below, above); at least
one choice must hold, and a large constant ``M`` switches off the others.
Integer variables make the problem mixed-integer, solved here with bonmin.

    python -m optas.examples.mixed_integer [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "mixed_integer"
BOX = (0.5, 1.0, -0.4, 0.3)  # x_min, x_max, y_min, y_max (m)
M = 10.0  # big-M: larger than any distance in the scene


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Plan with bonmin; return the worst box penetration (m, ≤ 0 is clear) and the final error."""
    T, dt = (10 if quick else 16), 0.25
    pm = optas.TaskModel("point_mass", 2, time_derivs=[0, 1], dlim={1: [-1.5, 1.5]})
    builder = optas.OptimizationBuilder(T=T, tasks=pm)
    b = builder.add_decision_variables("side", 4, T, is_discrete=True)
    start, goal = np.array([0.0, 0.0]), np.array([1.5, 0.0])
    Y = builder.get_model_states("point_mass")
    builder.add_cost_term("effort", optas.sumsqr(builder.get_model_states("point_mass", time_deriv=1)))
    builder.integrate_model_states("point_mass", time_deriv=1, dt=dt)
    builder.initial_configuration("point_mass", start)
    builder.fix_configuration("point_mass", goal, t=-1)
    builder.enforce_model_limits("point_mass", time_deriv=1)
    builder.add_bound_inequality_constraint("binary", 0.0, b, 1.0)
    x, y = Y[0, :], Y[1, :]
    xmin, xmax, ymin, ymax = BOX
    # side[i] = 0 enforces face i; side[i] = 1 relaxes it by M.
    builder.add_leq_inequality_constraint("left", x, xmin + M * b[0, :])
    builder.add_geq_inequality_constraint("right", x, xmax - M * b[1, :])
    builder.add_leq_inequality_constraint("below", y, ymin + M * b[2, :])
    builder.add_geq_inequality_constraint("above", y, ymax - M * b[3, :])
    builder.add_leq_inequality_constraint("one_side_holds", optas.sum1(b), 3.0)
    opt = builder.build()
    solver = optas.CasADiSolver(opt).setup("bonmin", {"bonmin.print_level": 0, "print_time": 0,
                                                      "bonmin.bb_log_level": 0, "bonmin.nlp_log_level": 0})
    s = np.linspace(0, 1, T)
    solver.reset_initial_seed({"point_mass/y": np.outer(start, 1 - s) + np.outer(goal, s), "side": np.ones((4, T))})
    sol = solver.solve()
    P, sides = np.asarray(sol["point_mass/y"]), np.asarray(sol["side"])
    # Penetration depth into the box at each knot: positive means inside.
    depth = np.minimum.reduce([P[0] - xmin, xmax - P[0], P[1] - ymin, ymax - P[1]])

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.add_patch(plt.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, color="tab:red", alpha=0.3, label="box"))
    ax.plot(P[0], P[1], "o-", label="plan (bonmin)")
    ax.plot(*goal, "k*", ms=12, label="goal")
    ax.set(aspect="equal", xlabel="x [m]", ylabel="y [m]")
    ax.legend()
    files = [C.save(fig, outdir / "plan.png", gui)]
    return {"problem_type": type(opt).__name__, "solved": solver.did_solve(),
            "max_penetration_m": float(depth.max()), "final_error_m": float(np.linalg.norm(P[:, -1] - goal)),
            "integrality_gap": float(np.abs(sides - np.round(sides)).max()), "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
