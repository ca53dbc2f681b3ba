"""Public solver classes. Each backend lives in its own module under :mod:`optas.solvers`.

Set up once, then, in a loop: ``reset_initial_seed`` / ``reset_parameters`` →
``solve()`` → a dict of results by label. See ``docs/solvers.md`` for how to
add a backend.
"""

from .solvers.base import Solver
from .solvers.casadi_solver import CasADiSolver
from .solvers.cvxopt_solver import CVXOPTSolver
from .solvers.osqp_solver import OSQPSolver
from .solvers.scipy_solver import ScipyMinimizeSolver

__all__ = ["Solver", "CasADiSolver", "OSQPSolver", "CVXOPTSolver", "ScipyMinimizeSolver"]
