"""Soak test of a controller in closed loop: failed cycles and memory over many cycles.

Runs :mod:`optas.examples.measured_state_mpc` (point-mass MPC fed its measured state, velocity at
and just past its limit, a moving obstacle, goals alternating every 100 cycles) for ``--cycles``
cycles and reports failed cycles (with their statuses), goals reached, the resident memory after
a warm-up and at the end, and the solve time per cycle. Not part of the test suite (10⁵ cycles
take about 15 minutes with IPOPT).

    python benchmarks/soak_mpc.py [--cycles 100000] [--solver ipopt|ipopt-fast] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

import optas
from optas.examples import measured_state_mpc as mpc

WARMUP = 200  # cycles before the memory baseline: first-call allocations are not growth


def rss_mb() -> float:
    """Resident memory of this process (MB), from /proc."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


SOLVERS = {
    "ipopt": lambda opt: optas.CasADiSolver(opt).setup("ipopt"),
    "ipopt-fast": lambda opt: optas.CasADiSolver(opt).setup("ipopt", fast=True),
}


def main(argv=None) -> int:
    """Run the soak and print its report; exit code 1 when a cycle failed or memory grew by 5 MB or more."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=100_000)
    ap.add_argument("--solver", choices=sorted(SOLVERS), default="ipopt")
    ap.add_argument("--json", default=None, help="write the report here too")
    args = ap.parse_args(argv)

    solver = SOLVERS[args.solver](mpc.build_problem())
    marks = {}
    start = time.perf_counter()

    def progress(k: int) -> None:
        if k == WARMUP:
            marks["rss_after_warmup"] = rss_mb()
        if k % max(1, args.cycles // 20) == 0 or k == args.cycles:
            elapsed = time.perf_counter() - start
            print(f"  {k}/{args.cycles} cycles, {elapsed:.0f} s, RSS {rss_mb():.1f} MB", file=sys.stderr, flush=True)

    result = mpc.closed_loop(args.cycles, solver=solver, progress=progress)
    end_rss = rss_mb()
    base = marks.get("rss_after_warmup", end_rss)
    report = {
        "solver": args.solver, "cycles": args.cycles, "failed": len(result.failed),
        "failed_statuses": result.failed[:20], "goals_reached": result.goals_reached, "goals": result.goals,
        "min_clearance_m": result.min_clearance, "rss_after_warmup_mb": base, "rss_end_mb": end_rss,
        "rss_growth_mb": end_rss - base, "solve_ms_median": float(np.median(result.solve_ms)),
        "solve_ms_p99": float(np.percentile(result.solve_ms, 99)), "wall_s": time.perf_counter() - start,
    }
    print(f"soak ({args.solver}, {args.cycles} cycles): {report['failed']} failed cycles, "
          f"goals {report['goals_reached']}/{report['goals']}, min clearance {1e3 * report['min_clearance_m']:.1f} mm")
    print(f"  memory: {base:.1f} MB after {WARMUP} cycles → {end_rss:.1f} MB at the end "
          f"(growth {report['rss_growth_mb']:+.2f} MB)")
    print(f"  solve time per cycle: median {report['solve_ms_median']:.2f} ms, p99 {report['solve_ms_p99']:.2f} ms")
    for k, status in result.failed[:20]:
        print(f"  failed cycle {k}: {status}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0 if report["failed"] == 0 and report["rss_growth_mb"] < 5.0 else 1


if __name__ == "__main__":
    sys.exit(main())
