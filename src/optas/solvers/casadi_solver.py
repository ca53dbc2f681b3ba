"""CasADi backends: any ``nlpsol`` plugin (ipopt, sqpmethod, bonmin, ...) or ``conic`` QP plugin."""

from __future__ import annotations

from typing import Optional

import casadi as cs
import numpy as np

from ..exceptions import ProblemTypeError, SolverNotAvailableError
from ..optimization import (MixedIntegerNonlinearCostNonlinearConstrained, QuadraticCostLinearConstraints,
                            QuadraticCostUnconstrained)
from .base import Solver

NLP_PLUGINS = ("ipopt", "sqpmethod", "blocksqp", "fatrop", "bonmin", "uno", "alpaqa", "sleqp",
               "feasiblesqpmethod", "knitro", "snopt", "worhp", "scpgen", "qrsqp", "madnlp")
QP_PLUGINS = ("qpoases", "osqp", "qrqp", "proxqp", "highs", "daqp", "piqp", "gurobi", "cplex", "hpipm",
              "superscs", "ipqp", "clp", "cbc", "ooqp", "clarabel")
MIXED_INTEGER_NLP = ("bonmin", "knitro")
#: conic plugins that accept integer variables with a quadratic cost
MIXED_INTEGER_QP = ("gurobi", "cplex")
#: conic plugins that accept integer variables when the cost is linear (MILP)
MIXED_INTEGER_LP = ("gurobi", "cplex", "highs", "cbc")
#: conic plugins that solve LPs only (no quadratic term)
LP_ONLY = ("cbc", "clp")

#: options a plugin needs to run on this CasADi build (see the project's environment notes);
#: applied only when the user gives no value of their own
_PLUGIN_DEFAULTS = {
    "blocksqp": {"linsol": "ldl"},  # its default linear solver (MA27) is not shipped
    "fatrop": {"structure_detection": "none"},  # 'auto' needs an optimal-control layout
}

_INSTALL_HINTS = {
    "knitro": "install Artelys Knitro and put its library on LD_LIBRARY_PATH (KNITRODIR)",
    "snopt": "install SNOPT and its CasADi adaptor library",
    "worhp": "install WORHP and put libworhp on LD_LIBRARY_PATH",
    "gurobi": "install Gurobi and set GUROBI_VERSION (e.g. 110) with libgurobi on LD_LIBRARY_PATH",
    "cplex": "install CPLEX and set CPLEX_VERSION with libcplex on LD_LIBRARY_PATH",
}


def _available(kind: str, name: str) -> bool:
    try:
        return bool(cs.has_nlpsol(name) if kind == "nlp" else cs.has_conic(name))
    except Exception:
        return False


def available_plugins() -> dict:
    """Installed CasADi plugins: ``{"nlp": [...], "qp": [...]}``."""
    return {"nlp": [p for p in NLP_PLUGINS if _available("nlp", p)],
            "qp": [p for p in QP_PLUGINS if _available("qp", p)]}


class CasADiSolver(Solver):
    """Solve with a CasADi plugin, created once in :meth:`setup` and reused by every :meth:`solve`."""

    def setup(self, solver_name: str, solver_options: Optional[dict] = None, *,
              warm_start_duals: bool = False, fast: bool = False, compile: bool = False,
              feasibility_tol: float = 1e-6) -> "CasADiSolver":
        """Create the backend.

        Args:
            solver_name: an NLP plugin (``"ipopt"``, ``"sqpmethod"``, ``"bonmin"``, ...) or a QP
                plugin (``"qpoases"``, ``"osqp"``, ``"qrqp"``, ``"proxqp"``, ``"highs"``, ...).
            solver_options: options passed to the plugin (copied, never mutated).
            warm_start_duals: start each solve from the previous successful solve's multipliers
                (primal start: the seed from :meth:`reset_initial_seed`).
            fast: the control-loop fast path: the whole solve (bounds, QP data, plugin,
                feasibility check) runs as native calls on shared preallocated buffers; see
                :mod:`optas.solvers.fast_path`.
                On success :meth:`stats` holds only ``success``/``return_status``; a failed
                fast solve is re-run through the plugin's normal call to report its status.
            compile: generate C for the fast path, compile it with gcc and cache it on disk by a
                hash of the problem (needs a C compiler, else it runs interpreted with a warning).
                For an NLP plugin the cost, constraints and their first and second derivatives
                become one library, built for this CPU (the plugin's loop is its own C++); for
                plugins that take derivative functions as options (sqpmethod, ipopt, bonmin,
                feasiblesqpmethod) exactly the ones the plugin would build, in ``x`` only (see
                :func:`optas.codegen.compiled_nlp`). A QP plugin with C code generation
                (``qrqp``) is compiled loop and all, for the others the QP data is.
            feasibility_tol: largest violation the fast path accepts as solved.
        """
        if compile and not fast:
            raise ValueError("compile=True applies to the fast path: use setup(..., fast=True)")
        options = dict(solver_options or {})
        for key, value in _PLUGIN_DEFAULTS.get(solver_name, {}).items():
            options.setdefault(key, value)
        self.solver_name = solver_name
        self._warm_start_duals = bool(warm_start_duals)
        self._lam_x = None
        self._lam_g = None
        self._stats: dict = {}
        self.num_backend_builds = getattr(self, "num_backend_builds", 0)
        is_mi = isinstance(self.opt, MixedIntegerNonlinearCostNonlinearConstrained)
        if solver_name in QP_PLUGINS or (_available("qp", solver_name) and solver_name not in NLP_PLUGINS):
            self._setup_qp(solver_name, options, is_mi)
        elif solver_name in NLP_PLUGINS or _available("nlp", solver_name):
            self._setup_nlp(solver_name, options, is_mi, compile=bool(compile) and bool(fast))
        else:
            plugins = available_plugins()
            raise SolverNotAvailableError(
                f"unknown CasADi solver {solver_name!r}; installed NLP plugins: {', '.join(plugins['nlp'])}; "
                f"QP plugins: {', '.join(plugins['qp'])}"
            )
        self.num_backend_builds += 1
        self._bounds = self.opt.bounds_function()
        self._fast = None
        if fast:
            from .fast_path import FastCall

            make = self._make_plugin
            self._fast = FastCall(self.opt, self._kind, make, self._options,
                                  compile=bool(compile),
                                  feasibility_tol=feasibility_tol)
            self._fast_lam_x = np.zeros(self.opt.nx)
            self._fast_lam_g = np.zeros(self._fast.n_lam_g)
        self._is_setup = True
        return self

    def _require(self, kind: str, name: str) -> None:
        if not _available(kind, name):
            hint = _INSTALL_HINTS.get(name, "it is not part of this CasADi build")
            raise SolverNotAvailableError(f"CasADi plugin {name!r} is not installed here: {hint}")

    def _setup_nlp(self, name: str, options: dict, is_mi: bool, compile: bool = False) -> None:
        self._require("nlp", name)
        if is_mi:
            if name not in MIXED_INTEGER_NLP:
                raise ProblemTypeError(
                    f"{name!r} cannot handle the integer variables of this "
                    f"{type(self.opt).__name__} problem; use one of {', '.join(MIXED_INTEGER_NLP)}"
                )
            options.setdefault("discrete", self.opt.discrete())
        # optas never reads the parameters' multipliers; computing them costs a gradient in p per solve.
        options.setdefault("calc_lam_p", False)
        nlp = {"x": self.opt.x, "p": self.opt.p, "f": self.opt.cost, "g": self.opt.g}
        if compile:
            from ..codegen import compiled_nlp

            # Cost, constraints and their first and second derivatives as one cached C library.
            compiled = compiled_nlp(self.opt.x, self.opt.p, self.opt.cost, self.opt.g, name, options)
            if compiled is not None:
                nlp = compiled.nlp
                options.update(compiled.options)
        self._kind = "nlp"
        self._options = options
        self._make_plugin = lambda opts: cs.nlpsol("optas_nlp", name, nlp, opts)
        self._solver = self._make_plugin(options)

    def _setup_qp(self, name: str, options: dict, is_mi: bool) -> None:
        self._require("qp", name)
        reason = None
        if not (self.opt.is_cost_quadratic() and self.opt.is_constraints_linear()):
            reason = (f"QP plugin {name!r} needs a quadratic cost and linear constraints; this is a "
                      f"{type(self.opt).__name__} problem. Use an NLP plugin such as 'ipopt' or 'sqpmethod'"
                      + (" ('bonmin' for its integer variables)" if is_mi else ""))
        if reason is not None:
            raise ProblemTypeError(reason)
        H_is_zero = self._is_constant_zero_hessian()
        if reason is None and name in LP_ONLY and not H_is_zero:
            reason = f"{name!r} solves linear programs only; this problem has a quadratic cost"
        if reason is None and is_mi:
            capable = MIXED_INTEGER_LP if H_is_zero else MIXED_INTEGER_QP
            if name not in capable:
                installed = [n for n in capable if _available("qp", n)]
                reason = (f"QP plugin {name!r} cannot take the integer variables of this mixed-integer "
                          f"{'LP' if H_is_zero else 'QP'}; use 'bonmin'"
                          + (f" or {', '.join(map(repr, installed))}" if installed else "")
                          + (" (installed here: none of " + ", ".join(map(repr, capable)) + ")" if not installed else ""))
            options.setdefault("discrete", self.opt.discrete())
        if reason is not None:
            raise ProblemTypeError(reason)
        if name == "daqp" and H_is_zero:
            # DAQP needs a proximal term for a linear cost (else it reports failure on any LP)
            options["daqp"] = {"eps_prox": 1e-2, **dict(options.get("daqp", {}))}
        self._qp_data = self.opt.qp_function(bounds_as_rows=False)
        sp = self._qp_data.sparsity_out
        self._kind = "qp"
        self._options = options
        self._make_plugin = lambda opts: cs.conic("optas_qp", name, {"h": sp(0), "a": sp(2)}, opts)
        self._solver = self._make_plugin(options)

    def _is_constant_zero_hessian(self) -> bool:
        P = self.opt.quadratic_cost_terms()[0]
        return P.nnz() == 0 or (P.is_constant() and not np.any(cs.DM(P).full()))

    def _solve(self) -> np.ndarray:
        if self._fast is not None:
            x, lam_x, lam_g, ok, violation = self._fast(self._x0, self._p, self._fast_lam_x, self._fast_lam_g)
            if ok:
                if self._warm_start_duals:
                    self._fast_lam_x, self._fast_lam_g = lam_x, lam_g
                self._stats = {"success": True, "return_status": "solved (fast path)",
                               "max_violation": violation}
                return x
            self._fast_lam_x[:] = 0.0
            self._fast_lam_g[:] = 0.0
            # Re-run through the plugin's normal call: it reports the real status.
        lbx, ubx, lbg, ubg = self._bounds(self._p)
        args = {"x0": self._x0, "lbx": lbx, "ubx": ubx}
        if self._kind == "nlp":
            args.update(p=self._p, lbg=lbg, ubg=ubg)
        else:
            H, h, A, lba, uba = self._qp_data(self._p)
            args.update(h=H, g=h, a=A, lba=lba, uba=uba)
        if self._warm_start_duals and self._lam_x is not None:
            args.update(lam_x0=self._lam_x, **({"lam_g0": self._lam_g} if self._kind == "nlp" else {"lam_a0": self._lam_g}))
        try:
            out = self._solver(**args)
            self._stats = dict(self._solver.stats())
        except RuntimeError as e:
            # Some plugins (qpoases, osqp, ...) raise on infeasibility instead of returning a status;
            # keep the status, forget the multipliers, so the next solve starts clean.
            self._stats = {"success": False, "return_status": f"backend error: {e}".strip()}
            try:
                self._stats.update({k: v for k, v in self._solver.stats().items() if k != "success"})
                self._stats["success"] = False
            except Exception:
                pass
            self._lam_x = self._lam_g = None
            return self._x0.copy()
        if self.did_solve():
            self._lam_x = out["lam_x"]
            self._lam_g = out["lam_g"] if self._kind == "nlp" else out["lam_a"]
        else:
            self._lam_x = self._lam_g = None  # multipliers of a failed solve are no warm start
        return out["x"].full().flatten()
