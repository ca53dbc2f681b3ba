"""fig-8 IK against TracIK in one process, interleaved: the paired comparison of issue 16, item 4.

Three trackers follow the fig-8 target of fig8_ik.py, each from the start
configuration with its own state: ours with NumPy seed and parameters, ours
with ``optas.DM`` ones (made before the clock, as the published experiment
writes them), and TracIK's direct call (quaternion computed once). They run
in blocks of ``--block`` cycles in turn, the order rotating per block, so
that this machine's drift (its speed changes by 2× from minute to minute)
falls on all three alike; the ratios are of medians over all cycles, and the
median of the per-block ratios beside them.

Timed per cycle, as a user waits for it: ours, the two reset calls, solve()
and the solution read out as NumPy; TracIK, its call and its answer as a NumPy
array. Where the work differs: TracIK solves the full 6-D pose to 1e-5, ours
the paper's formulation (position within a 1 mm box, no angular velocity).

    python benchmarks/cases/fig8_paired.py --manip 0 --cycles 2000 --json out.json
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C  # noqa: E402
import fig8_ik  # noqa: E402
import fig8_tracik  # noqa: E402


def body(args):
    import numpy as np

    optas, robot, opt, solver, desc, build_s, setup_s = fig8_ik.build(args)
    name, ee, dt = robot.get_name(), C.KUKA_EE, args.dt
    ik = fig8_tracik.make_tracik(args)
    from trac_ik.trac_ik import pytracik, quaternion_from_matrix

    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    pos = robot.get_global_link_position_function(ee)
    p0 = np.asarray(pos(q0)).flatten()
    _, R0 = ik.fk(q0)
    qw, qx, qy, qz = quaternion_from_matrix(R0)
    handle = ik._ik_solver

    def optas_step(state, dm):
        pt = fig8_ik.target(p0, state["k"] * dt)
        q = state["q"]
        q_in, pt_in = (optas.DM(q), optas.DM(pt)) if dm else (q, pt)
        c = time.process_time()
        solver.reset_initial_seed({f"{name}/q/x": q_in})
        solver.reset_parameters({"pg": pt_in, "qc": q_in})
        solution = solver.solve()
        q = np.asarray(solution[f"{name}/q"]).reshape(-1, 1)
        cpu = time.process_time() - c
        state["q"] = q
        return cpu, bool(solver.did_solve()), pt

    def tracik_step(state, _):
        pt = fig8_ik.target(p0, state["k"] * dt)
        q = state["q"]
        c = time.process_time()
        r = pytracik.ik(handle, q, pt[0], pt[1], pt[2], qx, qy, qz, qw)
        found = r[0] >= 0
        if found:
            q = np.asarray(r[1:], dtype=float)
        cpu = time.process_time() - c
        state["q"] = q
        return cpu, bool(found), pt

    trackers = {"ours": (optas_step, False), "ours_dm": (optas_step, True), "tracik": (tracik_step, None)}
    state = {k: {"k": 0, "q": q0.reshape(-1, 1) if k != "tracik" else q0.copy()} for k in trackers}
    cycle = {k: [] for k in trackers}
    solved = {k: [] for k in trackers}
    err = {k: [] for k in trackers}
    blocks = {k: [] for k in trackers}
    order = list(trackers)
    for b in range(max(1, args.cycles // args.block)):
        for key in order[b % 3:] + order[: b % 3]:
            step, dm = trackers[key]
            times = []
            for _ in range(args.block):
                state[key]["k"] += 1
                cpu, ok, pt = step(state[key], dm)
                times.append(cpu)
                solved[key].append(ok)
                q = state[key]["q"]
                p = np.asarray(ik.fk(np.ravel(q))[0]).ravel()
                err[key].append(float(np.linalg.norm(p - pt)))
            cycle[key] += times
            blocks[key].append(float(np.median(times)))
    med = {k: float(np.median(v)) for k, v in cycle.items()}
    per_block = {k: float(np.median(np.array(blocks[k]) / np.array(blocks["tracik"]))) for k in ("ours", "ours_dm")}
    return {
        "solver_desc": desc,
        "build_s": build_s,
        "setup_s": setup_s,
        "cycle_s": cycle["ours"],
        "cycle_cpu_s": cycle["ours"],
        "cycle_dm_s": cycle["ours_dm"],
        "cycle_tracik_s": cycle["tracik"],
        "solved": solved["ours"],
        "solved_dm": solved["ours_dm"],
        "solved_tracik": solved["tracik"],
        "pos_err_m": err["ours"],
        "pos_err_tracik_m": err["tracik"],
        "median_s": med,
        "ratio_to_tracik": {k: med[k] / med["tracik"] for k in ("ours", "ours_dm")},
        "ratio_to_tracik_per_block": per_block,
        "dm_extra_s": med["ours_dm"] - med["ours"],
        # each DM block runs beside a NumPy block of the same round: their difference leaves out the drift
        "dm_extra_per_block_s": float(np.median(np.array(blocks["ours_dm"]) - np.array(blocks["ours"]))),
    }


def main(argv=None):
    p = C.base_parser(__doc__.splitlines()[0])
    p.add_argument("--solver", default="fast", choices=["slsqp", "ipopt", "sqpmethod", "fast"])
    p.add_argument("--manip", type=int, default=0, choices=[0, 1])
    p.add_argument("--cycles", type=int, default=2000)
    p.add_argument("--block", type=int, default=50, help="cycles per tracker before the next one's turn")
    p.add_argument("--dt", type=float, default=0.01)
    p.add_argument("--tol", type=float, default=1e-3)
    p.add_argument("--timeout", type=float, default=0.005)
    p.add_argument("--epsilon", type=float, default=1e-5)
    args = p.parse_args(argv)
    return C.run_case(f"fig8_paired/{args.solver}/manip{args.manip}", args, body)


if __name__ == "__main__":
    sys.exit(main())
