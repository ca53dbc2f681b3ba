"""Figure-of-eight tracking with TracIK (pytracik), the paper's baseline.

Same arm, start configuration, target path and cycle count as fig8_ik.py,
but TracIK solves the full 6-D pose: each target position with the initial
end-effector orientation, seeded with the previous solution.  Timed per
cycle around ``ik.ik(...)``.  Needs ``pip install pytracik``; does not use
optas at all.

pytracik 0.0.3 reads every joint limit of this URDF as [0, 0]; the case sets
the limits from the URDF's <limit> tags through TracIK's own
``joint_limits`` setter before solving.

    python benchmarks/cases/fig8_tracik.py --cycles 2000 --json out.json
"""

from __future__ import annotations

import math
import os
import sys
import time
import xml.etree.ElementTree as ET

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C  # noqa: E402


def chain_limits(urdf_path, base, tip):
    """Lower/upper limits of the movable joints from ``base`` to ``tip``."""
    root = ET.parse(urdf_path).getroot()
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    joints = []
    link = tip
    while link != base:
        j = by_child[link]
        joints.append(j)
        link = j.find("parent").get("link")
    lo, up = [], []
    for j in reversed(joints):
        if j.get("type") in ("revolute", "prismatic"):
            lim = j.find("limit")
            lo.append(float(lim.get("lower")))
            up.append(float(lim.get("upper")))
        elif j.get("type") == "continuous":
            lo.append(-math.pi * 1e3)
            up.append(math.pi * 1e3)
    return lo, up


def make_tracik(args):
    """TracIK on the KUKA chain with the URDF's limits (see the module docstring)."""
    import numpy as np

    try:
        from trac_ik import TracIK
    except ImportError as e:
        raise C.NotAvailable(f"pytracik is not installed ({e}); pip install pytracik") from e
    ik = TracIK(
        base_link_name=C.KUKA_BASE,
        tip_link_name=C.KUKA_EE,
        urdf_path=str(C.KUKA_URDF),
        timeout=args.timeout,
        epsilon=args.epsilon,
    )
    lo, up = chain_limits(str(C.KUKA_URDF), C.KUKA_BASE, C.KUKA_EE)
    ik.joint_limits = (np.array(lo), np.array(up))
    return ik


def body(args):
    import numpy as np

    t0 = time.perf_counter()
    ik = make_tracik(args)
    t1 = time.perf_counter()

    dt = args.dt
    q = np.deg2rad(C.KUKA_Q0_DEG)
    p0, R0 = ik.fk(q)
    # TracIK's fastest API: the direct call, with the (constant) target orientation's quaternion
    # computed once; ik.ik(...) would recompute it from R0 on every call.
    from trac_ik.trac_ik import pytracik, quaternion_from_matrix

    qw, qx, qy, qz = quaternion_from_matrix(R0)
    handle = ik._ik_solver
    cycle_s, cpu_s, solved, qs, targets = [], [], [], [], []
    for k in range(1, args.cycles + 1):
        t = k * dt
        pt = p0 + 0.2 * np.array([0.0, math.sin(t), math.sin(0.5 * t)])
        c = time.process_time()
        s = time.perf_counter()
        r = pytracik.ik(handle, q, pt[0], pt[1], pt[2], qx, qy, qz, qw)
        found = r[0] >= 0
        if found:
            q = np.asarray(r[1:], dtype=float)
        e = time.perf_counter()
        cpu_s.append(time.process_time() - c)
        cycle_s.append(e - s)
        solved.append(bool(found))
        qs.append(q)
        targets.append(pt)
    err, ang = [], []
    for q, pt in zip(qs, targets):  # measured after the loop, as fig8_ik.py does
        p, R = ik.fk(q)
        err.append(float(np.linalg.norm(p - pt)))
        ang.append(float(math.acos(max(-1.0, min(1.0, (np.trace(R0.T @ R) - 1.0) / 2.0)))))
    return {
        "solver_desc": f"TracIK Speed timeout={args.timeout} eps={args.epsilon} (direct call, quaternion once)",
        "build_s": t1 - t0,
        "setup_s": 0.0,
        "cycle_s": cycle_s,
        "cycle_cpu_s": cpu_s,
        "pos_err_m": err,
        "orient_drift_rad": ang,
        "solved": solved,
        "p0": list(map(float, p0)),
    }


def main(argv=None):
    p = C.base_parser(__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=2000)
    p.add_argument("--dt", type=float, default=0.01)
    p.add_argument("--timeout", type=float, default=0.005)
    p.add_argument("--epsilon", type=float, default=1e-5)
    args = p.parse_args(argv)
    return C.run_case("fig8_ik/tracik", args, body)


if __name__ == "__main__":
    sys.exit(main())
