"""Symbolic linear algebra with smaller expression graphs than CasADi's defaults.

``optas.det`` replaces ``casadi.det`` (which ``import optas`` re-exports): the
same value for every input, but for a symbolic ``SX`` matrix the determinant
is built so that its derivatives are cheap. That matters in the control loop:
a manipulability cost ``sqrt(det(J Jᵀ))`` is differentiated twice on every
solver iteration.
"""

from __future__ import annotations

import itertools
from typing import Any, Dict, Tuple

import casadi as cs
import numpy as np

__all__ = ["det"]

#: Up to this size an SX determinant is the shared-minor expansion (n·2ⁿ⁻¹
#: products); above it, CasADi's own expansion.
MAX_SHARED_MINOR_SIZE = 8


def det(A: Any) -> Any:
    """Determinant of the square matrix ``A`` (any CasADi type, a NumPy array or nested lists).

    For ``SX`` up to 8×8 the Laplace expansion is built bottom-up with every
    minor shared: the minor on rows ``0..k`` and a column subset ``S`` is
    formed once from the minors on rows ``0..k-1``. That is exact and free of
    divisions (no pivoting, no NaN where a leading minor vanishes) and, for a
    6×6 ``J Jᵀ``, gives about a third of the instructions of ``casadi.det``,
    and of its Hessian.
    """
    if isinstance(A, cs.SX) and A.is_square() and 1 <= A.size1() <= MAX_SHARED_MINOR_SIZE:
        return _shared_minor_det(A)
    if isinstance(A, (list, tuple)):
        A = np.asarray(A, dtype=float)  # casadi.det takes no nested lists
    return cs.det(A)


def _shared_minor_det(A: cs.SX) -> cs.SX:
    n = A.size1()
    sp = A.sparsity()
    # minors[S]: determinant of rows 0..k-1 and the sorted columns S (k = |S|).
    minors: Dict[Tuple[int, ...], Any] = {(): 1}
    for k in range(n):
        row = {c: A[k, c] for c in range(n) if sp.has_nz(k, c)}
        nxt: Dict[Tuple[int, ...], Any] = {}
        for S in itertools.combinations(range(n), k + 1):
            acc: Any = 0
            for i, c in enumerate(S):
                sub = minors.get(S[:i] + S[i + 1:])
                if c not in row or sub is None:
                    continue
                # Expansion along the last row k of the (k+1)×(k+1) minor: sign (-1)^(k + i).
                term = row[c] * sub
                acc = acc - term if (k + i) % 2 else acc + term
            if not (isinstance(acc, int) and acc == 0):
                nxt[S] = acc
        minors = nxt
    return cs.SX(minors.get(tuple(range(n)), 0))
