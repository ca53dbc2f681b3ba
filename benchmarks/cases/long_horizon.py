"""Long-horizon trajectory optimisation on the KUKA LWR: build/setup/solve cost vs T.

A T-step plan with joint positions q_0..q_{T-1} and velocities dq (Euler
integration q_{t+1} = q_t + dt*dq_t), from the start configuration qc:

    min  sum_t ||p(q_t) - pg_t||^2 + w * ||dq||^2
    s.t. q_0 = qc, Euler integration, joint position and velocity limits,
         ||p(q_t) - o||^2 >= r^2 at every step t  (a sphere obstacle)

pg_t is one lap of the figure of eight; the obstacle sits on the path, so its
constraint is active.  Everything is written with the public optas API the
way a user would write it (one forward-kinematics call per time step).

Reported: build time (RobotModel + OptimizationBuilder + terms + build()),
setup time (solver construction + setup), solve time (reset calls + solve()),
iterations, did_solve, the objective's tracking error, and peak memory
(ru_maxrss of this process, which includes the interpreter and imports; the
value right after imports is reported too).

    python benchmarks/cases/long_horizon.py --T 100 --solver ipopt --json out.json
"""

from __future__ import annotations

import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C  # noqa: E402


def body(args):
    import numpy as np

    import optas

    rss_after_import = C.maxrss_mb()
    T, dt = args.T, args.dt
    ee = C.KUKA_EE

    c0, t0 = time.process_time(), time.perf_counter()
    robot = optas.RobotModel(urdf_filename=str(C.KUKA_URDF), time_derivs=[0, 1])
    name = robot.get_name()
    builder = optas.OptimizationBuilder(T=T, robots=[robot])
    Q = builder.get_model_states(name)
    dQ = builder.get_model_states(name, time_deriv=1)
    qc = builder.add_parameter("qc", robot.ndof)
    pg = builder.add_parameter("pg", 3, T)
    o = builder.add_parameter("o", 3)
    r = builder.add_parameter("r")
    builder.add_equality_constraint("init", Q[:, 0], qc)
    builder.integrate_model_states(name, time_deriv=1, dt=dt)
    builder.enforce_model_limits(name, time_deriv=0)
    builder.enforce_model_limits(name, time_deriv=1)
    for t in range(T):
        p = robot.get_global_link_position(ee, Q[:, t])
        builder.add_cost_term(f"track_{t}", optas.sumsqr(p - pg[:, t]))
        builder.add_geq_inequality_constraint(f"obstacle_{t}", optas.sumsqr(p - o), r**2)
    builder.add_cost_term("min_dq", args.w_dq * optas.sumsqr(dQ))
    opt = builder.build()
    c1, t1 = time.process_time(), time.perf_counter()
    rss_after_build = C.maxrss_mb()
    solver, desc = C.make_solver(optas, opt, args.solver, {"ipopt.max_iter": args.max_iter})
    c2, t2 = time.process_time(), time.perf_counter()
    rss_after_setup = C.maxrss_mb()

    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    pos = robot.get_global_link_position_function(ee)
    p0 = np.asarray(pos(q0)).flatten()
    s = np.sin(np.linspace(0.0, 2.0 * math.pi, T))
    PG = p0[:, None] + 0.2 * np.vstack([np.zeros(T), s, 0.5 * s])
    centre = p0 + 0.2 * np.array([0.0, math.sin(math.pi / 4), 0.5 * math.sin(math.pi / 4)])
    centre = centre + np.array([0.04, 0.0, 0.0])
    radius = 0.06

    c3, t3 = time.process_time(), time.perf_counter()
    solver.reset_initial_seed({f"{name}/q/x": np.tile(q0[:, None], (1, T))})
    solver.reset_parameters({"qc": q0, "pg": PG, "o": centre, "r": radius})
    solution = solver.solve()
    c4, t4 = time.process_time(), time.perf_counter()
    Qs = np.asarray(solution[f"{name}/q"])
    dQs = np.asarray(solution[f"{name}/dq"])
    P = np.hstack([np.asarray(pos(Qs[:, t])).reshape(3, 1) for t in range(T)])
    track = np.linalg.norm(P - PG, axis=0)
    # the objective at the answer, computed here (the same formula in either package)
    cost = float(np.sum(track ** 2) + args.w_dq * np.sum(dQs ** 2))
    clearance = np.linalg.norm(P - centre[:, None], axis=0) - radius
    return {
        "solver_desc": desc,
        "problem_type": type(opt).__name__,
        "nx": int(opt.nx),
        "build_s": t1 - t0,
        "setup_s": t2 - t1,
        "solve_s": t4 - t3,
        "build_cpu_s": c1 - c0,
        "setup_cpu_s": c2 - c1,
        "solve_cpu_s": c4 - c3,
        "iterations": C.iterations(solver),
        "did_solve": bool(solver.did_solve()),
        "cost": cost,
        "track_err_mean_m": float(track.mean()),
        "track_err_max_m": float(track.max()),
        "min_clearance_m": float(clearance.min()),
        "rss_after_import_mb": rss_after_import,
        "rss_after_build_mb": rss_after_build,
        "rss_after_setup_mb": rss_after_setup,
        "peak_rss_mb": C.maxrss_mb(),
    }


def main(argv=None):
    p = C.base_parser(__doc__.splitlines()[0])
    p.add_argument("--T", type=int, default=100)
    p.add_argument("--dt", type=float, default=0.1)
    p.add_argument("--w-dq", type=float, default=1e-3)
    p.add_argument("--max-iter", type=int, default=500)
    p.add_argument("--solver", default="ipopt",
                   choices=["ipopt", "slsqp", "sqpmethod", "fast", "ipopt-compiled", "fatrop", "fatrop-compiled"])
    args = p.parse_args(argv)
    return C.run_case(f"long_horizon/{args.solver}/T{args.T}", args, body)


if __name__ == "__main__":
    sys.exit(main())
