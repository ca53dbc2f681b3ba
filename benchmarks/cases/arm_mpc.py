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


def build(optas) -> tuple:
    """``(robot, name, opt, build_s)``: the arm MPC problem, written with the published API only."""
    import numpy as np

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
    return robot, name, b.build(), time.perf_counter() - t0


class Controller:
    """One closed loop: the plant starts at the case's start configuration, each :meth:`step` is one
    control cycle (the shifted previous plan as seed, the plant moved to the plan's q₁, dq₁), and the
    per-cycle records accumulate in :attr:`record` (the case's JSON fields)."""

    def __init__(self, robot, name: str, solver):
        import numpy as np

        self.name, self.solver = name, solver
        self.fk = robot.get_global_link_position_function(C.KUKA_EE)
        self.q = np.deg2rad(C.KUKA_Q0_DEG)
        self.dq = np.zeros(robot.ndof)
        self.c = np.asarray(self.fk(self.q)).ravel()
        self.obstacle = np.array(figure_eight(1.0, self.c))  # on the path
        self.Qp, self.dQp = np.tile(self.q[:, None], (1, T)), np.zeros((robot.ndof, T))
        self.k = 0
        self.record = {key: [] for key in ("cycle_s", "cycle_cpu_s", "solved", "iterations", "pos_err_m",
                                          "clearance_m")}

    def step(self) -> None:
        import numpy as np

        name, solver, c = self.name, self.solver, self.c
        t = self.k * DT
        tgt = np.array([figure_eight(t + DT * (i + 1), c) for i in range(T)]).T
        cpu = time.process_time()
        s = time.perf_counter()
        solver.reset_initial_seed({f"{name}/q/x": np.hstack([self.Qp[:, 1:], self.Qp[:, -1:]]),
                                   f"{name}/dq/x": np.hstack([self.dQp[:, 1:], self.dQp[:, -1:]])})
        solver.reset_parameters({"q0": self.q, "dq0": self.dq, "target": tgt, "obs": self.obstacle})
        sol = solver.solve()
        self.Qp, self.dQp = np.asarray(sol[f"{name}/q"]), np.asarray(sol[f"{name}/dq"])
        e = time.perf_counter()
        r = self.record
        r["cycle_cpu_s"].append(time.process_time() - cpu)
        r["cycle_s"].append(e - s)
        r["solved"].append(bool(solver.did_solve()))
        r["iterations"].append(C.iterations(solver))
        self.q, self.dq = self.Qp[:, 1].copy(), self.dQp[:, 1].copy()
        p = np.asarray(self.fk(self.q)).ravel()
        r["pos_err_m"].append(float(np.linalg.norm(p - np.array(figure_eight(t + DT, c)))))
        r["clearance_m"].append(float(np.linalg.norm(p - self.obstacle) - R_OBS))
        self.k += 1


def body(args):
    import optas

    robot, name, opt, build_s = build(optas)
    t1 = time.perf_counter()
    solver, desc = C.make_solver(optas, opt, args.solver, case="arm_mpc")
    setup_s = time.perf_counter() - t1
    loop = Controller(robot, name, solver)
    for _ in range(args.cycles):
        loop.step()
    return {"solver_desc": desc, "problem_type": type(opt).__name__, "build_s": build_s, "setup_s": setup_s,
            **loop.record}


def main(argv=None):
    p = C.base_parser(__doc__.splitlines()[0])
    p.add_argument("--solver", default="ipopt", choices=["ipopt", "sqpmethod", "fast", "auto", "auto-rti"])
    p.add_argument("--cycles", type=int, default=200)
    args = p.parse_args(argv)
    return C.run_case(f"arm_mpc/{args.solver}", args, body)


if __name__ == "__main__":
    sys.exit(main())
