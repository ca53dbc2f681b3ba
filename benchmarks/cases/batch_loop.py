#!/usr/bin/env python3
"""Batch engines against the same work done by hand: a plain Python loop of reset_* + solve().

    python benchmarks/cases/batch_loop.py [--targets 4000] [--pairs 3] [--engines serial,threads] [--json out.json]

The pose IK of ``optas.examples.ik_dataset`` (KUKA LWR, sqpmethod over qrqp, fast path, compiled),
every entry from the middle of the joint ranges. Each engine row is ``--pairs`` interleaved
(loop, engine) pairs on the same entries; a pair's ratio is loop time / engine time (> 1: the
engine is faster), and the row reports the ratios of all pairs and their median. The loop is what a
user writes without the batch API: for each entry ``reset_parameters``, ``reset_initial_seed``,
``solve()``, the stacked answer read out. Every pair also checks parity: the engine's success flags
and answers equal the loop's (the answers to 1e-9).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=4000)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--engines", default="serial,threads")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    from optas.batch import make_engine
    from optas.examples import _common as C, ik_dataset as D

    urdf, ee = C.kuka_lwr()
    robot, opt = D.pose_ik_problem(urdf, ee)
    solver = D.make_solver(opt)
    targets = D.random_targets(robot, ee, args.targets, seed=7)
    lo, up = D.joint_limits(robot)
    seed = 0.5 * (lo + up)
    name = robot.get_name()
    label = f"{name}/q"
    n = args.targets
    entries = [{"p_target": targets["p_target"][i], "R_target": targets["R_target"][i]} for i in range(n)]

    def loop():
        x = np.empty((n, opt.nx))
        ok = np.zeros(n, dtype=bool)
        start = time.perf_counter()
        for i, entry in enumerate(entries):
            solver.reset_parameters(entry)
            solver.reset_initial_seed({label: seed})
            out = solver.solve()
            x[i] = np.asarray(out[label]).ravel()
            ok[i] = solver.did_solve()
        return time.perf_counter() - start, x, ok

    engines = {}
    for e in [e for e in args.engines.split(",") if e]:
        engines[e] = make_engine(e, solver)[0] if e != "serial" else "serial"
    solver.reset_initial_seed({label: seed})
    solver.solve_batch(entries[:64], engine="serial")  # warm: the map is built once per solver
    loop()
    rows = {}
    for e, engine in engines.items():
        if e != "serial":
            solver.solve_batch(entries[:256], engine=engine)  # warm: twins and pools built
        ratios = []
        for _ in range(args.pairs):
            t_loop, x_loop, ok_loop = loop()
            solver.reset_initial_seed({label: seed})
            start = time.perf_counter()
            result = solver.solve_batch(entries, engine=engine)
            t_engine = time.perf_counter() - start
            x_engine = result.stack(label).reshape(n, -1)
            same = bool(np.array_equal(result.success, ok_loop)) and bool(
                np.allclose(x_engine[ok_loop], x_loop[ok_loop][:, :x_engine.shape[1]], atol=1e-9))
            ratios.append(t_loop / t_engine)
            print(f"  {e}: loop {t_loop:.3f} s, engine {t_engine:.3f} s, ratio {t_loop / t_engine:.3f}, "
                  f"solved {int(ok_loop.sum())}/{n}, same answers {same}", file=sys.stderr, flush=True)
            if not same:
                print(f"  {e}: the engine's answers differ from the loop's", file=sys.stderr)
        rows[e] = {"ratios": ratios, "median": float(np.median(ratios)), "min": float(min(ratios))}
    for engine in engines.values():
        if not isinstance(engine, str):
            engine.close()
    print(f"batch engines against a loop of reset_* + solve(), {n} pose-IK entries, {args.pairs} interleaved pairs")
    print(f"{'engine':<10} {'loop / engine (each pair)':<34} {'median':>7}")
    for e, r in rows.items():
        print(f"{e:<10} {', '.join(f'{v:.3f}' for v in r['ratios']):<34} {r['median']:>7.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"case": "batch_loop", "status": "ok", "rows": rows, "n": n}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
