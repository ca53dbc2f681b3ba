"""Low-overhead numeric evaluation of CasADi Functions for backends that call them in Python loops.

Calling a ``casadi.Function`` with NumPy arrays costs tens of microseconds of
argument conversion, which dominates a small control-loop problem solved by a
Python-level optimiser (SciPy) that evaluates it dozens of times per solve.
:class:`BufferedFunction` binds preallocated NumPy arrays to the Function's
inputs and outputs once (``Function.buffer``), so an evaluation is a copy
into the input arrays and a call into C (well under a microsecond of overhead).

Outputs are the *structural nonzeros* in CasADi's column-major (CSC) order;
:class:`SparsityPattern` gives the matching row/column indexes so a caller can
build a ``scipy.sparse`` matrix or scatter into a dense one without ever
densifying through CasADi.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Union, cast

import casadi as cs
import numpy as np


class SparsityPattern:
    """Row/column indexes and CSC arrays of a CasADi sparsity, computed once."""

    def __init__(self, sp: cs.Sparsity):
        self.shape = (sp.size1(), sp.size2())
        self.nnz = sp.nnz()
        self.indptr = np.asarray(sp.colind(), dtype=np.int64)
        self.indices = np.asarray(sp.row(), dtype=np.int64)
        self.rows = self.indices
        self.cols = np.repeat(np.arange(self.shape[1], dtype=np.int64), np.diff(self.indptr))

    def csc(self, data: np.ndarray) -> Any:
        """A ``scipy.sparse.csc_matrix`` with this pattern (explicit zeros kept, so the structure is fixed)."""
        import scipy.sparse as sps

        return sps.csc_matrix((np.array(data, dtype=float), self.indices.copy(), self.indptr.copy()),
                              shape=self.shape)

    def csr(self, data: np.ndarray) -> Any:
        """A ``scipy.sparse.csr_matrix`` with this pattern."""
        return self.csc(data).tocsr()

    def dense(self, data: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
        """Scatter ``data`` into a dense array (``out`` reused when given)."""
        if out is None:
            out = np.zeros(self.shape)
        out[self.rows, self.cols] = data
        return out


class BufferedFunction:
    """A CasADi Function evaluated in place on preallocated NumPy arrays.

    Args:
        fn: the Function; outputs may be sparse.
        inputs: arrays to bind instead of fresh ones, by input index (``None`` entries get
            fresh ones); an array of another function's outputs chains the two without a copy.
            A sparse input must be given one: its nonzeros, in CasADi's order.
        outputs: the same for outputs.

    ``inputs[i]`` are the input arrays (write into them, or pass values to
    :meth:`__call__`); ``outputs[j]`` hold the nonzeros of output ``j`` after a
    call; ``patterns[j]`` is output ``j``'s :class:`SparsityPattern`.
    """

    def __init__(self, fn: cs.Function, inputs: Optional[Dict[int, np.ndarray]] = None,
                 outputs: Optional[Dict[int, np.ndarray]] = None):
        self.fn = fn
        inputs, outputs = inputs or {}, outputs or {}
        for i in range(fn.n_in()):
            if i not in inputs and fn.nnz_in(i) != fn.numel_in(i):
                raise ValueError(f"BufferedFunction: input {i} of {fn.name()} is sparse; bind an array of its "
                                 "nonzeros")
        self.inputs: List[np.ndarray] = [_bindable(inputs[i], fn.nnz_in(i), fn.name_in(i)) if i in inputs
                                         else np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outputs: List[np.ndarray] = [_bindable(outputs[j], fn.nnz_out(j), fn.name_out(j)) if j in outputs
                                          else np.zeros(fn.nnz_out(j)) for j in range(fn.n_out())]
        self.patterns: List[SparsityPattern] = [SparsityPattern(fn.sparsity_out(j)) for j in range(fn.n_out())]
        self._buffer, self._trigger = fn.buffer()
        for i, a in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(a))  # type: ignore[arg-type]  # NumPy's stubs: a buffer on 3.12+
        for j, a in enumerate(self.outputs):
            self._buffer.set_res(j, memoryview(a))  # type: ignore[arg-type]

    def __call__(self, *args: Union[np.ndarray, Sequence[float], None]) -> List[np.ndarray]:
        """Copy ``args`` (``None`` keeps the current content) into the inputs, evaluate, return the outputs.

        The returned arrays are the internal buffers: copy them if they must
        survive the next call.
        """
        for a, v in zip(self.inputs, args):
            if v is not None:
                a[:] = v
        self._trigger()
        return self.outputs

    def run(self) -> int:
        """Evaluate on the bound arrays; return the function's return code (0: success).

        A generated function reports failure only through this code (its outputs then keep
        their previous values), so every caller that can fail must read it.
        """
        self._trigger()
        return cast(int, self._buffer.ret())

    def stats(self) -> dict:
        """The function's statistics of the last evaluation (a plugin's ``return_status``, ``iter_count``, ...)."""
        return cast(dict, self._buffer.stats())


def _bindable(a: np.ndarray, size: int, name: str) -> np.ndarray:
    if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.size == size):
        raise ValueError(f"BufferedFunction: the array bound to {name!r} must be {size} contiguous float64 values")
    return a
