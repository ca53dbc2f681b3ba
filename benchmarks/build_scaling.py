"""Build-time scaling of a long-horizon KUKA LWR plan: time and peak memory vs T.

The problem (7-DoF arm, the KUKA LWR 4 optas ships, ``optas.robots.path("kuka_lwr")``,
overridable with ``OPTAS_BENCH_URDF``), for a horizon of ``T`` steps:

    min  Σ_t ‖p_ee(q_t) − pg_t‖² + w ‖dq‖²
    s.t. q_0 = qc, Euler integration q_{t+1} = q_t + dt·dq_t,
         joint position and velocity limits,
         the end-effector sphere outside a sphere obstacle at every step

Each T is built in a fresh subprocess, so the reported peak memory
(``ru_maxrss``, MiB, includes the interpreter and imports) belongs to that T
alone. "build" is the time from ``OptimizationBuilder(...)`` to the end of
``build()`` (the model is loaded beforehand, reported as "model"), as wall
time and as process CPU time ("cpu", less disturbed by other load); "terms" is
the part spent stating costs and constraints, "build()" the call itself. The
growth exponent k is the least-squares slope of log(build CPU time) against
log(T) (k ≈ 1: linear).

    .venv/bin/python benchmarks/build_scaling.py               # T = 50 100 200 400
    .venv/bin/python benchmarks/build_scaling.py --T 100 800   # other horizons
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def kuka_urdf() -> Path:
    """``$OPTAS_BENCH_URDF``, or the KUKA LWR 4 optas ships (``optas.robots``)."""
    if os.environ.get("OPTAS_BENCH_URDF"):
        return Path(os.environ["OPTAS_BENCH_URDF"])
    sys.path.insert(0, str(PROJECT_ROOT / "src"))
    from optas.robots import path

    return Path(path("kuka_lwr"))


EE_LINK = "end_effector_ball"


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports KiB


def build_once(T: int, dt: float = 0.05) -> dict:
    """Build the problem for horizon ``T`` in this process; return timings (s) and memory (MiB)."""
    sys.path.insert(0, str(PROJECT_ROOT / "src"))
    import optas

    rss_import = _maxrss_mb()
    t0 = time.perf_counter()
    robot = optas.RobotModel(urdf_filename=str(kuka_urdf()), time_derivs=[0, 1], name="kuka")
    t1 = time.perf_counter()
    c1 = time.process_time()
    builder = optas.OptimizationBuilder(T=T, robots=[robot])
    Q = builder.get_model_states("kuka")
    dQ = builder.get_model_states("kuka", time_deriv=1)
    qc = builder.add_parameter("qc", robot.ndof)
    pg = builder.add_parameter("pg", 3, T)
    builder.initial_configuration("kuka", qc)
    builder.integrate_model_states("kuka", time_deriv=1, dt=dt)
    builder.enforce_model_limits("kuka", time_deriv=0)
    builder.enforce_model_limits("kuka", time_deriv=1)
    obs = builder.add_parameter("obstacle_position", 3)
    r = builder.add_parameter("obstacle_radii")
    # One term and one constraint per time step, the way scripts usually state them.
    for t in range(T):
        p = robot.get_global_link_position(EE_LINK, Q[:, t])
        builder.add_cost_term(f"track_{t}", optas.sumsqr(p - pg[:, t]))
        builder.add_geq_inequality_constraint(f"obstacle_{t}", optas.sumsqr(p - obs), r**2)
    builder.add_cost_term("min_dq", 1e-3 * optas.sumsqr(dQ))
    t2 = time.perf_counter()
    opt = builder.build()
    t3 = time.perf_counter()
    c3 = time.process_time()
    return {"T": T, "nx": opt.nx, "ng": opt.ng, "type": type(opt).__name__,
            "model_s": t1 - t0, "terms_s": t2 - t1, "build_call_s": t3 - t2, "build_s": t3 - t1, "build_cpu_s": c3 - c1,
            "peak_mb": _maxrss_mb(), "import_mb": rss_import}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--T", type=int, nargs="+", default=[50, 100, 200, 400])
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)  # worker mode: build one T, print JSON
    args = ap.parse_args(argv)
    if args.one is not None:
        print(json.dumps(build_once(args.one)))
        return 0
    if not kuka_urdf().is_file():
        raise FileNotFoundError(f"robot description not found: {kuka_urdf()} (set OPTAS_BENCH_URDF)")
    rows = []
    print(f"{'T':>5} {'nx':>6} {'ng':>6} {'model s':>8} {'terms s':>8} {'build() s':>9} {'build s':>8} {'cpu s':>7} "
          f"{'peak MiB':>9}")
    for T in args.T:
        out = subprocess.run([sys.executable, __file__, "--one", str(T)], check=True, capture_output=True, text=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(f"{r['T']:>5} {r['nx']:>6} {r['ng']:>6} {r['model_s']:>8.3f} {r['terms_s']:>8.3f} "
              f"{r['build_call_s']:>9.3f} {r['build_s']:>8.3f} {r['build_cpu_s']:>7.3f} {r['peak_mb']:>9.1f}")
    if len(rows) >= 2:
        xs = [math.log(r["T"]) for r in rows]
        ys = [math.log(r["build_cpu_s"]) for r in rows]
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        k = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
        print(f"build CPU time ~ T^{k:.2f}  (problem type {rows[-1]['type']}, "
              f"import-only peak {rows[0]['import_mb']:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
