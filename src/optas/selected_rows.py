"""Rows whose terms are chosen when the problem is solved, and checked in full afterwards.

Some constraints are a minimum over very many terms: the distance between two links is the smallest
over every pair of their balls, the distance to a point cloud the smallest over thousands of points.
Stated in full they make a problem whose derivatives cost far more than the few terms that decide
the answer. A :class:`SelectedRows` states each such row over a few *slots* — parameters of the
problem that the solver fills, before each solve, with the terms nearest at the seed — and checks
the answer against every term afterwards. When a term left out is broken, the solver fills the
slots again at that answer and solves again from it (:data:`MAX_ROUNDS` at most), so an answer
called solved holds the full set.

The problem only describes: a :class:`SelectedRows` keeps no state of its own (a point cloud given
to ``reset_parameters`` lives in the solver's :meth:`~SelectedRows.new_state`).
"""

from __future__ import annotations

import abc
from typing import Any, List, NamedTuple, Optional

import numpy as np

#: solves per ``solve()`` at most: the first, and re-solves after a check found a term left out broken
MAX_ROUNDS = 4


class Shortfall(NamedTuple):
    """A row of the full set below its bound at an answer.

    Attributes:
        amount: by how much (m), > 0.
        words: which row, in words (``"panda_hand to panda_link3 at step 4: distance 0.002 m, margin 0.01 m"``).
        resolvable: False for a row no decision can change (it depends on parameters only): solving
            again cannot help.
    """

    amount: float
    words: str
    resolvable: bool = True


class SelectedRows(abc.ABC):
    """A family of constraint rows over slots that the solver fills at solve time (module docstring)."""

    #: what the rows are, for messages ("self-collision of 'kuka'")
    what: str = "selected rows"

    def bind(self, opt: Any) -> None:  # noqa: B027  (optional hook)
        """Called once by the problem that holds these rows (to build functions of its ``x`` and ``p``)."""

    def new_state(self) -> Any:
        """A solver's own state for these rows (e.g. the point cloud it was given); ``None`` by default."""
        return None

    def input_labels(self) -> List[str]:
        """Keys of ``reset_parameters`` that these rows take themselves (a point cloud's name)."""
        return []

    def set_input(self, state: Any, label: str, value: Any) -> None:  # noqa: B027
        """Take the value of one of :meth:`input_labels` (``reset_parameters``)."""

    def reset_inputs(self, state: Any) -> None:  # noqa: B027
        """``reset_parameters`` was called without these rows' inputs: back to their defaults."""

    @abc.abstractmethod
    def prepare(self, state: Any, x: np.ndarray, p: np.ndarray) -> None:
        """Fill the slots (their entries of the stacked parameters ``p``, in place) for the point ``x``."""

    @abc.abstractmethod
    def check(self, state: Any, x: np.ndarray, p: np.ndarray, tol: float) -> Optional[Shortfall]:
        """The worst row of the full set below its bound by more than ``tol`` at ``x`` (``None``: all hold)."""


class ParameterRows(SelectedRows):
    """Rows that depend on parameters only (a link nothing moves, against an obstacle that moves):
    no decision can change them, so they are not part of the problem; each solve checks them, and a
    broken one fails the solve by name (the answer still solves the rest).

    Args:
        g: the rows (column, SX of the parameters only).
        lower: their lower bounds (column, numbers or SX of the parameters).
        names: each row in words.
    """

    def __init__(self, g: Any, lower: Any, names: List[str], what: str):
        self._g, self._lower, self.names, self.what = g, lower, list(names), what

    def bind(self, opt: Any) -> None:
        import casadi as cs

        self._f = cs.Function("parameter_rows", [opt.p], [self._g - self._lower])

    def prepare(self, state: Any, x: np.ndarray, p: np.ndarray) -> None:
        return None

    def check(self, state: Any, x: np.ndarray, p: np.ndarray, tol: float) -> Optional[Shortfall]:
        gap = -np.asarray(self._f(p)).ravel()
        k = int(np.argmax(gap)) if gap.size else 0
        if not gap.size or not gap[k] > tol:
            return None
        return Shortfall(float(gap[k]), f"{self.names[k]} is {gap[k]:.3g} m short of its margin; it depends on "
                                        "parameters only: no decision can change it", resolvable=False)
