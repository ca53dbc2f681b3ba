"""Solving one chunk of a batch in one process: the entries, then multi-start rounds for the failed ones.

Every engine ends here, in the caller's process (serial, threads) or in a
worker (processes, Ray, Dask). An entry is exactly ``reset_parameters`` +
``reset_initial_seed`` + ``solve()`` on the solver; where the plugin allows,
the chunk is one call of CasADi's map over the native batch function
(:mod:`optas.batch.native`) and only the entries it could not confirm are
solved one by one. Fresh multi-start seeds depend only on the entry's index,
the round and the batch's seed, so a retried chunk gives the same answers.
"""

from __future__ import annotations

import contextlib
import pickle
from typing import TYPE_CHECKING, Callable, List, NamedTuple, Optional

import numpy as np

from ..solvers.status import real_time_words, rest_solved_words

if TYPE_CHECKING:
    from ..solvers.base import Solver
    from .native import NativeBatch

#: a further test of solved entries: (x, p) → bools (see Solver.solve_batch)
Accept = Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]]


class ChunkResult(NamedTuple):
    """The answers of one chunk, in its entries' order.

    Attributes:
        start: index of the chunk's first entry in the batch.
        x: ``n × nx`` stacked decision variables.
        success, iterations, max_violation: one value per entry.
        status: one text per entry (as :attr:`SolveStatus.status`).
        restarts: multi-start solves spent on this chunk.
        worker: the process that solved it; ``built``: solvers built for it there (0 once warm).
    """

    start: int
    x: np.ndarray
    success: np.ndarray
    status: List[str]
    iterations: np.ndarray
    max_violation: np.ndarray
    restarts: int = 0
    worker: str = ""
    built: int = 0


#: the status of an entry the map could not confirm and that was not solved alone (yet)
UNCONFIRMED = "not confirmed by the batch map"


def solve_entries(solver: Solver, P: np.ndarray, X0: np.ndarray, native: Optional[NativeBatch] = None,
                  accept: Accept = None, alone: bool = True, mapped: bool = True) -> ChunkResult:
    """Solve each row of ``P`` from the same row of ``X0`` (``native``: a mapped batch function;
    ``accept``: a further test of the solved ones, see :meth:`Solver.solve_batch`).

    ``alone``: solve the entries the map could not confirm again one by one, through the solver's own
    path (else they are failed, :data:`UNCONFIRMED`); ``mapped=False``: solve every entry alone.
    """
    n = P.shape[0]
    x = np.empty((n, solver.opt.nx))
    success = np.zeros(n, dtype=bool)
    iterations = np.full(n, -1, dtype=int)
    violation = np.full(n, np.inf)
    status = [""] * n
    todo = np.arange(n)
    if native is not None and mapped:
        confirmed, xs, viol, real_time = native.solve(X0, P)
        x[:] = xs
        violation[:] = viol
        words = f"solved (KKT and bounds checked, {native.parallelization} map)"
        k = native.real_time_iterations
        steps = real_time_words(k, f"{native.parallelization} map")
        for i in np.flatnonzero(confirmed):
            success[i], status[i] = True, steps if real_time[i] else words
            if real_time[i] and k == 1:  # one step exactly: it did not converge at the seed
                iterations[i] = 1
        _check_fixed_rows(solver, P, x, np.flatnonzero(confirmed), success, status)
        todo = np.flatnonzero(~confirmed)  # the plugin's own words for the rest
        if not alone:
            for i in todo:
                status[i] = UNCONFIRMED
            todo = todo[:0]
    _solve_alone(solver, P, X0, todo, native, (x, success, status, iterations, violation))
    if accept is not None and success.any():
        rejected = success & ~np.asarray(accept(x, P), dtype=bool).ravel()
        for i in np.flatnonzero(rejected):
            status[i] = f"not accepted by {getattr(accept, '__name__', 'accept')}: {status[i]}"
        success &= ~rejected
    return ChunkResult(0, x, success, status, iterations, violation)


def _check_fixed_rows(solver: Solver, P: np.ndarray, x: np.ndarray, entries: np.ndarray, success: np.ndarray,
                      status: List[str]) -> None:
    """Fail the map-confirmed ``entries`` whose rows fixed by the measurement are broken, in the words
    ``solve()`` uses (the map holds the problem's rows only: those are left out of it)."""
    if solver._fixed_rows_check is None or not entries.size:
        return
    p_before = solver._p.copy()
    try:
        for i in entries.tolist():
            solver._p[:] = P[i]
            broken = solver._measurement_breaks(x[i])
            if broken is not None:
                success[i], status[i] = False, rest_solved_words(broken[0])
    finally:
        solver._p[:] = p_before


def _solve_alone(solver: Solver, P: np.ndarray, X0: np.ndarray, entries: np.ndarray,
                 native: Optional[NativeBatch], out: tuple) -> None:
    """Solve ``entries`` one by one through ``solver``'s own path, writing their rows of ``out``
    (``x, success, status, iterations, violation``); the solver's seed and parameters stay as they were."""
    x, success, status, iterations, violation = out
    raised = solver.error_on_fail
    solver.error_on_fail = False  # a failed entry is an answer of the batch, never an exception
    p_before, x0_before = solver._p.copy(), solver._x0.copy()  # the caller's seed and parameters stay
    # entries the map rejected (now, or in the first round) skip a generated loop, which rejected them already
    retrying = native.retrying(solver) if native is not None else contextlib.nullcontext()
    try:
        with retrying:
            for i in entries:
                solver._p[:] = P[i]
                solver._x0[:] = X0[i]
                x[i] = solver._solve_once()
                st = solver.status
                assert st is not None  # every solve leaves its status
                # a failure's words are read now; a fast-path success's statistics are not (60 µs each)
                success[i] = st.success
                status[i] = st.status_if_read("solved (fast path)") if st.success else st.status
                iterations[i], violation[i] = st.iterations_if_read(), st.max_violation
    finally:
        solver.error_on_fail = raised
        solver._p[:], solver._x0[:] = p_before, x0_before


def fresh_seeds(solver: Solver, P: np.ndarray, X0: np.ndarray, entries: np.ndarray, round_: int,
                seed: int) -> np.ndarray:
    """Seeds for multi-start round ``round_`` of batch ``entries``: uniform within the finite bounds
    at each entry's parameters, and the entry's seed plus unit Gaussian noise where a bound is infinite."""
    out = np.empty_like(X0)
    if not len(entries):
        return out
    # the bounds of every entry in one mapped call (per entry, a call costs more than the restart's solve)
    lower, upper = (np.asarray(b).T for b in solver.opt.bounds_function().map(len(entries))(P.T)[:2])
    for k, (entry, lbx, ubx, x0) in enumerate(zip(entries, lower, upper, X0)):
        rng = np.random.default_rng([int(seed), int(entry), int(round_)])
        finite = np.isfinite(lbx) & np.isfinite(ubx)
        out[k] = np.where(finite, rng.uniform(np.where(finite, lbx, 0.0), np.where(finite, ubx, 1.0)),
                          x0 + rng.standard_normal(x0.size))
    return out


def solve_chunk(solver: Solver, start: int, P: np.ndarray, X0: np.ndarray, multistart: int = 0, seed: int = 0,
                native: Optional[NativeBatch] = None, worker: str = "", built: int = 0,
                accept: Accept = None) -> ChunkResult:
    """Solve entries ``start, start+1, …`` (rows of ``P``, ``X0``) and up to ``multistart`` rounds
    of restarts for the failed ones; a restart's answer replaces the entry's when it solves.

    With restarts ahead, entries the map could not confirm are not solved alone at once: only a
    final failure's words are ever read, so those entries that no round solves are solved alone
    from their own seed at the end (their answer and status then are exactly ``solve()``'s); a
    restart's rejected entries are just failed, as the next round restarts them.
    """
    result = solve_entries(solver, P, X0, native, accept, alone=not multistart)
    restarts = 0
    for round_ in range(1, multistart + 1):
        failed = np.flatnonzero(~result.success)
        if not failed.size:
            break
        seeds = fresh_seeds(solver, P[failed], X0[failed], start + failed, round_, seed)
        again = solve_entries(solver, P[failed], seeds, native, accept, alone=False)
        restarts += failed.size
        for j, i in enumerate(failed):
            if again.success[j]:
                result.x[i] = again.x[j]
                result.success[i] = True
                result.status[i] = f"{again.status[j]} (restart {round_})"
                result.iterations[i] = again.iterations[j]
                result.max_violation[i] = again.max_violation[j]
    unsolved = np.array([i for i, words in enumerate(result.status) if words == UNCONFIRMED], dtype=int)
    if unsolved.size:
        final = solve_entries(solver, P[unsolved], X0[unsolved], native, accept, mapped=False)
        for j, i in enumerate(unsolved):
            result.x[i], result.success[i], result.status[i] = final.x[j], final.success[j], final.status[j]
            result.iterations[i], result.max_violation[i] = final.iterations[j], final.max_violation[j]
    return result._replace(start=start, restarts=restarts, worker=worker, built=built)


def pack_task(digest: str, start: int, P: np.ndarray, X0: np.ndarray, multistart: int, seed: int,
              accept: Accept = None) -> bytes:
    """A chunk's task as one pickle (one argument for the engine to move: Ray serialises each argument on
    its own, at about 40 µs apiece)."""
    return pickle.dumps((digest, start, P, X0, multistart, seed, accept), protocol=pickle.HIGHEST_PROTOCOL)


def solve_task(task: bytes, data: Optional[bytes]) -> bytes:
    """A :func:`pack_task` chunk solved in a worker process with the solver of pickled spec ``data`` (built
    once there; ``None`` when the worker is known to have it), its :class:`ChunkResult` pickled."""
    from .native import serial_native
    from .spec import worker_id, worker_solver

    digest, start, P, X0, multistart, seed, accept = pickle.loads(task)
    solver, built = worker_solver(data, digest)
    # the serial engine's map, so that a worker's answers are the serial engine's
    result = solve_chunk(solver, start, P, X0, multistart, seed, native=serial_native(solver), worker=worker_id(),
                         built=int(built), accept=accept)
    return pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
