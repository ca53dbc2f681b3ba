"""Where a batch runs: existing engines only, each behind the same two-method face.

* :class:`Serial` — this process, entry after entry, on the caller's solver.
* :class:`Threads` — this process, a thread per core, each solving whole chunks as the
  serial engine does (one native call of CasADi's map per chunk, :mod:`optas.batch.native`) on
  a solver of its own; for plugins tested thread-safe here.
* :class:`Processes` — a loky process pool on this machine.
* :class:`Ray` — Ray actors, one per worker (the running Ray, or ``ray.init()``).
* :class:`Dask` — a ``distributed.Client``'s workers.

An engine object keeps its workers, and the solvers they built, warm across
calls; close it with :meth:`Engine.close` or use it in a ``with`` block.
Workers get a :class:`~optas.batch.spec.SolverSpec` (never a live solver),
build it once and keep it by its digest.

Faults (processes, Ray, Dask): a chunk whose worker died is tried again, up to
:data:`TRIES` times, then split into single entries run one at a time; a
single entry that lost its worker runs alone from then on (a task queued
behind a crashing one dies with it), and comes back failed, ``"worker
crashed"``, when its worker died :data:`TRIES` times. A task that never ran (an
actor restarting) is sent again without counting. Results are assembled by
chunk start, so a retry can never put an answer in the wrong place.
"""

from __future__ import annotations

import os
import pickle
import queue
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, Deque, Dict, List, NamedTuple, Optional, Tuple

import numpy as np

from ..exceptions import SolverNotAvailableError
from .chunk import ChunkResult, pack_task, solve_chunk, solve_task
from .spec import SpecMissing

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


class _Twins:
    """``count`` solvers built from a solver's spec, kept on that solver (made on first use, again after
    its next ``setup``): the threads engine's other threads solve on them."""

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
        out = []
        for start, P, X0 in job.chunks:
            out.append(solve_chunk(job.solver, start, P, X0, job.multistart, job.seed, native=native,
                                   worker="local", accept=job.accept))
            job.done(P.shape[0])
        return out


class Threads(Engine):
    """``workers`` threads in this process, each solving whole chunks as the serial engine does, on a
    solver of its own: the caller's, and ``workers − 1`` twins built from its spec (once, kept on the
    solver; counted in the batch's ``builds_per_worker``). CasADi releases the GIL inside its calls.

    Only for plugins tested to give bit-identical answers that way
    (:func:`~optas.batch.native.thread_safety`); the answers are the serial engine's, bit for bit.
    The caller's ``accept`` is called by one thread at a time, as the serial engine calls it.
    A chunk goes to the next free thread, so a chunk of hard entries (and the entries its map
    rejected, solved again alone) holds up one thread only: on the 4000 pose-IK targets of the
    benchmark, 1.7–2.0× serial at chunks of 256 (paired runs), where one CasADi thread map over each
    chunk, with its rejected entries solved after it, gave 1.55× in the same pairing.
    """

    name = "threads"

    def run(self, job: Job) -> List[ChunkResult]:
        from .native import serial_native, thread_safety

        reason = thread_safety(job.solver)
        if reason is not None:
            raise ValueError(f"threads engine: {reason}; use engine='processes'")
        twins = _Twins(job.solver, self.workers - 1)
        free: "queue.SimpleQueue[Any]" = queue.SimpleQueue()
        for solver in [job.solver, *(twins.get() if self.workers > 1 else [])]:
            # built here, on one thread: CasADi's symbolic construction (plugin loading, nlpsol) is not
            # thread-safe, and two threads building their maps at once crashed the interpreter
            serial_native(solver)
            free.put(solver)
        progress = threading.Lock()
        accept = _one_at_a_time(job.accept)

        def solve(chunk: Tuple[int, np.ndarray, np.ndarray]) -> ChunkResult:
            start, P, X0 = chunk
            solver = free.get()
            try:
                result = solve_chunk(solver, start, P, X0, job.multistart, job.seed, native=serial_native(solver),
                                     worker="local", accept=accept)
            finally:
                free.put(solver)
            with progress:
                job.done(P.shape[0])
            return result

        with ThreadPoolExecutor(self.workers) as pool:
            out = list(pool.map(solve, job.chunks))
        if out and twins.built:
            out[0] = out[0]._replace(built=twins.built)
        return out


def _one_at_a_time(accept: Optional[Callable]) -> Optional[Callable]:
    """``accept`` behind a lock: the caller's test is written for one caller (it may keep buffers)."""
    if accept is None:
        return None
    lock = threading.Lock()

    def locked(x: np.ndarray, p: np.ndarray) -> Any:
        with lock:
            return accept(x, p)

    return locked


class _Distributed(Engine):
    """What the process, Ray and Dask engines share: submitting chunks, retries, isolation of crashes,
    and a spec sent to a worker only until the worker is known to have built it.

    A subclass gives :meth:`_submit` (a packed task → a handle), :meth:`_wait` (handles → the finished
    ones) and :meth:`_result` (a handle and its place → its ChunkResult, raising :class:`WorkerLost` when the
    worker died, :class:`NotRun` when the task never ran and :class:`~optas.batch.spec.SpecMissing` when the
    worker lacked the spec).
    """

    def __init__(self, workers: Optional[int] = None):
        super().__init__(workers)
        #: spec digest → the places (a worker, an actor) known to have built it
        self._holders: Dict[str, set] = {}
        #: running handle → (place, digest)
        self._where: Dict[object, Tuple[Any, str]] = {}
        #: place → its chunks in flight, for engines that choose the place (Ray's actors, Dask's)
        self._load: Dict[Any, int] = {}

    def run(self, job: Job) -> List[ChunkResult]:
        data, digest = job.spec()
        self._begin(job)
        Chunk = Tuple[int, np.ndarray, np.ndarray, int]
        waiting: Deque[Chunk] = deque((s, P, X, 0) for s, P, X in job.chunks)
        suspects: Deque[Chunk] = deque()
        running: Dict[object, Tuple[Chunk, Deque[Chunk]]] = {}  # handle → (chunk, the line it came from)
        out: List[ChunkResult] = []

        def submit(line: Deque[Chunk]) -> None:
            chunk = line.popleft()
            start, P, X0, _ = chunk
            task = pack_task(digest, start, P, X0, job.multistart, job.seed, job.accept)
            running[self._submit(task, data, digest)] = (chunk, line)

        while waiting or suspects or running:
            # A suspect (a single entry that may kill its worker) runs alone, so that a crash is its own.
            if suspects and not running:
                submit(suspects)
            while waiting and not suspects and self._free(len(running)):
                submit(waiting)
            for handle in self._wait(list(running)):
                chunk, line = running.pop(handle)
                start, P, X0, tries = chunk
                place, _ = self._where.pop(handle)
                if place in self._load:  # a place dropped meanwhile has no count
                    self._load[place] -= 1
                try:
                    result = self._result(handle, place)
                except SpecMissing:  # a new or restarted worker: the same task again, with the spec
                    self._forget(place)
                    line.appendleft(chunk)
                    continue
                except NotRun:  # sent again, not a retry: nothing ran
                    line.appendleft(chunk)
                    continue
                except WorkerLost:
                    self._forget(place)
                    self.retries += 1
                    if tries + 1 < TRIES:
                        # a single entry runs alone from now on: a task queued behind a crashing one dies
                        # with it, and an entry must only be blamed for its own crashes
                        (suspects if P.shape[0] == 1 else waiting).append((start, P, X0, tries + 1))
                    elif P.shape[0] > 1:  # split: each entry alone, one at a time
                        suspects.extend((start + i, P[i:i + 1], X0[i:i + 1], 0) for i in range(P.shape[0]))
                    else:
                        out.append(_crashed(start, X0))
                        job.done(1)
                    continue
                self._holders.setdefault(digest, set()).add(self._place_of(place, result))
                out.append(result)
                job.done(P.shape[0])
        return out

    def _begin(self, job: Job) -> None:
        """Called before a batch's first chunk is submitted."""

    def _free(self, running: int) -> bool:
        """Whether another chunk may be submitted now (``running`` are in flight)."""
        return running < 2 * self.workers  # one running and one queued per worker keeps every worker busy

    def _needs_spec(self, place: Any, digest: str) -> bool:
        return place not in self._holders.get(digest, ())

    def _place_of(self, place: Any, result: ChunkResult) -> Any:
        """Where ``result`` was solved, as :meth:`_needs_spec` is asked about it."""
        return place

    def _placed(self, handle: Any, place: Any, digest: str) -> Any:
        """Record that ``handle`` runs at ``place`` (and counts against its load); returns ``handle``."""
        self._where[handle] = (place, digest)
        if place in self._load:
            self._load[place] += 1
        return handle

    def _forget(self, place: Any) -> None:
        """``place`` lost its solvers (it died, or a new worker took its place)."""
        for holders in self._holders.values():
            holders.discard(place)

    def _submit(self, task: bytes, data: bytes, digest: str) -> Any:
        raise NotImplementedError

    def _wait(self, handles: list) -> list:
        raise NotImplementedError

    def _result(self, handle: Any, place: Any) -> ChunkResult:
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


class NotRun(Exception):
    """A chunk's task never ran: its worker was not ready (Ray refuses calls to an actor while it
    restarts). The engine sends it again; no retry is counted."""


def _crashed(start: int, X0: np.ndarray) -> ChunkResult:
    n = X0.shape[0]
    return ChunkResult(start, X0.copy(), np.zeros(n, dtype=bool), [WORKER_CRASHED] * n, np.full(n, -1),
                       np.full(n, np.inf))


class Processes(_Distributed):
    """A loky process pool of ``workers`` processes on this machine.

    A task goes to whichever worker is free, so the spec travels with every task until each of the
    pool's workers has answered one (then a task is its chunk alone).
    """

    name = "processes"
    _ANY = "any worker"

    def __init__(self, workers: Optional[int] = None):
        super().__init__(workers)
        self._executor = None

    def _pool(self):
        get_reusable_executor = _require("loky", "batch").get_reusable_executor

        # loky hands back the same pool while it is alive, and a fresh one once a worker has
        # died (a broken pool is never reused: its futures could not be trusted).
        self._executor = get_reusable_executor(max_workers=self.workers, timeout=600)
        return self._executor

    def _needs_spec(self, place, digest):
        return len(self._holders.get(digest, ())) < self.workers

    def _place_of(self, place, result):
        return result.worker

    def _forget(self, place):
        self._holders.clear()  # a worker died or is new: loky replaced the pool, or will

    def _submit(self, task, data, digest):
        handle = self._pool().submit(solve_task, task, data if self._needs_spec(None, digest) else None)
        return self._placed(handle, self._ANY, digest)

    def _wait(self, handles):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        return list(done)

    def _result(self, handle, place):
        from concurrent.futures.process import BrokenProcessPool

        from loky.process_executor import TerminatedWorkerError

        try:
            return pickle.loads(handle.result())
        except (TerminatedWorkerError, BrokenProcessPool) as e:
            raise WorkerLost(str(e)) from None

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, kill_workers=True)
            self._executor = None


#: how Ray says it refused a call because the actor is restarting (the call did not run)
RAY_RESTARTING = "The actor is restarting"
#: seconds a restarting actor is given before it is called again (a restart took about 2 s here)
RAY_RESTART_PAUSE = 0.25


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
        self._load = {k: 0 for k in range(self.workers)}
        #: actor → when to try it again (it refused a call while restarting)
        self._resting: Dict[int, float] = {}

    def _submit(self, task, data, digest):
        now = time.monotonic()
        ready = [k for k in self._load if self._resting.get(k, 0.0) <= now]
        if not ready:  # every actor is restarting: wait for the first to be due
            time.sleep(max(0.0, min(self._resting.values()) - now))
            ready = list(self._load)
        k = min(ready, key=self._load.__getitem__)
        self._resting.pop(k, None)
        ref = self._actors[k].solve.remote(task, data if self._needs_spec(k, digest) else None)
        return self._placed(ref, k, digest)

    def _wait(self, handles):
        import ray

        done, _ = ray.wait(handles, num_returns=1)
        return done

    def _result(self, handle, place):
        import ray

        try:
            return pickle.loads(ray.get(handle))
        except ray.exceptions.ActorUnavailableError as e:
            if RAY_RESTARTING in str(e):  # refused, not run: that actor is left alone for a moment
                self._resting[place] = time.monotonic() + RAY_RESTART_PAUSE
                raise NotRun(str(e)) from None
            raise WorkerLost(str(e)) from None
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

    def solve(self, task: bytes, data: Optional[bytes]) -> bytes:
        return solve_task(task, data)


class _DaskWorker:
    """A Dask actor, one per worker: solves chunks with the solvers it built. ``threaded``: in the
    worker's own threads (plugins tested thread-safe, one solver per thread), else in the actor's one
    thread. Calls go from the client to the worker directly, not through the scheduler."""

    async def solve(self, task: bytes, data: Optional[bytes], threaded: bool) -> bytes:
        import asyncio

        from distributed import get_worker

        executor = get_worker().executors["default" if threaded else "actor"]
        return await asyncio.get_running_loop().run_in_executor(executor, solve_task, task, data)


#: seconds the Dask engine waits for a worker when every worker it had died
LOST_CLUSTER_WAIT = 60.0
#: how Dask says an actor's worker is gone (its calls raise these, with these words)
_DASK_LOST = ("Actor's worker", "Worker holding Actor was lost")


class Dask(_Distributed):
    """The workers of a ``distributed.Client`` (a real cluster, or with ``client=None`` a
    LocalCluster of one single-threaded process per core that this engine starts and closes).

    Chunks go to one actor per worker (:class:`_DaskWorker`), called directly: Dask's scheduler
    places the actors and watches the workers, but no task passes through it (a task through the
    scheduler cost 4–10 ms here, an actor call about 1 ms). A worker that died takes its actor
    with it; its chunks are tried again on the others, and a new actor is placed on the worker
    that takes its place (Dask's nanny restarts it).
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
        #: worker address → (the actor's future, the actor, threads it may use)
        self._actors: Dict[str, Tuple[Any, Any, int]] = {}
        self._threaded = False
        self._synced = 0.0
        self._dead: set = set()
        self._most_actors = 0
        self._outcomes: Dict[Any, Tuple[bool, Any]] = {}
        super().__init__(max(1, sum(client.nthreads().values())))

    def _begin(self, job):
        from .native import thread_safety

        threaded = thread_safety(job.solver) is None
        if threaded != self._threaded:
            self._threaded = threaded
            self._synced = 0.0
        self._sync()

    def _sync(self) -> None:
        """One actor on every live worker, none on a gone one (a worker whose actor was lost is gone
        for good: the nanny starts a new one at a new address)."""
        live = {a: n for a, n in self.client.nthreads().items() if a not in self._dead}
        for addr in [a for a in self._actors if a not in live]:
            self._drop(addr)
        fresh = {addr: self.client.submit(_DaskWorker, actor=True, workers=[addr], allow_other_workers=False,
                                          pure=False) for addr in live if addr not in self._actors}
        for addr, future in fresh.items():
            try:
                actor = future.result(timeout=10)
            except Exception:  # the worker went away meanwhile: placed at a later sync
                future.release()
                continue
            self._actors[addr] = (future, actor, live[addr] if self._threaded else 1)
            self._load[addr] = 0
        self.workers = max(1, sum(slots for _, _, slots in self._actors.values()))
        self._most_actors = max(self._most_actors, len(self._actors))
        self._synced = time.monotonic()

    def _drop(self, addr: str) -> None:
        future, _, _ = self._actors.pop(addr)
        self._load.pop(addr, None)
        self._forget(addr)
        future.release()

    def _free(self, running):
        # after a worker died, look for the one the nanny starts in its place (at most twice a second:
        # asking the scheduler is a round trip)
        if self._dead and len(self._actors) < self._most_actors and time.monotonic() - self._synced > 0.5:
            self._sync()
        return running < 2 * self.workers

    def _ensure_actors(self) -> None:
        """Wait for the nanny's new workers when every worker this engine had died."""
        deadline = time.monotonic() + LOST_CLUSTER_WAIT
        while not self._actors:
            if time.monotonic() > deadline:
                raise RuntimeError(f"no Dask worker came back within {LOST_CLUSTER_WAIT:.0f} s to place an actor on")
            time.sleep(0.1)
            self._sync()

    def _submit(self, task, data, digest):
        self._ensure_actors()
        addr = min(self._load, key=lambda a: self._load[a] / self._actors[a][2])  # the most room per thread
        _, actor, _ = self._actors[addr]
        return self._placed(actor.solve(task, data if self._needs_spec(addr, digest) else None, self._threaded),
                            addr, digest)

    def _wait(self, handles):
        import asyncio

        async def settled(handle):
            try:
                return True, await handle
            except BaseException as e:  # noqa: B036 - a lost worker's words, read by _result
                return False, e

        async def first():
            # on the client's event loop, where the answers arrive: one hand-over per wait, the
            # outcomes read here too (reading each through its future is another)
            if not any(h.done() for h in handles):
                waiting = [asyncio.ensure_future(settled(h)) for h in handles]
                await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
                for w in waiting:
                    w.cancel()
            done = [h for h in handles if h.done()]
            for h in done:
                self._outcomes[h] = await settled(h)
            return done

        return self.client.sync(first)

    def _result(self, handle, place):
        addr = place
        ok, value = self._outcomes.pop(handle)
        if ok:
            return pickle.loads(value)
        if isinstance(value, (OSError, RuntimeError)) and (
                any(words in str(value) for words in _DASK_LOST) or type(value).__name__ == "CommClosedError"):
            self._dead.add(addr)
            if addr in self._actors:
                self._drop(addr)
            raise WorkerLost(str(value)) from None
        raise value

    def close(self) -> None:
        for addr in list(self._actors):
            self._drop(addr)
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
