"""Point-mass MPC loop: a planar point mass, horizon T, moving goal and obstacle.

The point mass (a 2-D TaskModel with position and velocity) replans every
control cycle over T steps of dt:

    min  sum_t ||y_t - goal||^2 + w * ||dy||^2
    s.t. y_0 = y_now, Euler integration, position and velocity limits,
         ||y_t - obs||^2 >= (r_obs + r_pm)^2 at every step

The goal moves on a circle and the obstacle oscillates across the line to it
(both are parameters reset every cycle); the first planned velocity is
applied, the state moves, and the previous plan seeds the next solve.  Timed
per cycle around the two reset calls plus solve().

    python benchmarks/cases/mpc_point_mass.py --solver ipopt --cycles 300 --json out.json
"""

from __future__ import annotations

import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C  # noqa: E402

R_PM = 0.05
R_OBS = 0.2


def goal_at(t):
    return [1.0 * math.cos(0.3 * t), 1.0 * math.sin(0.3 * t)]


def obstacle_at(t):
    return [0.5 * math.cos(0.3 * t) + 0.15 * math.sin(1.1 * t), 0.5 * math.sin(0.3 * t)]


def body(args):
    import numpy as np

    import optas

    T, dt = args.T, args.dt
    t0 = time.perf_counter()
    name = "point_mass"
    pm = optas.TaskModel(
        name,
        2,
        time_derivs=[0, 1],
        dlim={0: ([-1.5, -1.5], [1.5, 1.5]), 1: ([-1.0, -1.0], [1.0, 1.0])},
    )
    builder = optas.OptimizationBuilder(T=T, tasks=[pm], derivs_align=True)
    Y = builder.get_model_states(name)
    dY = builder.get_model_states(name, time_deriv=1)
    init = builder.add_parameter("init", 2)
    goal = builder.add_parameter("goal", 2)
    obs = builder.add_parameter("obs", 2)
    builder.add_equality_constraint("initial_state", Y[:, 0], init)
    builder.integrate_model_states(name, time_deriv=1, dt=dt)
    builder.enforce_model_limits(name, time_deriv=0)
    builder.enforce_model_limits(name, time_deriv=1)
    for t in range(T):
        builder.add_cost_term(f"goal_{t}", optas.sumsqr(Y[:, t] - goal))
        builder.add_geq_inequality_constraint(
            f"obs_{t}", optas.sumsqr(Y[:, t] - obs), (R_OBS + R_PM) ** 2
        )
    builder.add_cost_term("min_dy", args.w_dy * optas.sumsqr(dY))
    opt = builder.build()
    t1 = time.perf_counter()
    solver, desc = C.make_solver(optas, opt, args.solver, case="mpc")
    t2 = time.perf_counter()

    y = np.array([-1.0, 0.0])
    Yprev = np.tile(y[:, None], (1, T))
    dYprev = np.zeros((2, T))
    cycle_s, cpu_s, solved, iters, goal_dist, clearance = [], [], [], [], [], []
    for k in range(args.cycles):
        t = k * dt
        g, o = goal_at(t), obstacle_at(t)
        c = time.process_time()
        s = time.perf_counter()
        solver.reset_initial_seed({f"{name}/y/x": Yprev, f"{name}/dy/x": dYprev})
        solver.reset_parameters({"init": y, "goal": g, "obs": o})
        solution = solver.solve()
        e = time.perf_counter()
        cpu_s.append(time.process_time() - c)
        cycle_s.append(e - s)
        solved.append(bool(solver.did_solve()))
        iters.append(C.iterations(solver))
        Yprev = np.asarray(solution[f"{name}/y"])
        dYprev = np.asarray(solution[f"{name}/dy"])
        y = y + dt * dYprev[:, 0]
        goal_dist.append(float(np.linalg.norm(y - g)))
        clearance.append(float(np.linalg.norm(y - np.asarray(obstacle_at(t + dt))) - R_OBS - R_PM))
    return {
        "solver_desc": desc,
        "problem_type": type(opt).__name__,
        "build_s": t1 - t0,
        "setup_s": t2 - t1,
        "cycle_s": cycle_s,
        "cycle_cpu_s": cpu_s,
        "solved": solved,
        "iterations": iters,
        "goal_dist_m": goal_dist,
        "clearance_m": clearance,
    }


def main(argv=None):
    p = C.base_parser(__doc__.splitlines()[0])
    p.add_argument("--solver", default="ipopt", choices=["ipopt", "slsqp", "sqpmethod", "fast"])
    p.add_argument("--T", type=int, default=20)
    p.add_argument("--dt", type=float, default=0.1)
    p.add_argument("--w-dy", type=float, default=0.01)
    p.add_argument("--cycles", type=int, default=300)
    args = p.parse_args(argv)
    return C.run_case(f"mpc_point_mass/{args.solver}", args, body)


if __name__ == "__main__":
    sys.exit(main())
