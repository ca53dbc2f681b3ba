"""Public solver classes. Each backend lives in its own module under :mod:`optas.solvers`.

Set up once, then, in a loop: ``reset_initial_seed`` / ``reset_parameters`` →
``solve()`` → a dict of results by label.
"""

from .solvers.base import Solver
from .solvers.casadi_solver import CasADiSolver

__all__ = ["Solver", "CasADiSolver"]
