"""Batch pose IK: solves per second per engine and chunk size, beside TracIK on the same targets.

The problem is optas.examples.ik_dataset's (KUKA LWR, cost 100‖p − p*‖² + 10‖R − R*‖²_F, joint
limits, sqpmethod over qrqp with eigen-reflect convexification, the fast path with compiled
derivatives), every entry from the middle of the joint ranges. Measured in one run:

* the raw native map (CasADi's serial map over the native batch function: one call, no Python per
  entry) and the serial engine against it; CasADi's own thread map over the same function (one
  call, 2 threads) beside the threads engine;
* threads (a thread per core, whole chunks each), processes (loky), Ray and Dask (actors) with
  1 and 2 warm workers, per chunk size, with the solver builds per worker; each row's ratio to
  serial is the median of ``--pairs`` runs, each against a serial run just before it (this
  machine's speed drifts by 20-50 % within a run);
* the per-task overhead of each engine (tasks of one trivial entry);
* TracIK on the same targets, one core, called directly (quaternions computed before the clock);
* a multi-start data set (entries count as solved only when the pose is reached).

Success is one criterion for all in the throughput rows: did_solve() for optas, a solution found
for TracIK; the data-set row and TracIK's "reached" use the same pose tolerance (1e-5 m, 1e-4).

    python benchmarks/cases/batch_ik.py [--targets 4000] [--quick] [--json out.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

import numpy as np


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def _identity(x):
    return x


def _raw_calls(label: str, engine):
    """``(submit(i) → handle, finished(handles) → handles, result(handle))`` of the engine's own API."""
    if label == "processes":
        from concurrent.futures import FIRST_COMPLETED, wait

        pool = engine._pool()
        return (lambda i: pool.submit(_identity, i)), (lambda hs: wait(hs, return_when=FIRST_COMPLETED)[0]), \
            (lambda f: f.result())
    if label == "ray":
        import ray

        # an actor call, as the engine makes them (the engine's actors hold every CPU)
        echoes = [ray.remote(num_cpus=0)(_Echo).remote() for _ in range(engine.workers)]
        ray_calls = iter(range(10 ** 9))
        return (lambda i: echoes[next(ray_calls) % len(echoes)].echo.remote(i)), \
            (lambda hs: ray.wait(list(hs), num_returns=1)[0]), ray.get
    # Dask: an actor call, as the engine makes them (a task through the scheduler costs several times more)
    client = engine.client
    actors = [client.submit(_Echo, actor=True, workers=[w], pure=False).result() for w in client.nthreads()]
    calls = iter(range(10 ** 9))
    return (lambda i: actors[next(calls) % len(actors)].echo(i)), engine._wait, engine._outcomes.pop


class _Echo:
    """An actor that answers at once (the engine's own round trip)."""

    def echo(self, x):
        return x


def _raw_round_trip(label: str, engine, tasks: int) -> float:
    """Seconds per task of the engine's own call of a trivial function, with ``2 × workers`` in flight
    as the engines keep them (the floor under optas's per-task overhead on this machine)."""
    submit, finished, result = _raw_calls(label, engine)
    start, pending, n = time.perf_counter(), set(), 0
    while n < tasks or pending:
        while n < tasks and len(pending) < 2 * engine.workers:
            pending.add(submit(n))
            n += 1
        for f in finished(pending):
            result(f)
            pending.discard(f)
    return (time.perf_counter() - start) / tasks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=4000)
    ap.add_argument("--quick", action="store_true", help="400 targets, fewer chunk sizes, no Ray/Dask")
    ap.add_argument("--multistart", type=int, default=6)
    ap.add_argument("--pairs", type=int, default=3,
                    help="serial/engine runs, alternating, per engine row (the ratio is their median)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    n = 400 if args.quick else args.targets

    import optas
    import optas.batch
    from optas.batch.native import NativeBatch
    from optas.examples import _common as C, ik_dataset as D

    urdf, ee = C.kuka_lwr()
    robot, opt = D.pose_ik_problem(urdf, ee)
    solver = D.make_solver(opt)
    name = robot.get_name()
    data = D.random_targets(robot, ee, n, seed=2)
    lo, up = (np.asarray(v, dtype=float).ravel() for v in (robot.lower_actuated_joint_limits,
                                                           robot.upper_actuated_joint_limits))
    seed_q = 0.5 * (lo + up)
    seeds = {f"{name}/q": np.tile(seed_q, (n, 1))}
    rows, report = [], {"targets": n, "cores": os.cpu_count()}

    from optas.batch import inputs

    P = inputs.stack(solver, data, n, parameters=True)
    X0 = inputs.stack(solver, seeds, n, parameters=False)
    raw = NativeBatch(solver, 1, parallelization="serial")
    raw.solve(X0[:8], P[:8])  # first call builds the map
    raw_threads = NativeBatch(solver, 2, parallelization="thread")
    raw_threads.solve(X0[:8], P[:8])
    # The raw map and the serial engine, interleaved three times (this machine's speed drifts by
    # 10 % from run to run): the medians are compared.
    t_raws, t_serials, t_agains, t_raw_threads = [], [], [], []

    def solve_rejected_alone(rejected):
        # what the engines add to the raw map: each entry it rejects solved again through solve()'s own
        # path after the generated loop (for the plugin's words and verdict)
        with raw.retrying():
            for i in rejected:
                solver._p[:], solver._x0[:] = P[i], X0[i]
                solver._solve_once()

    for _ in range(3):
        (confirmed, _, _, _), t = timed(lambda: raw.solve(X0, P))
        t_raws.append(t)
        rejected = np.flatnonzero(~confirmed)
        _, t = timed(functools.partial(solve_rejected_alone, rejected))
        t_agains.append(t)
        serial, t = timed(lambda: solver.solve_batch(data, seeds, engine="serial", chunk_size=256))
        t_serials.append(t)
        _, t = timed(lambda: raw_threads.solve(X0, P))
        t_raw_threads.append(t)
    t_raw, t_serial = float(np.median(t_raws)), float(np.median(t_serials))
    t_same = t_raw + float(np.median(t_agains))
    report["serial_vs_raw_plus_rejected"] = t_same / t_serial
    report["rejected_by_raw_map"] = int((~confirmed).sum())
    rows.append(("raw native map (one serial call)", n / t_raw, confirmed.mean(), "—"))
    rows.append(("serial engine", n / t_serial, serial.solved_fraction, serial.stats["builds_per_worker"]))
    t_raw_thread = float(np.median(t_raw_threads))
    rows.append(("raw native thread map ×2 (one call)", n / t_raw_thread, confirmed.mean(), "—"))
    report["raw_thread_map_per_s"] = n / t_raw_thread
    report["raw_native_per_s"] = n / t_raw
    report["serial engine"] = {"per_s": n / t_serial, "solved": serial.solved_fraction}
    report["serial_vs_raw"] = t_raw / t_serial

    def engine_row(label, engine, chunk=None, **kw):
        # The serial engine and this one alternate --pairs times: this machine's speed drifts by 20-50 %
        # within a run, so the ratio is the median of each engine run against the serial run next to it.
        times, ratios, builds = [], [], None
        for _ in range(max(1, args.pairs)):
            _, t_next = timed(lambda: solver.solve_batch(data, seeds, engine="serial", chunk_size=256))
            r, t = timed(lambda: solver.solve_batch(data, seeds, engine=engine, chunk_size=chunk, **kw))
            builds = r.stats["builds_per_worker"] if builds is None else builds  # the first run's builds
            times.append(t)
            ratios.append(t_next / t)
        t = float(np.median(times))
        rows.append((label, n / t, r.solved_fraction, builds))
        report[label] = {"per_s": n / t, "solved": r.solved_fraction, "builds": builds,
                         "retries": r.stats["retries"], "chunks": r.stats["chunks"],
                         "vs_serial_paired": float(np.median(ratios)), "vs_serial_paired_all": ratios}
        return r, n / t

    print(f"serial engine at {100 * report['serial_vs_raw']:.1f} % of the raw native map's speed; "
          f"{100 * report['serial_vs_raw_plus_rejected']:.1f} % of the same work done by hand (the raw map, then "
          f"its {report['rejected_by_raw_map']} rejected entries solved alone)", file=sys.stderr)
    chunks = (64, 256) if args.quick else (16, 64, 256, 1024)
    for chunk in chunks:
        with optas.batch.Threads(2) as th:
            r, rate = engine_row(f"threads ×2, chunk {chunk}", th, chunk)
            report.setdefault("threads_identical", True)
            report["threads_identical"] &= bool(np.array_equal(r.x, serial.x))
    # The data set before the process engines: Ray's and Dask's clusters take a while to go quiet.
    accept = functools.partial(D.pose_reached, urdf=urdf, ee=ee)
    best = "threads"
    # The data set as optas.examples.ik_dataset builds it: nearest-pose seeds, found inside the clock;
    # TracIK from the same seeds (its seeds come free).
    D.nearest_seeds(robot, ee, {k: v[:8] for k, v in data.items()})  # compiles the FK, as setup compiles the solver
    near, t_seeding = timed(lambda: D.nearest_seeds(robot, ee, data))
    near_seeds = {f"{name}/q": near}
    ds, t_ds = timed(lambda: solver.solve_batch(data, near_seeds, engine=best, multistart=args.multistart,
                                                accept=accept))
    report["dataset"] = {"engine": best, "per_s": n / (t_ds + t_seeding), "reached": ds.solved_fraction,
                         "restarts": ds.stats["restarts"], "multistart": args.multistart,
                         "seeding_s": t_seeding}
    ref_near = D.tracik_on(urdf, robot.get_root_link(), ee, data, near, (lo, up))
    if ref_near is not None:
        pos, rot = D.errors(robot, ee, ref_near["q"], data)
        report["tracik_nearest"] = {"per_s": n / ref_near["wall_s"],
                                    "reached": float(np.mean(ref_near["found"] & (pos <= D.POS_TOL)
                                                             & (rot <= D.ROT_TOL)))}
    engines = [("processes", lambda k: optas.batch.Processes(k))]
    if not args.quick:
        engines.append(("ray", lambda k: optas.batch.Ray(workers=k)))
        engines.append(("dask", lambda k: optas.batch.Dask(workers=k)))
    for label, make in engines:
        for k in (1, 2):
            with make(k) as eng:
                solver.solve_batch(data, seeds, engine=eng, chunk_size=64)  # warm: each worker builds once
                for chunk in ((256,) if args.quick else (64, 256)):
                    engine_row(f"{label} ×{k} warm, chunk {chunk}", eng, chunk)
                # per-task overhead: one-entry tasks of a trivial problem
                tiny = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 1))
                y = tiny.get_model_state("m", 0)
                a = tiny.add_parameter("a")
                tiny.add_cost_term("c", optas.sumsqr(y - a))
                ts = optas.CasADiSolver(tiny.build()).setup("qrqp")
                ts.solve_batch({"a": np.zeros(4 * k)}, engine=eng, chunk_size=1)
                tasks = 200
                # timed() calls each lambda at once, inside this iteration
                (_, t_tasks) = timed(lambda: ts.solve_batch({"a": np.zeros(tasks)}, engine=eng, chunk_size=1))  # noqa: B023
                (_, t_local) = timed(lambda: ts.solve_batch({"a": np.zeros(tasks)}, engine="serial"))  # noqa: B023
                # worker time lost per task, and the wall time per task of the whole batch
                report[f"{label} ×{k} per-task overhead ms"] = 1e3 * (t_tasks * k - t_local) / tasks
                report[f"{label} ×{k} wall per one-entry task ms"] = 1e3 * t_tasks / tasks
                report[f"{label} ×{k} engine's own round trip ms"] = 1e3 * k * _raw_round_trip(label, eng, tasks)
    ref = D.tracik_on(urdf, robot.get_root_link(), ee, data, seed_q, (lo, up))
    if ref is not None:
        rows.append(("TracIK (one core, direct call)", n / ref["wall_s"], ref["found"].mean(), "—"))
        report["tracik_per_s"] = n / ref["wall_s"]
        pos, rot = D.errors(robot, ee, ref["q"], data)
        report["tracik_reached"] = float(np.mean(ref["found"] & (pos <= D.POS_TOL) & (rot <= D.ROT_TOL)))

    print(f"\nbatch pose IK, {n} targets, KUKA LWR, {os.cpu_count()} cores")
    print(f"{'configuration':40s} {'solves/s':>9s} {'solved':>7s}  builds per worker")
    for label, rate, frac, builds in rows:
        print(f"{label:40s} {rate:9.0f} {100 * frac:6.1f}%  {builds}")
    for key in sorted(k for k in report if k.endswith(("overhead ms", "task ms", "round trip ms"))):
        print(f"{key:40s} {report[key]:9.2f} ms")
    d = report["dataset"]
    print(f"multi-start data set ({best}, multistart={d['multistart']}, nearest-pose seeds found in "
          f"{d['seeding_s']:.2f} s inside the clock): {d['per_s']:.0f} targets/s, "
          f"{100 * d['reached']:.2f} % reached ({d['restarts']} restarts)"
          + (f"; TracIK from the same seeds: {100 * report['tracik_nearest']['reached']:.2f} % reached at "
             f"{report['tracik_nearest']['per_s']:.0f}/s on one core" if ref_near is not None else ""))
    if ref_near is not None:
        per_core = d["per_s"] / (os.cpu_count() or 1)
        print(f"  per core: optas {per_core:.0f} targets/s against TracIK's "
              f"{report['tracik_nearest']['per_s']:.0f}/s ({per_core / report['tracik_nearest']['per_s']:.2f}×)")
    serial1 = report["serial engine"]["per_s"]
    print(f"  raw native thread map ×2: {report['raw_thread_map_per_s'] / report['raw_native_per_s']:.2f}× the raw "
          f"serial map")
    pairs = max(1, args.pairs)
    for key in [k for k in report if isinstance(report[k], dict) and "×2" in k]:
        all_ = ", ".join(f"{v:.2f}" for v in report[key]["vs_serial_paired_all"])
        print(f"  {key}: {report[key]['vs_serial_paired']:.2f}× serial, median of {pairs} paired runs ({all_}); "
              f"{report[key]['per_s'] / serial1:.2f}× the first serial median")
    # The written estimate: per-core throughput times workers times the paired 2-worker efficiency of
    # the engine that would run there (processes on one node, Ray across nodes), chunks of 256.
    def efficiency(label):
        row = report.get(f"{label} ×2 warm, chunk 256")
        return row["vs_serial_paired"] / 2 if row else None

    node, cluster = efficiency("processes"), efficiency("ray")
    if node is not None:
        report["estimate_16_cores_per_s"] = 16 * serial1 * node
        print(f"estimate: a 16-core node on processes ≈ {report['estimate_16_cores_per_s']:.0f} solves/s "
              f"(the serial engine's {serial1:.0f}/s per core × 16 × the {100 * node:.0f} % per-worker "
              f"efficiency paired from 1 to 2 workers)")
    if cluster is not None:
        report["estimate_4x16_ray_per_s"] = 4 * 16 * serial1 * cluster
        print(f"estimate: 4 such nodes on Ray ≈ {report['estimate_4x16_ray_per_s']:.0f} solves/s "
              f"(Ray's {100 * cluster:.0f} % per-worker efficiency; chunks of 256 keep the per-task overhead "
              f"under 1 % of a chunk's work)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
