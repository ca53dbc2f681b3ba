"""Arm MPC real-time iterations, HPIPM against qrqp, in one process, interleaved (issue 16, item 2).

Two controllers of the arm MPC of ``arm_mpc.py`` run the same closed loop, each with its own
plant and plan: one SQP step per cycle with ``setup("auto", real_time_iterations=1)`` (its QP over
HPIPM, in step order) and the same step over qrqp (eigen-reflect convexification, compiled fast
path), the real-time iteration before HPIPM. They take turns in blocks of ``--block`` cycles, the
order alternating, so that this machine's drift (its speed changes by up to 2× from minute to
minute) falls on both alike. Timed per cycle as in ``arm_mpc.py``: the two reset calls, solve()
and the plan read out as NumPy.

    python benchmarks/cases/arm_mpc_paired.py --cycles 300 --json out.json
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C  # noqa: E402
import arm_mpc  # noqa: E402

#: the real-time iteration over qrqp, as setup("auto", real_time_iterations=1) took it before HPIPM
QRQP_STEP = {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect"}


def body(args):
    import numpy as np

    import optas

    robot, name, opt, build_s = arm_mpc.build(optas)
    t0 = time.perf_counter()
    auto, desc = C.make_solver(optas, opt, "auto-rti", case="arm_mpc")
    setup_s = time.perf_counter() - t0
    qrqp = optas.CasADiSolver(opt).setup("sqpmethod", QRQP_STEP, fast=True, compile=True, real_time_iterations=1)
    loops = {"hpipm": arm_mpc.Controller(robot, name, auto), "qrqp": arm_mpc.Controller(robot, name, qrqp)}
    order = list(loops)
    block = max(1, min(args.block, args.cycles))
    for b in range(max(1, args.cycles // block)):
        for key in (order if b % 2 == 0 else order[::-1]):
            for _ in range(block):
                loops[key].step()
    times = {k: np.array(loop.record["cycle_cpu_s"]) for k, loop in loops.items()}
    out = {"solver_desc": f"{desc}; paired with qrqp's step", "build_s": build_s, "setup_s": setup_s,
           **loops["hpipm"].record,
           "qrqp": {"solver_desc": repr(qrqp).splitlines()[0], **loops["qrqp"].record},
           "median_s": {k: float(np.median(v)) for k, v in times.items()},
           "p99_s": {k: float(np.percentile(v, 99)) for k, v in times.items()}}
    return out


def main(argv=None):
    p = C.base_parser(__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=300)
    p.add_argument("--block", type=int, default=50, help="cycles per controller before the other's turn")
    args = p.parse_args(argv)
    return C.run_case("arm_mpc_paired", args, body)


if __name__ == "__main__":
    sys.exit(main())
