"""Where a batch runs: existing engines only, each behind the same two-method face.

* :class:`Serial` — this process, entry after entry, on the caller's solver.
* :class:`Threads` — this process, CasADi's thread map over the native batch
  function (:mod:`optas.batch.native`); for plugins tested thread-safe here.
* :class:`Processes` — a loky process pool on this machine.
* :class:`Ray` — Ray actors, one per worker (the running Ray, or ``ray.init()``).
* :class:`Dask` — a ``distributed.Client``'s workers.

An engine object keeps its workers, and the solvers they built, warm across
calls; close it with :meth:`Engine.close` or use it in a ``with`` block.
Workers get a :class:`~optas.batch.spec.SolverSpec` (never a live solver),
build it once and keep it by its digest.

Faults (processes, Ray, Dask): a chunk whose worker died is tried again, up to
:data:`TRIES` times, then split into single entries run one at a time; a
single entry whose worker dies :data:`TRIES` times alone comes back failed,
``"worker crashed"``. Results are assembled by chunk start, so a retry can
never put an answer in the wrong place.
"""

from __future__ import annotations

import os
from collections import deque
from typing import TYPE_CHECKING, Any, Callable, Deque, Dict, List, NamedTuple, Optional, Tuple

import numpy as np

from ..exceptions import SolverNotAvailableError
from .chunk import ChunkResult, solve_chunk, worker_solve

if TYPE_CHECKING:
    from .native import NativeBatch

#: tries of a chunk (and then of each single entry of it) before giving up on it
TRIES = 3
#: the status of an entry whose worker died every time
WORKER_CRASHED = "worker crashed"


class Job(NamedTuple):
    """One batch as the engines see it.

    Attributes:
        solver: the caller's solver (serial, threads).
        spec: the pickled :class:`~optas.batch.spec.SolverSpec` and its digest (workers).
        chunks: ``(start, P, X0)`` of each chunk: stacked parameters and seeds, one row per entry.
        multistart, seed: multi-start rounds and their base seed.
        done: called with the number of entries of each finished chunk (progress).
        accept: the caller's further test of solved entries (or ``None``).
    """

    solver: Any
    spec: Callable[[], Tuple[bytes, str]]
    chunks: List[Tuple[int, np.ndarray, np.ndarray]]
    multistart: int
    seed: int
    done: Callable[[int], None]
    accept: Optional[Callable] = None


class Engine:
    """Runs the chunks of a :class:`Job`; see the module docstring."""

    name = "engine"

    def __init__(self, workers: Optional[int] = None):
        self.workers = int(workers or os.cpu_count() or 1)
        self.retries = 0

    def run(self, job: Job) -> List[ChunkResult]:
        """The chunks' results, in any order (the caller assembles them by ``start``)."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop the workers this engine started."""

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(workers={self.workers})"


def _solve_here(job: Job, native: Optional[NativeBatch], twins: Optional["_Twins"] = None) -> List[ChunkResult]:
    """Every chunk of ``job`` in this process, on the caller's solver (``native``: its batch function;
    ``twins``: solvers of the same spec for the entries solved alone, in threads)."""
    out = []
    for start, P, X0 in job.chunks:
        built = twins.built if twins is not None else 0
        result = solve_chunk(job.solver, start, P, X0, job.multistart, job.seed, native=native, worker="local",
                             accept=job.accept, helpers=twins.get if twins is not None else None)
        out.append(result._replace(built=twins is not None and twins.built > built))
        job.done(P.shape[0])
    return out


class _Twins:
    """``count`` solvers built from a solver's spec, kept on that solver (made on first use, again after
    its next ``setup``): the threads engine solves the entries its map rejected on them and on the
    solver itself at once."""

    def __init__(self, solver: Any, count: int):
        self.solver, self.count, self.built = solver, count, 0

    def get(self) -> List[Any]:
        kept = getattr(self.solver, "_batch_twins", None)
        if kept is None or kept[0] is not self.solver._make_plugin or len(kept[1]) < self.count:
            spec = self.solver.spec()
            kept = (self.solver._make_plugin, [spec.build() for _ in range(self.count)])
            self.solver._batch_twins = kept
            self.built += self.count
        return kept[1][:self.count]


class Serial(Engine):
    """This process, on the caller's solver: a chunk is one native call of CasADi's serial map over
    the whole solve where the plugin gives the same answers that way (:func:`~optas.batch.native.thread_safety`),
    entry after entry otherwise; either way an entry the map cannot confirm is solved again alone.

    The serial map costs a Python-level solve per entry less: on the pose IK of
    ``benchmarks/cases/batch_ik.py``, 0.19 ms of a 1.3 ms entry.
    """

    name = "serial"

    def __init__(self):
        super().__init__(1)

    def run(self, job: Job) -> List[ChunkResult]:
        from .native import serial_native

        native = serial_native(job.solver)
        return _solve_here(job, native)


class Threads(Engine):
    """CasADi's thread map over the native batch function, ``workers`` threads, in this process.

    The native function of each solver is built once and kept (warm) by this engine. The entries
    the map rejects are solved alone (for the plugin's own words) on the solver and on
    ``workers − 1`` twins built from its spec (once, kept on the solver; counted in the batch's
    ``builds_per_worker``), in as many threads.
    """

    name = "threads"

    def __init__(self, workers: Optional[int] = None):
        super().__init__(workers)
        self._natives: Dict[int, NativeBatch] = {}

    def run(self, job: Job) -> List[ChunkResult]:
        from .native import NativeBatch

        key = id(job.solver)
        native = self._natives.get(key)
        if native is None or not native.is_for(job.solver):
            native = NativeBatch(job.solver, self.workers)
            self._natives[key] = native
        return _solve_here(job, native, _Twins(job.solver, self.workers - 1) if self.workers > 1 else None)

    def close(self) -> None:
        self._natives.clear()


class _Distributed(Engine):
    """What the process, Ray and Dask engines share: submitting chunks, retries, isolation of crashes.

    A subclass gives :meth:`_submit` (a chunk → a handle), :meth:`_wait` (handles → the finished
    ones) and :meth:`_result` (a handle → its ChunkResult, raising :class:`WorkerLost` when the
    worker died).
    """

    def run(self, job: Job) -> List[ChunkResult]:
        data, digest = job.spec()
        self._prepare(data, digest)
        queue: Deque[Tuple[int, np.ndarray, np.ndarray, int]] = deque((s, P, X, 0) for s, P, X in job.chunks)
        suspects: Deque[Tuple[int, np.ndarray, np.ndarray, int]] = deque()
        running: Dict[object, Tuple[int, np.ndarray, np.ndarray, int]] = {}
        out: List[ChunkResult] = []
        while queue or suspects or running:
            # A suspect (a single entry that may kill its worker) runs alone, so that a crash is its own.
            if suspects and not running:
                chunk = suspects.popleft()
                running[self._submit(data, digest, chunk, job)] = chunk
            while queue and not suspects and len(running) < self._slots():
                chunk = queue.popleft()
                running[self._submit(data, digest, chunk, job)] = chunk
            for handle in self._wait(list(running)):
                start, P, X0, tries = running.pop(handle)
                try:
                    result = self._result(handle)
                except WorkerLost:
                    self.retries += 1
                    if tries + 1 < TRIES:
                        (suspects if P.shape[0] == 1 and tries > 0 else queue).append((start, P, X0, tries + 1))
                    elif P.shape[0] > 1:  # split: each entry alone, one at a time
                        suspects.extend((start + i, P[i:i + 1], X0[i:i + 1], 0) for i in range(P.shape[0]))
                    else:
                        out.append(_crashed(start, X0))
                        job.done(1)
                    continue
                out.append(result)
                job.done(P.shape[0])
        return out

    def _slots(self) -> int:
        return 2 * self.workers  # one running and one queued per worker keeps every worker busy

    def _prepare(self, data: bytes, digest: str) -> None:
        """Make ``data`` available to the workers (once per spec)."""

    def _submit(self, data: bytes, digest: str, chunk: tuple, job: Job) -> Any:
        raise NotImplementedError

    def _wait(self, handles: list) -> list:
        raise NotImplementedError

    def _result(self, handle: Any) -> ChunkResult:
        raise NotImplementedError


def _require(module: str, extra: str) -> Any:
    """Import ``module`` or say how to install it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise SolverNotAvailableError(f"this engine needs the {module!r} package: pip install 'optas[{extra}]' "
                                      f"({e})") from e


class WorkerLost(Exception):
    """The worker running a chunk died (killed, out of memory, a crash in native code)."""


def _crashed(start: int, X0: np.ndarray) -> ChunkResult:
    n = X0.shape[0]
    return ChunkResult(start, X0.copy(), np.zeros(n, dtype=bool), [WORKER_CRASHED] * n, np.full(n, -1),
                       np.full(n, np.inf))


class Processes(_Distributed):
    """A loky process pool of ``workers`` processes on this machine."""

    name = "processes"

    def __init__(self, workers: Optional[int] = None):
        super().__init__(workers)
        self._executor = None

    def _pool(self):
        get_reusable_executor = _require("loky", "batch").get_reusable_executor

        # loky hands back the same pool while it is alive, and a fresh one once a worker has
        # died (a broken pool is never reused: its futures could not be trusted).
        self._executor = get_reusable_executor(max_workers=self.workers, timeout=600)
        return self._executor

    def _submit(self, data, digest, chunk, job):
        start, P, X0, _ = chunk
        return self._pool().submit(worker_solve, data, digest, start, P, X0, job.multistart, job.seed, job.accept)

    def _wait(self, handles):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        return list(done)

    def _result(self, handle):
        from concurrent.futures.process import BrokenProcessPool

        from loky.process_executor import TerminatedWorkerError

        try:
            return handle.result()
        except (TerminatedWorkerError, BrokenProcessPool) as e:
            raise WorkerLost(str(e)) from None

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, kill_workers=True)
            self._executor = None


class Ray(_Distributed):
    """Ray actors, one per worker, on the running Ray (``address``) or a local one (``ray.init()``).

    Each actor keeps the solvers it built; a killed actor is restarted by Ray, and its chunk
    is tried again elsewhere.
    """

    name = "ray"

    def __init__(self, address: Optional[str] = None, workers: Optional[int] = None):
        ray = _require("ray", "ray")

        self._started = False
        if not ray.is_initialized():
            kwargs = {"address": address} if address else {"num_cpus": workers or os.cpu_count()}
            ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kwargs)
            self._started = True
        super().__init__(workers or int(ray.cluster_resources().get("CPU", 1)))
        actor = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=0)(_RayWorker)
        self._actors = [actor.remote() for _ in range(self.workers)]
        self._busy: Dict[object, int] = {}
        self._load = [0] * self.workers
        self._data_refs: Dict[str, object] = {}

    def _prepare(self, data, digest):
        import ray

        if digest not in self._data_refs:
            self._data_refs[digest] = ray.put(data)  # once into the object store; actors read it there

    def _submit(self, data, digest, chunk, job):
        start, P, X0, _ = chunk
        k = int(np.argmin(self._load))
        self._load[k] += 1
        ref = self._actors[k].solve.remote(self._data_refs[digest], digest, start, P, X0, job.multistart, job.seed,
                                           job.accept)
        self._busy[ref] = k
        return ref

    def _wait(self, handles):
        import ray

        done, _ = ray.wait(handles, num_returns=1)
        return done

    def _result(self, handle):
        import ray

        self._load[self._busy.pop(handle)] -= 1
        try:
            return ray.get(handle)
        except (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError) as e:
            raise WorkerLost(str(e)) from None

    def close(self) -> None:
        import ray

        for actor in self._actors:
            ray.kill(actor)
        self._actors = []
        if self._started and ray.is_initialized():
            ray.shutdown()


class _RayWorker:
    """A Ray actor: solves chunks with the solvers it built (kept by spec digest)."""

    def solve(self, data, digest, start, P, X0, multistart, seed, accept):
        return worker_solve(data, digest, start, P, X0, multistart, seed, accept)


class Dask(_Distributed):
    """The workers of a ``distributed.Client`` (a real cluster, or with ``client=None`` a
    LocalCluster of one single-threaded process per core that this engine starts and closes).

    Dask itself moves a task off a worker that died (up to its ``allowed-failures``); what
    still fails comes back here as a lost worker.
    """

    name = "dask"

    def __init__(self, client: Any = None, workers: Optional[int] = None):
        self._own = None
        if client is None:
            _require("distributed", "dask")
            from distributed import Client, LocalCluster

            n = int(workers or os.cpu_count() or 1)
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
            self._own = cluster
        self.client = client
        super().__init__(max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())))
        self._data: Dict[str, object] = {}

    def _prepare(self, data, digest):
        if digest not in self._data:
            self._data[digest] = self.client.scatter(data, broadcast=True)

    def _submit(self, data, digest, chunk, job):
        start, P, X0, _ = chunk
        return self.client.submit(worker_solve, self._data[digest], digest, start, P, X0, job.multistart, job.seed,
                                  job.accept, pure=False, retries=0)

    def _wait(self, handles):
        from distributed import wait

        done, _ = wait(handles, return_when="FIRST_COMPLETED")
        return list(done)

    def _result(self, handle):
        from distributed.scheduler import KilledWorker

        try:
            return handle.result()
        except KilledWorker as e:
            raise WorkerLost(str(e)) from None
        finally:
            handle.release()

    def close(self) -> None:
        self._data.clear()
        if self._own is not None:  # a client of the caller's stays open
            self.client.close()
            self._own.close()
            self._own = None


#: engine names → how to make one (``"auto"`` is decided per solver, see :func:`make_engine`)
ENGINES: Dict[str, Callable[[], Engine]] = {
    "serial": Serial,
    "threads": Threads,
    "processes": Processes,
    "ray": Ray,
    "dask": Dask,
}


def make_engine(engine: Any, solver: Any) -> Tuple[Engine, bool]:
    """``(engine object, whether this call owns it)`` for a name or an engine object."""
    if isinstance(engine, Engine):
        return engine, False
    if engine == "auto":
        from .native import thread_safety

        return (Threads() if thread_safety(solver) is None else Processes()), True
    make = ENGINES.get(engine)
    if make is None:
        raise ValueError(f"unknown engine {engine!r}; one of {', '.join(['auto', *ENGINES])} "
                         "or an engine object of optas.batch")
    return make(), True
