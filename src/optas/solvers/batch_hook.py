"""Where :meth:`Solver.solve_batch <optas.solvers.base.Solver.solve_batch>` finds the code that runs a batch.

:mod:`optas.batch` sits above the solvers (it builds and drives them), so no solver module imports
it: the method only calls the runner installed here. ``optas/__init__``, which Python runs before any
module of the package, installs one that loads :mod:`optas.batch` on first use; the direction of the
imports is checked by ``tests/test_import_layers.py``.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

#: ``runner(solver, params, seeds, **options)``: the signature of :func:`optas.batch.solve_batch`
BatchRunner = Callable[..., Any]

_runner: Optional[BatchRunner] = None


def install_batch_runner(runner: BatchRunner) -> None:
    """Make ``runner`` what every solver's ``solve_batch`` calls (the layer above the solvers installs it)."""
    global _runner
    _runner = runner


def batch_runner() -> BatchRunner:
    """The installed runner (one always is once ``optas`` has been imported)."""
    if _runner is None:
        raise RuntimeError("no batch runner installed: optas/__init__ installs it when the package is imported")
    return _runner
