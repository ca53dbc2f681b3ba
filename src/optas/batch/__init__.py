"""Batch and distributed solving: many problems of one kind, every core, many machines.

``solver.solve_batch(params, seeds)`` solves N entries, each exactly
``reset_parameters`` + ``reset_initial_seed`` + ``solve()``, on an engine
(:mod:`optas.batch.engines`): ``"serial"``, ``"threads"`` (CasADi's thread
map, for plugins tested thread-safe here), ``"processes"`` (loky), ``"ray"``,
``"dask"``, ``"auto"`` (threads where safe, else processes), or an engine
object kept warm across calls. Workers build the solver once from a
:class:`~optas.batch.spec.SolverSpec`; results come back in input order as a
:class:`~optas.batch.result.BatchResult`.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .engines import TRIES, WORKER_CRASHED, Dask, Engine, Job, Processes, Ray, Serial, Threads, make_engine
from .inputs import batch_size, stack
from .result import BatchResult
from .spec import SolverSpec

__all__ = ["solve_batch", "BatchResult", "SolverSpec", "Engine", "Serial", "Threads", "Processes", "Ray", "Dask",
           "TRIES", "WORKER_CRASHED"]

#: the largest default chunk (entries per task)
MAX_CHUNK = 2048


def solve_batch(solver: Any, params: Any, seeds: Any = None, *, engine: Any = "auto",
                chunk_size: Optional[int] = None, multistart: int = 0, progress: bool = False, seed: int = 0,
                accept: Any = None) -> BatchResult:
    """See :meth:`optas.solver.Solver.solve_batch`."""
    if not solver._is_setup:
        raise RuntimeError(f"{type(solver).__name__}.solve_batch() called before setup()")
    if multistart < 0:
        raise ValueError(f"multistart must be ≥ 0, got {multistart}")
    n = batch_size(params)
    refused: Dict[int, str] = {}  # entries whose parameters cannot be solved, in words
    P = stack(solver, params, n, parameters=True, refused=refused)
    X0 = stack(solver, seeds, n, parameters=False)
    eng, owned = make_engine(engine, solver)
    try:
        size = int(chunk_size) if chunk_size else max(1, min(MAX_CHUNK, math.ceil(n / (8 * eng.workers))))
        if size < 1:
            raise ValueError(f"chunk_size must be ≥ 1, got {chunk_size}")
        chunks = [(s, P[s:s + size], X0[s:s + size]) for s in range(0, n, size)]
        bar = _progress_bar(n, eng.name) if progress else None
        spec_cache: Dict[str, Tuple[bytes, str]] = {}

        def spec():
            if not spec_cache:
                data = solver.spec().to_bytes()
                from .spec import digest_of

                spec_cache["v"] = (data, digest_of(data))
            return spec_cache["v"]

        retries_before = eng.retries
        start = time.perf_counter()
        results = eng.run(Job(solver, spec, chunks, int(multistart), int(seed),
                              bar.update if bar is not None else (lambda k: None), accept))
        wall = time.perf_counter() - start
        if bar is not None:
            bar.close()
        retries = eng.retries - retries_before
    finally:
        if owned:
            eng.close()
    return _assemble(solver, P, X0, refused, results, n, {
        "engine": eng.name, "workers": eng.workers, "chunk_size": size, "chunks": len(chunks),
        "retries": retries, "wall_time": wall, "solves_per_s": n / wall if wall > 0 else float("inf"),
        "multistart": int(multistart)})


def _assemble(solver: Any, P: np.ndarray, X0: np.ndarray, refused: Dict[int, str], results: List[Any], n: int,
              stats: dict) -> BatchResult:
    """The chunks' answers in input order; a ``refused`` entry (a non-finite parameter) failed as
    ``solve()`` fails it: the seed, not solved."""
    x = np.empty((n, solver.opt.nx))
    success = np.zeros(n, dtype=bool)
    iterations = np.full(n, -1, dtype=int)
    violation = np.full(n, np.inf)
    status = [""] * n
    builds: dict = {}
    restarts = 0
    for r in sorted(results, key=lambda r: r.start):  # by chunk start: input order, whatever the engine
        k = r.x.shape[0]
        x[r.start:r.start + k] = r.x
        success[r.start:r.start + k] = r.success
        iterations[r.start:r.start + k] = r.iterations
        violation[r.start:r.start + k] = r.max_violation
        status[r.start:r.start + k] = r.status
        restarts += r.restarts
        if r.worker:
            builds[r.worker] = builds.get(r.worker, 0) + r.built
    for i, text in refused.items():  # solved as zeros by the engine; the answer is the seed, as solve() gives
        x[i], success[i], iterations[i], violation[i] = X0[i], False, -1, np.inf
        status[i] = f"non-finite parameter: {text}; not solved"
    stats.update(builds_per_worker=builds, restarts=restarts, solved=int(success.sum()))
    return BatchResult(solver.opt.layout, x, P, success, status, iterations, violation, stats)


def _progress_bar(n: int, engine: str) -> Any:
    from .engines import _require

    tqdm = _require("tqdm.auto", "batch").tqdm

    return tqdm(total=n, unit="solve", desc=f"solve_batch ({engine})", file=sys.stderr, dynamic_ncols=True)
