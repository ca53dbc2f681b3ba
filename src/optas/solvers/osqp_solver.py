"""OSQP (≥ 1.0) backend for QPs: ``min ½xᵀPx + qᵀx`` s.t. ``l ≤ A x ≤ u``.

The OSQP object is set up once. The problem data come from one CasADi
Function ``p → (triu(P) nonzeros, q, A nonzeros, l, u)`` built at setup; its
outputs keep CasADi's fixed sparsity, so the ``scipy.sparse`` CSC matrices are
built once and a parameter change is an in-place ``update(q=, l=, u=, Px=, Ax=)``
with data arrays in that same nonzero order. Matrices are only re-sent (which
makes OSQP refactorise) when they depend on the parameters and have changed.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, cast

import casadi as cs
import numpy as np

from ..exceptions import SolverNotAvailableError
from ..optimization import Optimization
from ._numeric import BufferedFunction
from .base import Solver, qp_unsupported_reason
from .status import LAST_ITERATE, SEED, SOLUTION, BackendReport

#: OSQP 0.6 setting names (used by scripts written for the published package) → OSQP 1.x names
_RENAMED_SETTINGS = {"polish": "polishing", "warm_start": "warm_starting"}

#: defaults tight enough to agree with interior-point/active-set solvers to ~1e-6
# No polishing by default: OSQP 1.x prints a line per solve about it even with verbose=False.
_DEFAULT_SETTINGS = {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": False}


def _import_osqp():
    try:
        import osqp
    except ImportError as e:  # pragma: no cover - osqp is a test dependency
        raise SolverNotAvailableError("OSQPSolver needs the 'osqp' package (≥ 1.0): pip install 'osqp>=1'") from e
    major = int(str(getattr(osqp, "__version__", "0")).split(".")[0] or 0)
    if major < 1:  # pragma: no cover
        raise SolverNotAvailableError(f"OSQPSolver needs osqp ≥ 1.0, found {osqp.__version__}: pip install -U osqp")
    return osqp


class OSQPSolver(Solver):
    """Solve a QP (quadratic cost, linear constraints, continuous variables) with OSQP.

    Variable bounds become identity rows of ``A``; an equality is a row with ``l = u``.
    """

    iterations_key = "iter"

    @classmethod
    def unsupported_reason(cls, opt: Optimization) -> Optional[str]:
        """OSQP takes quadratic costs with linear constraints only (never drops a constraint)."""
        return qp_unsupported_reason(opt)

    def setup(self, use_warm_start: bool = True, settings: Optional[dict] = None) -> "OSQPSolver":
        """Create the OSQP object once.

        Args:
            use_warm_start: start each solve from the seed (:meth:`reset_initial_seed`) and the
                previous successful solve's dual variables; when False every solve is a cold start.
            settings: OSQP settings (``eps_abs``, ``max_iter``, ``verbose``, ...); OSQP 0.6 names
                ``polish``/``warm_start`` are accepted. Defaults: ``verbose=False``,
                ``eps_abs=eps_rel=1e-7``, ``polishing=False`` (OSQP 1.x prints on every polished solve),
                unless given here.
        """
        osqp = _import_osqp()
        import scipy.sparse  # noqa: F401  (fail early if SciPy is missing)

        user: Dict[Any, Any] = {_RENAMED_SETTINGS.get(k, k): v for k, v in dict(settings or {}).items()}
        self._settings: Dict[str, Any] = {**_DEFAULT_SETTINGS, "warm_starting": bool(use_warm_start), **user}
        self._use_warm_start = bool(use_warm_start)
        self._infinity = float(osqp.constant("OSQP_INFTY"))
        status_enum = getattr(osqp, "SolverStatus", None)
        self._solved_val = (int(status_enum.OSQP_SOLVED) if status_enum is not None
                            else int(osqp.constant("OSQP_SOLVED")))

        opt = self.opt
        H, h, A, lba, uba = opt.qp_function(bounds_as_rows=True).call([opt.p])
        P = cs.triu(0.5 * (H + H.T))  # OSQP reads the upper triangle of ½xᵀPx's P
        self._data = BufferedFunction(cs.Function("osqp_data", [opt.p],
                                                  [P, cs.densify(h), A, cs.densify(lba), cs.densify(uba)]))
        self._P_pattern, self._A_pattern = self._data.patterns[0], self._data.patterns[2]
        self._matrices_depend_on_p = bool(opt.np) and bool(cs.depends_on(cs.vertcat(cs.vec(P), cs.vec(A)), opt.p))
        self._m = A.shape[0]

        Px, q, Ax, l, u = (a.copy() for a in self._data(self._p))  # noqa: E741  (OSQP's names: l <= Ax <= u)
        self._Px, self._Ax = Px, Ax
        self._osqp = osqp.OSQP()
        self._osqp.setup(self._P_pattern.csc(Px), q, self._A_pattern.csc(Ax), self._clip(l), self._clip(u),
                         **self._settings)
        self.num_backend_builds = getattr(self, "num_backend_builds", 0) + 1
        self._y: Optional[np.ndarray] = None
        self._result = None
        self._finish_setup()
        return self

    def _clip(self, v: np.ndarray) -> np.ndarray:
        return cast(np.ndarray, np.clip(v, -self._infinity, self._infinity))

    def _fail(self, failure: str) -> np.ndarray:
        self._report = BackendReport(False, None, {}, SEED, self.iterations_key, failure=failure)
        return cast(np.ndarray, self._x0.copy())

    def _forget_warm_start(self) -> None:
        """Duals of a failed solve are no warm start."""
        self._y = None

    def _solve(self) -> np.ndarray:
        Px, q, Ax, l, u = self._data(self._p)  # noqa: E741  (OSQP's names: l <= Ax <= u)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(Px)) and np.all(np.isfinite(Ax))):
            return self._fail("numerical error: problem data not finite (NaN or inf in P, q or A at these parameters)")
        update = {"q": q.copy(), "l": self._clip(l), "u": self._clip(u)}
        if self._matrices_depend_on_p:
            if not np.array_equal(Px, self._Px):
                self._Px = Px.copy()
                update["Px"] = self._Px
            if not np.array_equal(Ax, self._Ax):
                self._Ax = Ax.copy()
                update["Ax"] = self._Ax
        self._osqp.update(**update)
        if self._use_warm_start:
            y = self._y if self._y is not None else np.zeros(self._m)
            self._osqp.warm_start(x=self._x0, y=y)
        r = self._osqp.solve(raise_error=False)
        info = r.info
        self._result = r
        stats = {k: getattr(info, k) for k in ("status", "status_val", "status_polish", "iter", "obj_val",
                                               "prim_res", "dual_res", "run_time", "solve_time")}
        stats["return_status"] = info.status
        converged = info.status_val == self._solved_val
        # On infeasibility OSQP's x is a certificate (or NaN's bit pattern), not an iterate.
        if r.x is None or not np.all(np.isfinite(r.x)) or "infeasible" in str(info.status).lower():
            self._report = BackendReport(False, info.status, stats, SEED, self.iterations_key)
            return cast(np.ndarray, self._x0.copy())
        if converged:
            self._y = np.array(r.y)
        self._report = BackendReport(converged, info.status, stats, SOLUTION if converged else LAST_ITERATE,
                                     self.iterations_key)
        return np.array(r.x)
