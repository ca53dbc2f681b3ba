"""A chunk of a batch as one native call: CasADi's thread map over the whole solve.

The native batch function takes an entry's seed and parameters and gives its
solution, the scaled bound/constraint violation and two optimality measures
of the returned point, all in one CasADi graph (numeric bounds and QP data →
plugin → checks); ``Function.map(n, "thread", workers)`` runs a chunk of
``n`` entries on every core at once, and the serial map a chunk as one call
on one core (the serial engine).

Inside a map the plugin cannot say whether it converged (its success flag is
not an output), so the graph checks the answer itself: the Lagrangian's
gradient ``∇f + Jᵀλ_g + λ_x`` within sqpmethod's own ``tol_du`` (unscaled, as
sqpmethod tests it; for QP plugins scaled by ``max(1, ‖∇f‖∞)``, within
:data:`STATIONARITY_TOL`), every multiplier consistent with its bound
(``min(|λ|, distance to the bound it pushes against)`` within the feasibility
tolerance), and the feasibility check every solve uses. An entry that passes
is solved; every other entry is solved again alone, through the solver's
own path, so its status is the plugin's own words. On the pose IK of the
tests the plugin's successes have stationarity ≤ 1e-6 and its failures
≥ 7e-5: the two verdicts agree. A chunk whose map call raises (a plugin that fails hard on one entry
aborts the whole map) is solved entry by entry.

Only plugins tested here to give bit-identical answers under the thread map
are run that way (:func:`thread_safety`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Dict, Optional, Tuple

import casadi as cs
import numpy as np

from ..optimization import violation_measure
from ..solvers.casadi_options import native_stdout_silenced

if TYPE_CHECKING:
    from ..optimization import Optimization
    from ..solvers.casadi_solver import CasADiSolver

#: the scaled Lagrangian gradient of a confirmed answer: sqpmethod's own default ``tol_du``, so an
#: answer sqpmethod calls converged passes, and the few it does not and this would, are rare
STATIONARITY_TOL = 1e-6

#: conic plugins whose thread map gave answers bit-identical to serial here (tests/test_batch.py);
#: not osqp: its plugin warm-starts each memory from that memory's last solve, so answers depend on
#: which thread solved what before (they differ by ~1e-16)
THREAD_SAFE_QP = ("qrqp", "daqp", "highs")
#: NLP plugins likewise, when their QP plugin is in THREAD_SAFE_QP
THREAD_SAFE_SQP = ("sqpmethod",)


def thread_safety(solver: Any) -> Optional[str]:
    """Why ``solver`` cannot run in CasADi's thread map (``None`` when it can)."""
    from ..solvers.casadi_solver import CasADiSolver

    if not isinstance(solver, CasADiSolver):
        return f"{type(solver).__name__} is not a CasADi plugin; only CasADi plugins run in CasADi's thread map"
    name = solver.solver_name
    if name == "ipopt":
        return "IPOPT with MUMPS gains nothing from threads (MUMPS calls are serialised)"
    if solver._kind == "qp":
        return None if name in THREAD_SAFE_QP else f"{name!r} is not among the QP plugins tested thread-safe here " \
                                                     f"({', '.join(THREAD_SAFE_QP)})"
    if name not in THREAD_SAFE_SQP:
        return f"{name!r} is not among the NLP plugins tested thread-safe here ({', '.join(THREAD_SAFE_SQP)})"
    inner = solver._options.get("qpsol", "qpoases")
    if inner not in THREAD_SAFE_QP:
        return f"{name!r} over {inner!r}: its QP plugin is not among those tested thread-safe here " \
               f"({', '.join(THREAD_SAFE_QP)})"
    return None


def serial_native(solver: Any) -> Optional["NativeBatch"]:
    """The serial-map batch function of ``solver``, built once per solver (``None`` where the plugin's
    answers in a map are not known to equal its own: :func:`thread_safety`)."""
    if thread_safety(solver) is not None:
        return None
    native = getattr(solver, "_serial_native", None)
    if native is None or not native.is_for(solver):
        native = NativeBatch(solver, 1, "serial")
        solver._serial_native = native
    return native


class NativeBatch:
    """The thread-mapped batch function of a CasADi solver (see the module docstring).

    Args:
        solver: a set-up :class:`~optas.CasADiSolver` (that :func:`thread_safety` accepts, for threads).
        workers: threads per map call.
        parallelization: ``"thread"``, or ``"serial"`` (one native call per chunk on one core: the
            reference the serial engine is measured against).
    """

    def __init__(self, solver: CasADiSolver, workers: int, parallelization: str = "thread"):
        reason = thread_safety(solver) if parallelization == "thread" else None
        if reason is not None:
            raise ValueError(f"threads engine: {reason}; use engine='processes'")
        self.solver = solver  # the solver this was built for
        self._made_by = solver._make_plugin  # a new one per setup(): see is_for
        self.workers = int(workers)
        self.parallelization = parallelization
        self.tol = solver.feasibility_tol
        # sqpmethod's own test (‖∇L‖∞ < tol_du, unscaled), so that the map confirms exactly the entries
        # sqpmethod calls converged; for other plugins the scaled STATIONARITY_TOL
        self._absolute_stationarity = solver._kind == "nlp" and solver.solver_name == "sqpmethod"
        self._stationarity_tol = (float(solver._options.get("tol_du", 1e-6)) if self._absolute_stationarity
                                  else STATIONARITY_TOL)
        opt = solver.opt
        with native_stdout_silenced():
            plugin = solver._make_plugin(dict(solver._options, error_on_fail=False))
        x0, p = cs.MX.sym("x0", opt.nx), cs.MX.sym("p", opt.np)
        lbx, ubx, lbg, ubg = opt.bounds_function()(p)
        if solver._kind == "qp":
            H, h, A, lba, uba = opt.qp_function(bounds_as_rows=False)(p)
            r = plugin(h=H, g=h, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=x0)
            lam_g = r["lam_a"]
        else:
            r = plugin(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            lam_g = r["lam_g"]
        checks = _checks(opt)(r["x"], p, lam_g, r["lam_x"])
        self._f = cs.Function("optas_batch_entry", [x0, p], [r["x"], *checks])
        self._maps: Dict[int, cs.Function] = {}

    def is_for(self, solver: Any) -> bool:
        """True while ``solver`` is set up as when this was built (same plugin factory and tolerance)."""
        return self.solver is solver and self._made_by is solver._make_plugin and self.tol == solver.feasibility_tol

    def solve(self, X0: np.ndarray, P: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(confirmed, x, violation)`` for rows of ``X0`` and ``P``; ``confirmed`` False where the
        entry must be solved again alone (all of them when the map call raised)."""
        n = P.shape[0]
        mapped = self._maps.get(n)
        if mapped is None:
            mapped = self._maps[n] = (self._f.map(n, "thread", self.workers) if self.parallelization == "thread"
                                      else self._f.map(n))
        try:
            x, violation, stationarity, size, complementarity = (np.asarray(v.full()).ravel() if i else
                                                                 np.asarray(v.full())
                                                                 for i, v in enumerate(mapped(X0.T, P.T)))
        except RuntimeError:
            return np.zeros(n, dtype=bool), X0.copy(), np.full(n, np.inf)
        if not self._absolute_stationarity:
            stationarity = stationarity / size
        confirmed = ((violation <= self.tol) & (stationarity <= self._stationarity_tol)
                     & (complementarity <= self.tol))
        return confirmed, x.T, violation


def _checks(opt: Optimization) -> cs.Function:
    """``(x, p, λ_g, λ_x) → (violation, stationarity, complementarity)`` of the standard form."""
    x, p = opt.x, opt.p
    lam_g, lam_x = cs.SX.sym("lam_g", opt.ng), cs.SX.sym("lam_x", opt.nx)
    r = cs.vertcat(x, opt.g)
    lo, up = cs.vertcat(opt.lbx, opt.lbg), cs.vertcat(opt.ubx, opt.ubg)
    violation = violation_measure(r, lo, up)
    grad_f = cs.gradient(opt.cost, x)
    grad_lag = grad_f + (cs.mtimes(cs.jacobian(opt.g, x).T, lam_g) if opt.ng else 0) + lam_x
    stationarity = cs.mmax(cs.fabs(grad_lag))  # scaled, or not, by the caller (see NativeBatch)
    grad_f_size = cs.fmax(1.0, cs.mmax(cs.fabs(grad_f)))
    lam = cs.vertcat(lam_x, lam_g)
    # a positive multiplier pushes against the upper bound, a negative one against the lower
    distance = cs.if_else(lam > 0, up - r, r - lo) / cs.fmax(1.0, cs.fabs(r))
    complementarity = cs.mmax(cs.vertcat(cs.SX(0), cs.fmin(cs.fabs(lam), distance)))
    return cs.Function("optas_batch_checks", [x, p, lam_g, lam_x],
                       [violation, stationarity, grad_f_size, complementarity])
