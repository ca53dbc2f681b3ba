"""Solvers for the batch tests' fault injection, importable by worker processes.

Worker processes import this module by name (the test directory is on their path), so the
classes travel in a :class:`~optas.batch.SolverSpec` as references, as a user's own solver class
would.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import optas

#: parameter value that makes the worker solving it die once (a marker file records the death)
CRASH_ONCE = 7.0
#: parameter value that makes the worker solving it die every time
CRASH_ALWAYS = 13.0


class CrashingSolver(optas.CasADiSolver):
    """CasADi's solver, except that an entry with ``p[0] == CRASH_ONCE`` SIGKILLs its process the
    first time it is solved (``$OPTAS_TEST_CRASH_DIR`` records it) and ``p[0] == CRASH_ALWAYS`` every time."""

    def _solve(self):
        value = float(self._p[0])
        if value == CRASH_ALWAYS:
            os.kill(os.getpid(), signal.SIGKILL)
        if value == CRASH_ONCE:
            marker = Path(os.environ["OPTAS_TEST_CRASH_DIR"]) / f"crashed-{value}"
            if not marker.exists():
                marker.write_text(str(os.getpid()))
                os.kill(os.getpid(), signal.SIGKILL)
        return super()._solve()
