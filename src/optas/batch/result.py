"""The answers of a batch, in input order: a sequence of ``solve()``-like dicts and arrays over N."""

from __future__ import annotations

from typing import Dict, List, Sequence

import casadi as cs
import numpy as np

from ..layout import Layout


class BatchResult(Sequence):
    """N answers of :meth:`Solver.solve_batch`, in input order.

    ``result[i]`` is the dict ``solve()`` returns (every decision variable and model state by
    label, as ``casadi.DM``), made when asked for.

    Attributes:
        success: N bools: the entry converged and holds its constraints (as ``did_solve()``).
        status: N texts (as :attr:`SolveStatus.status`; ``"worker crashed"`` for an entry whose
            worker died every time it was tried).
        iterations: N iteration counts (``-1`` where the backend gives none, and for entries the
            control-loop fast path solved: reading its statistics would cost more than some solves).
        max_violation: N scaled violations of the returned points.
        x: ``N × nx`` stacked decision variables; ``p``: ``N × np`` stacked parameters.
        stats: the engine, its workers, solver builds per worker, retries, restarts, chunks,
            wall time (s) and throughput (solves/s).
    """

    def __init__(self, layout: Layout, x: np.ndarray, p: np.ndarray, success: np.ndarray, status: List[str],
                 iterations: np.ndarray, max_violation: np.ndarray, stats: Dict):
        self.layout = layout
        self.x, self.p = x, p
        self.success, self.status = success, status
        self.iterations, self.max_violation = iterations, max_violation
        self.stats = stats
        self._outputs = dict(layout.outputs)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        xp = np.concatenate([self.x[i], self.p[i]])
        return {label: cs.DM(xp[idx]) for label, idx in self.layout.outputs}

    def stack(self, label: str) -> np.ndarray:
        """Every entry's value of ``label`` (a decision variable or model state name), ``N × m × n``
        (``N × m`` for a column)."""
        idx = self._outputs.get(label)
        if idx is None:
            from ..exceptions import unknown_name

            raise unknown_name("result label", label, self._outputs)
        xp = np.hstack([self.x, self.p])
        out = xp[:, idx]
        return out[:, :, 0] if out.shape[2] == 1 else out

    @property
    def solved_fraction(self) -> float:
        """The fraction of entries solved."""
        return float(np.mean(self.success)) if len(self) else 1.0

    def __repr__(self) -> str:
        s = self.stats
        return (f"BatchResult({len(self)} entries, {int(np.sum(self.success))} solved, engine={s.get('engine')!r}, "
                f"workers={s.get('workers')}, {s.get('solves_per_s', 0):.0f} solves/s)")
