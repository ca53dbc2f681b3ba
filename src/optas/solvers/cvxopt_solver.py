"""CVXOPT backend for QPs: ``min ½xᵀPx + qᵀx`` s.t. ``G x ≤ h``, ``A x = b``.

Rows whose lower and upper bounds are equal (equality constraints, and
variables fixed by ``lbx = ubx``) become ``A x = b``; every other finite side
of a row is one row of ``G x ≤ h`` (``-row ≤ -lb`` for a lower side), and an
infinite side is dropped. The data come from one CasADi Function built at
setup and evaluated on preallocated buffers; the sparse CVXOPT matrices are
assembled from CasADi's fixed nonzero pattern, never through a dense matrix.

CVXOPT has no persistent solver object (each ``qp`` call factorises afresh),
so there is nothing to update in place or warm start.
"""

from __future__ import annotations

from typing import Optional, cast

import casadi as cs
import numpy as np

from ..exceptions import SolverNotAvailableError
from ..optimization import Optimization
from ._numeric import BufferedFunction
from .base import Solver, qp_unsupported_reason
from .status import LAST_ITERATE, SEED, SOLUTION, BackendReport

_DEFAULT_OPTIONS = {"show_progress": False}


def _import_cvxopt():
    try:
        import cvxopt
        import cvxopt.solvers  # noqa: F401
    except ImportError as e:  # pragma: no cover - cvxopt is a test dependency
        raise SolverNotAvailableError("CVXOPTSolver needs the 'cvxopt' package: pip install cvxopt") from e
    return cvxopt


class CVXOPTSolver(Solver):
    """Solve a QP (quadratic cost, linear constraints, continuous variables) with ``cvxopt.solvers.qp``."""

    iterations_key = "iterations"

    @classmethod
    def unsupported_reason(cls, opt: Optimization) -> Optional[str]:
        """CVXOPT takes quadratic costs with linear constraints only."""
        return qp_unsupported_reason(opt)

    def setup(self, solver_settings: Optional[dict] = None) -> "CVXOPTSolver":
        """Prepare the data function once.

        Args:
            solver_settings: CVXOPT options (``show_progress``, ``maxiters``, ``abstol``,
                ``reltol``, ``feastol``, ``refinement``); ``show_progress`` defaults to False.
                A ``"solver"`` key is passed as ``qp(..., solver=...)`` (e.g. ``"mosek"``).
        """
        self._cvxopt = _import_cvxopt()
        options = dict(solver_settings or {})
        self._qp_solver = options.pop("solver", None)
        self._options = {**_DEFAULT_OPTIONS, **options}
        H, h, A, lba, uba = self.opt.qp_function(bounds_as_rows=True).call([self.opt.p])
        self._data = BufferedFunction(cs.Function("cvxopt_data", [self.opt.p],
                                                  [H, cs.densify(h), A, cs.densify(lba), cs.densify(uba)]))
        self._H_pattern, self._A_pattern = self._data.patterns[0], self._data.patterns[2]
        self._m = A.shape[0]
        self._finish_setup()
        return self

    def _fail(self, failure: str) -> np.ndarray:
        self._report = BackendReport(False, None, {}, SEED, self.iterations_key, failure=failure)
        return cast(np.ndarray, self._x0.copy())

    def _solve(self) -> np.ndarray:
        cvx = self._cvxopt
        n = self.opt.nx
        Hx, q, Ax, lba, uba = (a.copy() for a in self._data(self._p))
        if not (np.all(np.isfinite(Hx)) and np.all(np.isfinite(q)) and np.all(np.isfinite(Ax))):
            return self._fail("numerical error: problem data not finite (NaN or inf in P, q or A at these parameters)")

        eq = np.isfinite(lba) & (lba == uba)
        up = np.isfinite(uba) & ~eq
        lo = np.isfinite(lba) & ~eq
        n_eq, n_up, n_lo = int(eq.sum()), int(up.sum()), int(lo.sum())

        def index(mask: np.ndarray, offset: int = 0) -> np.ndarray:
            out = np.full(self._m, -1, dtype=np.int64)
            out[mask] = offset + np.arange(int(mask.sum()))
            return out

        rows, cols = self._A_pattern.rows, self._A_pattern.cols
        P = cvx.spmatrix(Hx.tolist(), self._H_pattern.rows.tolist(), self._H_pattern.cols.tolist(), (n, n))
        args = {"P": P, "q": cvx.matrix(q, (n, 1))}
        if n_up + n_lo:
            iu, il = index(up)[rows], index(lo, n_up)[rows]
            ku, kl = iu >= 0, il >= 0
            G = cvx.spmatrix(np.concatenate([Ax[ku], -Ax[kl]]).tolist(),
                             np.concatenate([iu[ku], il[kl]]).tolist(),
                             np.concatenate([cols[ku], cols[kl]]).tolist(), (n_up + n_lo, n))
            args["G"] = G
            args["h"] = cvx.matrix(np.concatenate([uba[up], -lba[lo]]), (n_up + n_lo, 1))
        if n_eq:
            ie = index(eq)[rows]
            ke = ie >= 0
            args["A"] = cvx.spmatrix(Ax[ke].tolist(), ie[ke].tolist(), cols[ke].tolist(), (n_eq, n))
            args["b"] = cvx.matrix(lba[eq], (n_eq, 1))
        try:
            sol = cvx.solvers.qp(**args, solver=self._qp_solver, options=dict(self._options))
        except (ValueError, ArithmeticError, TypeError) as e:
            # e.g. "Rank(A) < p or Rank([P; A; G]) < n": redundant equalities or an unbounded direction
            return self._fail(f"backend error: cvxopt: {e}")
        stats = {k: sol.get(k) for k in ("status", "iterations", "primal objective", "dual objective", "gap",
                                         "relative gap", "primal infeasibility", "dual infeasibility")}
        stats["return_status"] = sol["status"]
        converged = sol["status"] == "optimal"
        x = sol["x"]
        if x is None:
            self._report = BackendReport(False, sol["status"], stats, SEED, self.iterations_key)
            return cast(np.ndarray, self._x0.copy())
        self._report = BackendReport(converged, sol["status"], stats, SOLUTION if converged else LAST_ITERATE,
                                     self.iterations_key)
        return np.array(x).flatten()
