"""A solver described, not pickled: its class, its problem and the arguments that made and set it up.

A live backend (a CasADi plugin with its memory, an OSQP object, a compiled
library loaded by path) does not travel between processes. A
:class:`SolverSpec` does: the built problem (which pickles, see
:meth:`optas.optimization.Optimization.__reduce__`), the solver class, and the
arguments its constructor and ``setup`` were given (:meth:`Solver.spec
<optas.solvers.base.Solver.spec>`). :mod:`optas.batch` sends one to its workers,
which build each solver once (:func:`optas.batch.spec.worker_solver`).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from typing import Any, Dict, Tuple


@dataclass(frozen=True)
class SolverSpec:
    """A solver class, its problem and the arguments to make and set it up again.

    Attributes:
        cls: the solver class (``optas.CasADiSolver``, ...).
        problem: the built problem.
        init: keyword arguments of the constructor (``error_on_fail``, ``feasibility_tol``).
        setup_args, setup_kwargs: the arguments ``setup`` was called with.
    """

    cls: type
    problem: object
    init: Dict = field(default_factory=dict)
    setup_args: Tuple = ()
    setup_kwargs: Dict = field(default_factory=dict)

    def build(self) -> Any:
        """A new solver from this spec, set up (never raising on a failed solve: a batch reports per entry)."""
        solver = self.cls(self.problem, **self.init)
        solver.setup(*self.setup_args, **self.setup_kwargs)
        solver.error_on_fail = False
        return solver

    def to_bytes(self) -> bytes:
        """The spec pickled (the problem's CasADi expressions in one shared context)."""
        return pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL)
