"""Arm MPC: the KUKA LWR tracks a moving figure of eight around a sphere obstacle, in closed loop.

Horizon T = 20 at dt = 0.05 s; states q and dq (``derivs_align=True``), both fixed at t = 0 to the
measured state; Euler integration; position and velocity limits; cost: end-effector distance to
the target at every step (10× on the last) plus 1e-3‖dq‖²; the end effector keeps out of a sphere
(radius 0.08 m) on the path at every step. Each cycle the previous plan, shifted by one step,
seeds the solve, and the plant moves to the plan's q₁, dq₁. Timed per cycle: the two reset calls,
solve() and reading the plan out as NumPy. The problem is that of ``optas demo arm_mpc``, written
again here with the published API only, so that this script runs under either package.

    python benchmarks/cases/arm_mpc.py --solver ipopt --cycles 200 --json out.json
"""

from __future__ import annotations

import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C  # noqa: E402

T, DT, R_OBS = 20, 0.05, 0.08


def figure_eight(t, c):
    return [c[0], c[1] + 0.15 * math.sin(2 * math.pi * t / 4), c[2] + 0.08 * math.sin(4 * math.pi * t / 4)]


def body(args):
    import numpy as np

    import optas

    t0 = time.perf_counter()
    robot = optas.RobotModel(urdf_filename=str(C.KUKA_URDF), time_derivs=[0, 1])
    name = robot.get_name()
    b = optas.OptimizationBuilder(T=T, robots=[robot], derivs_align=True)
    q0, dq0 = b.add_parameter("q0", robot.ndof), b.add_parameter("dq0", robot.ndof)
    target = b.add_parameter("target", 3, T)
    obs = b.add_parameter("obs", 3)
    b.initial_configuration(name, q0)
    b.initial_configuration(name, dq0, time_deriv=1)
    b.integrate_model_states(name, 1, dt=DT)
    b.enforce_model_limits(name, 0)
    b.enforce_model_limits(name, 1)
    Q, dQ = b.get_model_states(name), b.get_model_states(name, 1)
    P = robot.get_global_link_position_function(C.KUKA_EE, n=T)(Q)
    weights = optas.DM(np.r_[np.ones(T - 1), 10.0]).T
    b.add_cost_term("track", optas.sum2(optas.sum1((P - target) ** 2) * weights))
    b.add_cost_term("smooth", 1e-3 * optas.sumsqr(dQ))
    b.add_geq_inequality_constraint("obstacle", optas.sum1((P - optas.repmat(obs, 1, T)) ** 2), R_OBS ** 2)
    opt = b.build()
    t1 = time.perf_counter()
    solver, desc = C.make_solver(optas, opt, args.solver, case="arm_mpc")
    t2 = time.perf_counter()

    fk = robot.get_global_link_position_function(C.KUKA_EE)
    q = np.deg2rad(C.KUKA_Q0_DEG)
    dq = np.zeros(robot.ndof)
    c = np.asarray(fk(q)).ravel()
    obstacle = np.array(figure_eight(1.0, c))  # on the path
    Qp, dQp = np.tile(q[:, None], (1, T)), np.zeros((robot.ndof, T))
    cycle_s, cpu_s, solved, iters, err, clearance = [], [], [], [], [], []
    for k in range(args.cycles):
        t = k * DT
        tgt = np.array([figure_eight(t + DT * (i + 1), c) for i in range(T)]).T
        cpu = time.process_time()
        s = time.perf_counter()
        solver.reset_initial_seed({f"{name}/q/x": np.hstack([Qp[:, 1:], Qp[:, -1:]]),
                                   f"{name}/dq/x": np.hstack([dQp[:, 1:], dQp[:, -1:]])})
        solver.reset_parameters({"q0": q, "dq0": dq, "target": tgt, "obs": obstacle})
        sol = solver.solve()
        Qp, dQp = np.asarray(sol[f"{name}/q"]), np.asarray(sol[f"{name}/dq"])
        e = time.perf_counter()
        cpu_s.append(time.process_time() - cpu)
        cycle_s.append(e - s)
        solved.append(bool(solver.did_solve()))
        iters.append(C.iterations(solver))
        q, dq = Qp[:, 1].copy(), dQp[:, 1].copy()
        p = np.asarray(fk(q)).ravel()
        err.append(float(np.linalg.norm(p - np.array(figure_eight(t + DT, c)))))
        clearance.append(float(np.linalg.norm(p - obstacle) - R_OBS))
    return {"solver_desc": desc, "problem_type": type(opt).__name__, "build_s": t1 - t0, "setup_s": t2 - t1,
            "cycle_s": cycle_s, "cycle_cpu_s": cpu_s, "solved": solved, "iterations": iters,
            "pos_err_m": err, "clearance_m": clearance}


def main(argv=None):
    p = C.base_parser(__doc__.splitlines()[0])
    p.add_argument("--solver", default="ipopt", choices=["ipopt", "sqpmethod", "fast", "auto", "auto-rti"])
    p.add_argument("--cycles", type=int, default=200)
    args = p.parse_args(argv)
    return C.run_case(f"arm_mpc/{args.solver}", args, body)


if __name__ == "__main__":
    sys.exit(main())
