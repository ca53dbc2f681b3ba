"""Figure-of-eight IK tracking on the KUKA LWR (the paper's experiment 2).

Each control cycle solves, for the next joint configuration qF,

    min  ||qc - qF||^2   [ - sqrt(det(J(qF) J(qF)^T))   with --manip 1 ]
    s.t. (p_i(qc) + dt*Jp(qc) qd - pg_i)^2 <= tol^2     i = x, y, z
         (Ja(qc) qd)_i^2                  <= tol^2     i = x, y, z
         lower joint limit <= qF <= upper joint limit
    with qd = (qF - qc)/dt,

and warm starts from the previous solution.  The target moves along
pg(t) = p0 + 0.2*[0, sin t, sin(t/2)].  Timed per cycle, the whole cycle a
user waits for: the two reset calls, solve() and the solution read out as a
NumPy array.  ``--inputs dm``: the seed and parameters go in as ``optas.DM``,
as the published experiment writes them (the DMs are made before the clock
starts).  Between cycles the loop only keeps q and the target: the errors are
measured after the loop (a CasADi forward kinematics call between cycles made
the next cycle 15-20 us slower, and TracIK's harness, fig8_tracik.py, would
pay its own FK instead: every peer does the same between cycles).  Uses only
the public optas API.

    python benchmarks/cases/fig8_ik.py --solver slsqp --manip 0 --cycles 2000 --json out.json
"""

from __future__ import annotations

import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C  # noqa: E402


def target(p0, t):
    import numpy as np

    return np.asarray(p0).flatten() + 0.2 * np.array([0.0, math.sin(t), math.sin(0.5 * t)])


def build(args):
    """``(optas, robot, opt, solver, description, build_s, setup_s)`` of the fig-8 step."""
    import optas

    dt, tol = args.dt, args.tol
    t0 = time.perf_counter()
    robot = optas.RobotModel(urdf_filename=str(C.KUKA_URDF), time_derivs=[0])
    name = robot.get_name()
    ee = C.KUKA_EE
    builder = optas.OptimizationBuilder(T=1, robots=[robot])
    qc = builder.add_parameter("qc", robot.ndof)
    qF = builder.get_model_state(name, t=0)
    qd = (qF - qc) / dt
    pg = builder.add_parameter("pg", 3)
    Jp = robot.get_global_link_linear_jacobian(ee, qc)
    p = robot.get_global_link_position(ee, qc) + dt * Jp @ qd
    Ja = robot.get_global_link_angular_geometric_jacobian(ee, qc)
    va = Ja @ qd
    builder.add_cost_term("nominal", optas.sumsqr(qc - qF))
    if args.manip:
        Jg = robot.get_global_link_geometric_jacobian(ee, qF)
        builder.add_cost_term("manipulability", -optas.sqrt(optas.det(Jg @ Jg.T)))
    for i in range(3):
        builder.add_leq_inequality_constraint(f"achieve_pos_{i}", optas.sumsqr(p[i] - pg[i]), tol**2)
        builder.add_leq_inequality_constraint(f"no_ee_ang_vel_{i}", optas.sumsqr(va[i]), tol**2)
    lo = robot.lower_actuated_joint_limits
    up = robot.upper_actuated_joint_limits
    builder.add_leq_inequality_constraint("lower_qlim", lo, qF)
    builder.add_leq_inequality_constraint("upper_qlim", qF, up)
    opt = builder.build()
    t1 = time.perf_counter()
    solver, desc = C.make_solver(optas, opt, args.solver)
    t2 = time.perf_counter()
    return optas, robot, opt, solver, desc, t1 - t0, t2 - t1


def body(args):
    import numpy as np

    optas, robot, opt, solver, desc, build_s, setup_s = build(args)
    name, ee, dt = robot.get_name(), C.KUKA_EE, args.dt

    pos = robot.get_global_link_position_function(ee)
    rot = robot.get_global_link_rotation_function(ee)
    q = np.deg2rad(C.KUKA_Q0_DEG).reshape(-1, 1)
    p0 = np.asarray(pos(q)).flatten()
    R0 = np.asarray(rot(q))

    cycle_s, cpu_s, solved, iters, qs, targets = [], [], [], [], [], []
    for k in range(1, args.cycles + 1):
        pt = target(p0, k * dt)
        q_in, pt_in = (optas.DM(q), optas.DM(pt)) if args.inputs == "dm" else (q, pt)
        c = time.process_time()
        s = time.perf_counter()
        solver.reset_initial_seed({f"{name}/q/x": q_in})
        solver.reset_parameters({"pg": pt_in, "qc": q_in})
        solution = solver.solve()
        q = np.asarray(solution[f"{name}/q"]).reshape(-1, 1)
        e = time.perf_counter()
        cpu_s.append(time.process_time() - c)
        cycle_s.append(e - s)
        solved.append(bool(solver.did_solve()))
        iters.append(C.iterations(solver))
        qs.append(q)
        targets.append(pt)
    err, ang = [], []
    for q, pt in zip(qs, targets):
        err.append(float(np.linalg.norm(np.asarray(pos(q)).flatten() - pt)))
        Rd = R0.T @ np.asarray(rot(q))
        ang.append(float(math.acos(max(-1.0, min(1.0, (np.trace(Rd) - 1.0) / 2.0)))))
    out = {
        "solver_desc": desc,
        "problem_type": type(opt).__name__,
        "build_s": build_s,
        "setup_s": setup_s,
        "cycle_s": cycle_s,
        "cycle_cpu_s": cpu_s,
        "pos_err_m": err,
        "orient_drift_rad": ang,
        "solved": solved,
        "iterations": iters,
        "p0": p0.tolist(),
    }
    if args.save_q:
        out["q"] = [q.flatten().tolist() for q in qs]
    return out


def main(argv=None):
    p = C.base_parser(__doc__.splitlines()[0])
    p.add_argument("--solver", default="slsqp", choices=["slsqp", "ipopt", "sqpmethod", "fast"])
    p.add_argument("--manip", type=int, default=0, choices=[0, 1], help="add the manipulability cost")
    p.add_argument("--cycles", type=int, default=2000)
    p.add_argument("--dt", type=float, default=0.01)
    p.add_argument("--tol", type=float, default=1e-3)
    p.add_argument("--save-q", action="store_true", help="store every joint solution in the JSON")
    p.add_argument("--inputs", default="numpy", choices=["numpy", "dm"],
                   help="seed and parameters as NumPy arrays or as optas.DM (made before the clock)")
    args = p.parse_args(argv)
    case = f"fig8_ik/{args.solver}/manip{args.manip}" + ("/dm" if args.inputs == "dm" else "")
    return C.run_case(case, args, body)


if __name__ == "__main__":
    sys.exit(main())
