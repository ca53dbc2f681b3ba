"""Base model and task models: named vector trajectories with limits."""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence

import casadi as cs
import numpy as np

from ..exceptions import ShapeError


def _as_time_derivs(time_derivs) -> List[int]:
    if isinstance(time_derivs, (int, np.integer)):
        time_derivs = [int(time_derivs)]
    out = [int(d) for d in time_derivs]
    if any(d < 0 for d in out):
        raise ValueError(f"time derivatives must be non-negative integers, got {out}")
    return out


class Model:
    """A model: a ``dim``-dimensional state trajectory and its time derivatives.

    ``dlim`` maps a time-derivative order to ``(lower, upper)`` limits, each a
    scalar or a ``dim`` vector, in the model's units (per second per order).
    """

    def __init__(self, name: str, dim: int, time_derivs: Sequence[int], symbol: str,
                 dlim: Optional[Dict[int, Sequence]], T: Optional[int]):
        if not isinstance(name, str) or not name or "/" in name:
            raise ValueError(f"model name must be a non-empty string without '/', got {name!r}")
        self.name = name
        self.dim = int(dim)
        self.time_derivs = _as_time_derivs(time_derivs)
        self.symbol = symbol
        # Kept as given (lists stay lists), as the published package keeps them; see get_limits.
        self.dlim = {int(d): _limit_pair(d, lim, name) for d, lim in (dlim or {}).items()}
        self.T = T

    def get_name(self) -> str:
        """The model's name (prefix of all its variable labels)."""
        return self.name

    def state_name(self, time_deriv: int) -> str:
        """Label of the state of order ``time_deriv``, e.g. ``"kuka/dq"``."""
        self._check_time_deriv(time_deriv)
        return f"{self.name}/{'d' * time_deriv}{self.symbol}"

    def state_optimized_name(self, time_deriv: int) -> str:
        """Label of the decision variable of that state, e.g. ``"kuka/q/x"``."""
        return self.state_name(time_deriv) + "/x"

    def state_parameter_name(self, time_deriv: int) -> str:
        """Label of the parameter part of that state, e.g. ``"kuka/q/p"``."""
        return self.state_name(time_deriv) + "/p"

    def _check_time_deriv(self, time_deriv: int) -> None:
        if time_deriv not in self.time_derivs:
            raise ValueError(
                f"model {self.name!r} has no time derivative {time_deriv}; it was given time_derivs={self.time_derivs}"
            )

    def get_limits(self, time_deriv: int):
        """``dlim[time_deriv]``: the ``(lower, upper)`` limits of order ``time_deriv`` as given to the model.

        Each side is a scalar (all ``dim`` entries) or a ``dim`` vector, in the
        model's units (per second per order).
        """
        if time_deriv not in self.dlim:
            raise ValueError(
                f"model {self.name!r} has no limits for time derivative {time_deriv}; "
                f"limits are given for orders {sorted(self.dlim)}"
            )
        return self.dlim[time_deriv]

    def in_limit(self, x, time_deriv: int):
        """``DM(1)`` when every entry of ``x`` (``dim``×n) lies within the limits of order ``time_deriv``,
        else ``DM(0)``.

        Symbolic ``x`` gives the symbolic test.
        """
        lo, up = self.get_limits(time_deriv)
        lo, up = _broadcast(lo, self.dim, "lower"), _broadcast(up, self.dim, "upper")
        x = cs.horzcat(x)
        if x.shape[0] != self.dim:
            raise ShapeError(f"in_limit: expected {self.dim} rows for model {self.name!r}, got {x.shape}")
        return cs.logic_and(cs.logic_all(cs.repmat(lo, 1, x.shape[1]) <= x),
                            cs.logic_all(x <= cs.repmat(up, 1, x.shape[1])))


def _limit_pair(time_deriv, lim, name: str):
    """``lim`` itself when it is a ``(lower, upper)`` pair."""
    try:
        n = len(lim)
    except TypeError:
        n = None
    if n != 2:
        raise ShapeError(f"model {name!r}: dlim[{time_deriv}] must be a pair (lower, upper), got {lim!r}")
    return lim


def _broadcast(value, dim: int, what: str) -> cs.DM:
    v = cs.DM(np.asarray(value, dtype=float)) if not isinstance(value, cs.DM) else value
    if v.numel() == 1:
        return cs.DM.ones(dim) * float(v)
    if v.numel() != dim:
        raise ShapeError(f"{what} limit must be a scalar or have {dim} entries, got {v.shape}")
    return cs.vec(v)


class TaskModel(Model):
    """A task-space (or any vector) trajectory: a point mass, a path, a control signal.

    ``is_discrete=True`` makes its decision variables integer.
    """

    def __init__(self, name: str, dim: int, time_derivs: Sequence[int] = (0,), symbol: str = "y",
                 dlim: Optional[Dict[int, Sequence]] = None, T: Optional[int] = None,
                 is_discrete: bool = False):
        super().__init__(name, dim, time_derivs, symbol, dlim, T)
        self.is_discrete = bool(is_discrete)
