"""Batch inputs as stacked matrices: one row per entry, in the problem's ``x`` or ``p`` order.

Two spellings are accepted, for parameters and seeds alike:

* a sequence of N dicts, each what ``reset_parameters`` / ``reset_initial_seed``
  takes (missing labels are zero, as there);
* a dict of arrays with a leading batch axis N: ``{"target": array (N, 3)}``,
  ``{"kuka/q": array (N, 7)}``, ``{"R": array (N, 3, 3)}``.

Every key, shape and value is checked as the reset methods check them, with
the entry's index in the message; a NaN or inf in a parameter the problem uses
fails that entry, as it fails ``solve()`` after ``reset_parameters``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Dict, Mapping, Optional, Sequence, Union

import numpy as np

from ..exceptions import ShapeError
from ..layout import Slot

if TYPE_CHECKING:
    from ..solvers.base import Solver

Batch = Union[Sequence[Mapping[str, object]], Mapping[str, object]]


def batch_size(params: Batch) -> int:
    """N of a batch in either spelling."""
    if isinstance(params, Mapping):
        sizes = {k: len(np.asarray(v)) for k, v in params.items()}
        if not sizes:
            raise ValueError("an empty dict of arrays has no batch size; give at least one label")
        n = set(sizes.values())
        if len(n) != 1:
            raise ShapeError(f"the arrays of a batch must share their leading axis N; got {sizes}")
        return n.pop()
    return len(params)


def stack(solver: Solver, values: Optional[Batch], n: int, parameters: bool,
          refused: Optional[Dict[int, str]] = None) -> np.ndarray:
    """``n × size`` rows of stacked ``p`` (``parameters``) or ``x`` for ``values`` (``None``: the
    solver's current values on every row).

    ``refused``: where non-finite values the problem uses are recorded (entry → what is wrong, the
    value left zero) instead of raising, as ``reset_parameters`` records them for ``solve()``."""
    refuse = refused is None

    def write(i: int, target: np.ndarray, entry: Mapping[str, object]) -> None:
        texts = solver._write_dict(target, entry, parameters, refuse)
        if texts and refused is not None:
            refused[i] = "; ".join([refused[i], *texts] if i in refused else texts)

    size = solver.opt.np if parameters else solver.opt.nx
    if values is None:
        current = solver._p if parameters else solver._x0
        return np.tile(current, (n, 1))
    if not isinstance(values, Mapping):
        if len(values) != n:
            raise ShapeError(f"{'params' if parameters else 'seeds'}: {len(values)} entries for a batch of {n}")
        out = np.zeros((n, size))
        for i, entry in enumerate(values):
            try:
                write(i, out[i], entry)
            except (KeyError, ValueError, TypeError) as e:
                raise type(e)(f"entry {i}: {e}") from None
        return out
    if batch_size(values) != n:
        raise ShapeError(f"{'params' if parameters else 'seeds'}: {batch_size(values)} entries for a batch of {n}")
    out = np.zeros((n, size))
    layout = solver.layout
    for key, array in values.items():
        a = np.asarray(array, dtype=float)
        slot = layout.p_slot(key) if parameters else layout.x_slot(key)
        flat = _columns(a, slot, n) if slot is not None else None
        if slot is not None and flat is not None and np.isfinite(flat).all():
            out[:, slot.start:slot.start + slot.size] = flat  # one copy for the whole batch
            continue
        for i in range(n):  # the reset methods' checks, entry by entry (unknown keys, shapes, NaN rules)
            try:
                write(i, out[i], {key: a[i]})
            except (KeyError, ValueError, TypeError) as e:
                raise type(e)(f"entry {i}: {e}") from None
    return out


def _columns(a: np.ndarray, slot: Slot, n: int) -> Optional[np.ndarray]:
    """``n × size`` column-major rows of ``a`` (N entries of one label) when its shape is one the
    reset methods take without a per-entry decision; ``None`` otherwise."""
    m, k = slot.shape
    if slot.rows is not None or a.shape[0] != n:
        return None
    if a.shape[1:] == (m, k):
        return np.ascontiguousarray(a.transpose(0, 2, 1)).reshape(n, m * k)
    if (m == 1 or k == 1) and a.reshape(n, -1).shape[1] == m * k and a.ndim <= 3:
        return np.asarray(a.reshape(n, m * k))
    return None
