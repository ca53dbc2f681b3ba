"""SciPy backend: any ``scipy.optimize.minimize`` method.

Every CasADi Function the optimiser calls is built once at :meth:`setup` and
evaluated on preallocated buffers (see :mod:`._numeric`): the cost with its
gradient in one call, the constraint rows with their Jacobian in one call,
and the last ``x`` cached so a method that asks for a value and then its
derivative at the same point (SLSQP does, for every constraint) evaluates once.

Constraints always reach SciPy: SLSQP, COBYLA and COBYQA get dict constraints
(``eq`` for rows with ``lbg = ubg``, one ``ineq`` row per finite side of the
others), trust-constr gets a ``LinearConstraint`` for the linear rows and a
``NonlinearConstraint`` (with its Jacobian and Lagrangian Hessian) for the
others. Variable bounds go to ``bounds``. A method that cannot take the
problem's constraints or bounds is an error at setup.
"""

from __future__ import annotations

from typing import Callable, Dict, List, Optional, Tuple, cast

import casadi as cs
import numpy as np

from ..exceptions import ProblemTypeError, UnknownSolverError
from ..optimization import Optimization
from ._numeric import BufferedFunction
from .base import Solver
from .status import LAST_ITERATE, SEED, SOLUTION, BackendReport

#: methods that take general constraints
CONSTRAINT_METHODS = ("SLSQP", "trust-constr", "COBYLA", "COBYQA")
#: methods that take variable bounds
BOUND_METHODS = ("Nelder-Mead", "L-BFGS-B", "TNC", "SLSQP", "Powell", "trust-constr", "COBYLA", "COBYQA")
#: methods that use a gradient
GRADIENT_METHODS = ("CG", "BFGS", "Newton-CG", "L-BFGS-B", "TNC", "SLSQP", "dogleg", "trust-ncg", "trust-krylov",
                    "trust-exact", "trust-constr")
#: methods that use (or need) the Hessian of the cost
HESSIAN_METHODS = ("Newton-CG", "dogleg", "trust-ncg", "trust-krylov", "trust-exact", "trust-constr")
METHODS = ("Nelder-Mead", "Powell", "CG", "BFGS", "Newton-CG", "L-BFGS-B", "TNC", "COBYLA", "COBYQA", "SLSQP",
           "trust-constr", "dogleg", "trust-ncg", "trust-exact", "trust-krylov")
_CANONICAL = {m.lower(): m for m in METHODS}


class _CachedEval:
    """A :class:`BufferedFunction` of ``(x, p)`` that skips re-evaluation at the last ``x``."""

    def __init__(self, fn: cs.Function):
        self.bf = BufferedFunction(fn)
        self.x, self.p = self.bf.inputs
        self.out = self.bf.outputs
        self.valid = False
        self._key = b""

    def set_parameters(self, p: np.ndarray) -> None:
        self.p[:] = p
        self.valid = False

    def at(self, x: np.ndarray) -> List[np.ndarray]:
        # Bytes comparison: an optimiser asks for f, ∇f, g and ∂g/∂x at each point, and this
        # check runs for each; np.array_equal costs more than some of those evaluations.
        key = x.tobytes()
        if not (self.valid and key == self._key):
            self.x[:] = x
            self.bf._trigger()
            self.valid = True
            self._key = key
        return self.out


class ScipyMinimizeSolver(Solver):
    """Solve with ``scipy.optimize.minimize``."""

    iterations_key = "nit"

    @classmethod
    def unsupported_reason(cls, opt: Optimization) -> Optional[str]:
        """SciPy's minimisers are continuous: integer variables are refused."""
        if opt.has_discrete_variables:
            return "it has integer decision variables and scipy.optimize.minimize is continuous"
        return None

    def setup(self, method: str = "SLSQP", tol: Optional[float] = None,
              options: Optional[dict] = None) -> "ScipyMinimizeSolver":
        """Check that ``method`` can take this problem and build the evaluation functions once.

        Args:
            method: a ``scipy.optimize.minimize`` method name (any case) or a custom callable.
            tol: ``minimize``'s ``tol``.
            options: ``minimize``'s ``options`` (copied).
        """
        from scipy import optimize  # noqa: F401  (fail at setup, not in the loop)

        opt = self.opt
        if callable(method):
            name = getattr(method, "__name__", "custom")
            can_constrain = can_bound = uses_grad = uses_hess = True
        else:
            name = _CANONICAL.get(str(method).lower())
            if name is None:
                raise UnknownSolverError(f"unknown scipy.optimize.minimize method {method!r}; methods: "
                                         f"{', '.join(METHODS)}")
            can_constrain, can_bound = name in CONSTRAINT_METHODS, name in BOUND_METHODS
            uses_grad, uses_hess = name in GRADIENT_METHODS, name in HESSIAN_METHODS
        if opt.ng and not can_constrain:
            labels = ", ".join(repr(c.label) for c in opt.linear_rows + opt.nonlinear_rows)
            raise ProblemTypeError(
                f"scipy method {name!r} cannot take constraints, and this {type(opt).__name__} problem has "
                f"{labels}; use one of {', '.join(CONSTRAINT_METHODS)} (or another solver)")
        if opt.bounded.any() and not can_bound:
            raise ProblemTypeError(
                f"scipy method {name!r} cannot take variable bounds, and this {type(opt).__name__} problem has "
                f"{int(opt.bounded.sum())} bounded variables; use one of {', '.join(BOUND_METHODS)}")
        self.method = method if callable(method) else name
        self._tol = tol
        self._options = dict(options or {})
        self._uses_grad, self._uses_hess = uses_grad, uses_hess

        x, p = opt.x, opt.p
        f = opt.cost
        outs = [cs.densify(f), cs.densify(cs.gradient(f, x))] if uses_grad else [cs.densify(f)]
        self._fg = _CachedEval(cs.Function("scipy_f", [x, p], outs))
        self._hess_f = None
        if uses_hess:
            self._hess_f = _CachedEval(cs.Function("scipy_hess_f", [x, p], [cs.hessian(f, x)[0]]))
        self._bounds_fn = BufferedFunction(cs.Function("scipy_bounds", [p],
                                                       [cs.densify(e) for e in (opt.lbx, opt.ubx, opt.lbg, opt.ubg)]))
        self._gj = None
        self._hess_g = None
        if opt.ng:
            self._gj = _CachedEval(cs.Function("scipy_g", [x, p], [cs.densify(opt.g), cs.jacobian(opt.g, x)]))
            self._J_pattern = self._gj.bf.patterns[1]
            self._J = np.zeros((opt.ng, opt.nx))
            if self.method == "trust-constr" and opt.ng > opt.nlin:
                gn = opt.g[opt.nlin:]
                v = cs.SX.sym("v", gn.numel())
                self._hess_g = _CachedEval(cs.Function("scipy_hess_g", [x, cs.vertcat(p, v)],
                                                       [cs.hessian(cs.dot(v, gn), x)[0]]))
        self._result = None
        self._reuse: Dict[str, tuple] = {}
        self._finish_setup()
        return self

    # --------------------------------------------------------------- callbacks

    def _fun_and_grad(self, x: np.ndarray):
        f, g = self._fg.at(x)
        return float(f[0]), g.copy()  # copy: optimisers keep gradients across iterations

    def _fun(self, x: np.ndarray) -> float:
        return float(self._fg.at(x)[0][0])

    def _hess(self, x: np.ndarray) -> np.ndarray:
        assert self._hess_f is not None  # passed to SciPy only when it exists
        h = self._hess_f.at(x)[0]
        return self._hess_f.bf.patterns[0].dense(h)

    def _g(self, x: np.ndarray) -> np.ndarray:
        assert self._gj is not None  # constraint callbacks exist only with constraints
        return self._gj.at(x)[0]

    def _jac(self, x: np.ndarray) -> np.ndarray:
        assert self._gj is not None
        nz = self._gj.at(x)[1]
        self._J[self._J_pattern.rows, self._J_pattern.cols] = nz
        return self._J

    def _dict_constraints(self, lbg: np.ndarray, ubg: np.ndarray) -> list:
        eq = np.flatnonzero(np.isfinite(lbg) & (lbg == ubg))
        lo = np.flatnonzero(np.isfinite(lbg) & (lbg != ubg))
        up = np.flatnonzero(np.isfinite(ubg) & (lbg != ubg))
        cons = []
        uses_grad = self._uses_grad
        if eq.size:
            b = lbg[eq]
            c = {"type": "eq", "fun": lambda x: self._g(x)[eq] - b}
            if uses_grad:
                c["jac"] = lambda x: self._jac(x)[eq]
            cons.append(c)
        if lo.size or up.size:
            # SciPy's form is fun(x) ≥ 0: rows g - lbg, then ubg - g, as one signed row selection.
            rows = np.concatenate([lo, up])
            sign = np.concatenate([np.ones(lo.size), -np.ones(up.size)])
            offset = np.concatenate([-lbg[lo], ubg[up]])
            c = {"type": "ineq", "fun": lambda x: sign * self._g(x)[rows] + offset}
            if uses_grad:
                c["jac"] = lambda x: sign[:, None] * self._jac(x)[rows]
            cons.append(c)
        return cons

    def _trust_constr_constraints(self, lbg: np.ndarray, ubg: np.ndarray) -> list:
        from scipy.optimize import LinearConstraint, NonlinearConstraint

        opt, nlin = self.opt, self.opt.nlin
        pattern = self._J_pattern
        gj = self._gj
        assert gj is not None  # called only with constraints
        cons = []
        if nlin:
            # Linear rows: A = ∂g/∂x (independent of x), b = g(0) - A·0, so lb - b ≤ A x ≤ ub - b.
            g0, jnz = gj.at(np.zeros(opt.nx))
            J = pattern.csr(jnz)
            A, b = J[:nlin], g0[:nlin].copy()
            cons.append(LinearConstraint(A, lbg[:nlin] - b, ubg[:nlin] - b))
        if opt.ng > nlin:
            hg = self._hess_g
            assert hg is not None  # built for trust-constr with nonlinear rows
            p_len = opt.np

            def fun(x):
                return self._g(x)[nlin:].copy()

            def jac(x):
                return pattern.csr(gj.at(x)[1])[nlin:]

            def hess(x, v):
                hg.p[p_len:] = v
                hg.valid = False
                return hg.bf.patterns[0].csr(hg.at(x)[0])

            cons.append(NonlinearConstraint(fun, lbg[nlin:], ubg[nlin:], jac=jac, hess=hess))
        return cons

    # ------------------------------------------------------------------- solve

    def _solve(self) -> np.ndarray:
        from scipy.optimize import Bounds, minimize

        opt = self.opt
        lbx, ubx, lbg, ubg = (a.copy() for a in self._bounds_fn(self._p))
        self._fg.set_parameters(self._p)
        if self._hess_f is not None:
            self._hess_f.set_parameters(self._p)
        kwargs = {"method": self.method, "tol": self._tol, "options": dict(self._options)}
        if self._uses_grad:
            kwargs["jac"] = True
            fun: Callable = self._fun_and_grad
        else:
            fun = self._fun
        if self._hess_f is not None:
            kwargs["hess"] = self._hess
        if opt.bounded.any():
            kwargs["bounds"] = self._reused("bounds", (lbx, ubx), lambda: Bounds(lbx, ubx))
        if opt.ng:
            assert self._gj is not None
            self._gj.set_parameters(self._p)
            if self._hess_g is not None:
                self._hess_g.p[: opt.np] = self._p
            if self.method == "trust-constr":
                # not reused: its linear rows carry the offset g(0, p), which moves with p
                kwargs["constraints"] = self._trust_constr_constraints(lbg, ubg)
            else:
                kwargs["constraints"] = self._reused("constraints", (lbg, ubg),
                                                     lambda: self._dict_constraints(lbg, ubg))
        x0 = self._x0.copy()
        if "bounds" in kwargs and self.method in ("L-BFGS-B", "TNC", "trust-constr", "Nelder-Mead", "Powell",
                                                   "COBYQA"):
            # these methods insist on a seed inside the bounds (SciPy clips or warns); do it here, visibly
            x0 = np.clip(x0, lbx, ubx)
        try:
            res = minimize(fun, x0, **kwargs)
        except (ValueError, np.linalg.LinAlgError, ArithmeticError) as e:
            return self._fail(f"backend error: scipy: {e}")
        self._result = res
        stats = {k: res.get(k) for k in ("success", "status", "message", "nit", "nfev", "njev", "fun") if k in res}
        stats["scipy_result"] = res
        stats["return_status"] = str(res.get("message", ""))
        converged = bool(res.get("success", False))
        # Some methods (COBYLA, COBYQA, Nelder-Mead on bounds) report success at an infeasible
        # point: the solver base measures every answer, so such a success is reported as failed.
        self._report = BackendReport(converged, stats["return_status"], stats,
                                     SOLUTION if converged else LAST_ITERATE, self.iterations_key)
        return np.asarray(res.x, dtype=float)

    def _reused(self, what: str, arrays: Tuple[np.ndarray, ...], make: Callable):
        """``make()``, or its previous result when ``arrays`` hold the same values as then.

        In a control loop the bounds rarely change, and SciPy's ``Bounds`` and the constraint
        wrappers cost as much to build as a few of the solver's iterations.
        """
        key = b"".join(a.tobytes() for a in arrays)
        cached = self._reuse.get(what)
        if cached is None or cached[0] != key:
            cached = (key, make())
            self._reuse[what] = cached
        return cached[1]

    def stats(self) -> dict:
        """The last solve's ``scipy.optimize.OptimizeResult`` (``x``, ``fun``, ``jac``, ``nit``, ...,
        as the published package returns it), with the solver's verdict over it: ``success``,
        ``return_status``, ``max_violation``, ``solve_time``, ``result``, ``failure``. An empty
        ``OptimizeResult`` of those keys when SciPy did not run (e.g. infeasible bounds)."""
        from scipy.optimize import OptimizeResult

        ours = super().stats()
        out: dict = OptimizeResult(ours.pop("scipy_result", None) or {})
        out.update(ours)
        return out

    def _fail(self, failure: str) -> np.ndarray:
        self._report = BackendReport(False, None, {}, SEED, self.iterations_key, failure=failure)
        return cast(np.ndarray, self._x0.copy())
