"""optas: optimization-based task specification for robotics.

``import optas`` gives CasADi's public names (``optas.SX``, ``optas.DM``,
``optas.vertcat``, ...), NumPy as ``optas.np``, the models, the builder, the
solvers and every spatial-maths function. Heavy optional stacks (VTK,
PyBullet, ROS, matplotlib) are imported only where they are used.
"""

from casadi import *  # noqa: F401,F403  (the published package re-exports CasADi)
import casadi as cs  # noqa: F401
import numpy as np  # noqa: F401
from typing import TYPE_CHECKING

from ._version import __version__  # noqa: F401  (optas.__version__)
from . import spatialmath, sx_container, models  # noqa: F401
from .spatialmath import *  # noqa: F401,F403
from .spatialmath import pi  # noqa: F401  (CasADi's pi is the same number)
from .linalg import det  # noqa: F401  (same value as casadi.det, smaller SX graphs)
from .models import Model, RobotModel, TaskModel  # noqa: F401
from .utils import clip, deg2rad, rad2deg  # noqa: F401
from .solvers.batch_hook import install_batch_runner as _install_batch_runner


def _solve_batch(solver, params, seeds=None, **options):
    """``solver.solve_batch``: :mod:`optas.batch` imports the solvers, so a solver cannot import it;
    this package, above both, hands it to them, loaded on first use (``import optas`` stays light)."""
    from .batch import solve_batch

    return solve_batch(solver, params, seeds, **options)


_install_batch_runner(_solve_batch)
del _install_batch_runner, _solve_batch

if TYPE_CHECKING:  # the lazy names below, as type checkers (and editors) should see them
    from . import builder, optimization, robots, solver, templates, visualize  # noqa: F401
    from .builder import OptimizationBuilder  # noqa: F401
    from .solver import CasADiSolver, CVXOPTSolver, OSQPSolver, ScipyMinimizeSolver  # noqa: F401
    from .visualize import Visualizer  # noqa: F401

_LAZY = {
    "OptimizationBuilder": ("builder", "OptimizationBuilder"),
    "CasADiSolver": ("solver", "CasADiSolver"),
    "OSQPSolver": ("solver", "OSQPSolver"),
    "CVXOPTSolver": ("solver", "CVXOPTSolver"),
    "ScipyMinimizeSolver": ("solver", "ScipyMinimizeSolver"),
    "Visualizer": ("visualize", "Visualizer"),
}
_SUBMODULES = ("builder", "optimization", "solver", "visualize", "templates", "robots")


def __getattr__(name):
    import importlib

    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(f".{module}", __name__), attr)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        value = importlib.import_module(f".{name}", __name__)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'optas' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_SUBMODULES))
