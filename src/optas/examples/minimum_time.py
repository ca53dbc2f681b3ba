"""A minimum-time plan: the time steps themselves are decision variables (``optimize_time=True``).

A point mass with bounded acceleration goes from rest to rest over a distance
``d``. ``builder.get_dt()`` returns the ``T − 1`` optimised time steps (kept
positive by the builder); ``integrate_model_states`` uses them when no ``dt``
is given; the cost is their sum, the duration. The answer is checked against
the analytic bang-bang optimum ``2·sqrt(d / a_max)``.

    python -m optas.examples.minimum_time [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "minimum_time"
DISTANCE, AMAX = 1.0, 2.0  # m, m/s²


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Solve; return the optimal duration (s), the analytic one and the boundary-condition errors."""
    T = 20 if quick else 40
    pm = optas.TaskModel("point_mass", 1, time_derivs=[0, 1, 2], dlim={2: [-AMAX, AMAX]})
    builder = optas.OptimizationBuilder(T=T, tasks=pm, optimize_time=True)
    dt = builder.get_dt()
    builder.add_cost_term("duration", optas.sum1(dt))
    # Equal steps keep the grid even (and the problem well posed); their common size is still free.
    builder.add_equality_constraint("uniform_steps", dt[1:], optas.repmat(dt[0], T - 2, 1))
    builder.integrate_model_states("point_mass", time_deriv=1)
    builder.integrate_model_states("point_mass", time_deriv=2)
    builder.initial_configuration("point_mass", 0.0)
    builder.initial_configuration("point_mass", 0.0, time_deriv=1)
    builder.fix_configuration("point_mass", DISTANCE, t=-1)
    builder.fix_configuration("point_mass", 0.0, time_deriv=1, t=-1)
    builder.enforce_model_limits("point_mass", time_deriv=2)
    solver = optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet())
    guess = 2.0 * 2 * np.sqrt(DISTANCE / AMAX) / (T - 1)  # twice the optimum: feasible-ish, not the answer
    solver.reset_initial_seed({"dt": np.full(T - 1, guess),
                               "point_mass/y": np.linspace(0.0, DISTANCE, T)[None, :]})
    sol = solver.solve()
    steps = np.asarray(sol["dt"]).flatten()
    y, dy, ddy = (np.asarray(sol[k]).flatten() for k in ("point_mass/y", "point_mass/dy", "point_mass/ddy"))
    duration, analytic = float(steps.sum()), 2.0 * np.sqrt(DISTANCE / AMAX)

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    fig, ax = plt.subplots(3, 1, figsize=(6, 6), sharex=True)
    ax[0].plot(t, y, "o-", ms=3), ax[0].set_ylabel("y [m]")
    ax[1].plot(t[:-1], dy, "o-", ms=3), ax[1].set_ylabel("dy [m/s]")
    ax[2].step(t[:-2], ddy, where="post"), ax[2].set_ylabel("ddy [m/s²]")
    for a_lim in (-AMAX, AMAX):
        ax[2].axhline(a_lim, color="r", ls=":")
    ax[2].set_xlabel(f"t [s]  (optimal {duration:.3f} s, analytic {analytic:.3f} s)")
    files = [C.save(fig, outdir / "minimum_time.png", gui)]
    return {"solved": solver.did_solve(), "duration_s": duration, "analytic_s": float(analytic),
            "final_position_error_m": float(abs(y[-1] - DISTANCE)), "final_speed": float(abs(dy[-1])),
            "max_accel": float(np.abs(ddy).max()), "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
