"""What a batch worker needs to build a solver once: the spec it is sent, and the solvers it keeps.

A live backend does not travel between processes; a
:class:`~optas.solvers.spec.SolverSpec` does (the solver layer defines it, as
:meth:`Solver.spec <optas.solvers.base.Solver.spec>` makes it; it is
re-exported here and as ``optas.batch.SolverSpec``). A worker keeps the solvers
it built by the spec's digest (:func:`worker_solver`), so it builds each once
and reuses it for every chunk; compiled code comes from the worker's own disk
cache (keyed by problem hash and CPU).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import threading
from typing import Any, Dict, Optional, Tuple

from ..solvers.spec import SolverSpec

#: solvers built in this process, by spec digest and thread (a worker keeps them warm between chunks;
#: a worker of several threads, as Dask's can be, never shares a solver's memory between two of them)
_BUILT: Dict[Tuple[str, int], object] = {}
#: how many solvers this process built, by digest (reported in a batch's stats)
_BUILDS: Dict[str, int] = {}


def digest_of(data: bytes) -> str:
    """A short hex digest naming a pickled spec."""
    return hashlib.sha256(data).hexdigest()[:20]


class SpecMissing(Exception):
    """A task came without its spec to a worker that has not built it (a new or restarted worker):
    the engine sends the task again with the spec."""

    def __init__(self, digest: str):
        super().__init__(digest)
        self.digest = digest


def worker_solver(data: Optional[bytes], digest: str) -> Tuple[Any, bool]:
    """The solver of pickled spec ``data`` in this thread of this process: built on first use, then
    reused. ``data`` may be ``None`` once the worker has it (engines send a spec until they know);
    :class:`SpecMissing` when it has not.

    Returns ``(solver, built_now)``.
    """
    key = (digest, threading.get_ident())
    solver = _BUILT.get(key)
    if solver is not None:
        return solver, False
    if data is None:
        raise SpecMissing(digest)
    spec: SolverSpec = pickle.loads(data)
    solver = spec.build()
    _BUILT[key] = solver
    _BUILDS[digest] = _BUILDS.get(digest, 0) + 1
    return solver, True


def worker_id() -> str:
    """This worker process, as batch stats name it (host and pid)."""
    return f"{os.uname().nodename}:{os.getpid()}"
