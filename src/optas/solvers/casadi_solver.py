"""CasADi backends: any ``nlpsol`` plugin (ipopt, sqpmethod, bonmin, ...) or ``conic`` QP plugin."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union, cast

import casadi as cs
import numpy as np

from ..exceptions import ProblemTypeError, SolverNotAvailableError, UnknownSolverError
from ..optimization import MixedIntegerNonlinearCostNonlinearConstrained
from ..stages import NotStaged, StageLayout
from .base import Solver
from .casadi_options import (
    NO_ITERATE_WHEN_INFEASIBLE,
    check_fatrop_options,
    check_hpipm_options,
    native_stdout_silenced,
    plugin_available,
    plugin_options,
    plugin_stats,
    without_unused_step_duals,
)
from .elastic import DEFAULT_PENALTY
from .fast_path import _message
from .staged import StepOrder, StepOrderedCall, reordered_nlp
from .status import LAST_ITERATE, SEED, SOLUTION, Attempt, BackendReport, failure_category, real_time_words

#: NLP plugins handed the problem in step order when it has an optimal-control layout
#: (:mod:`optas.stages`), unless the caller sets ``structure_detection`` itself
STAGED_PLUGINS = ("fatrop",)
#: QP plugins of sqpmethod that take the steps of a trajectory (its problem then in step order)
STAGED_QP = ("hpipm",)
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

_INSTALL_HINTS = {
    "knitro": "install Artelys Knitro and put its library on LD_LIBRARY_PATH (KNITRODIR)",
    "snopt": "install SNOPT and its CasADi adaptor library",
    "worhp": "install WORHP and put libworhp on LD_LIBRARY_PATH",
    "gurobi": "install Gurobi and set GUROBI_VERSION (e.g. 110) with libgurobi on LD_LIBRARY_PATH",
    "cplex": "install CPLEX and set CPLEX_VERSION with libcplex on LD_LIBRARY_PATH",
}


#: plugins whose last iterate of a failed solve, when finite, is where the fall-back plugin starts;
#: after any other, the fall-back starts from the caller's seed. Measured with IPOPT as the fall-back:
#: after fatrop capped at 3, 10 and 30 iterations on the 160-step point-mass plan with an obstacle (6
#: seeds each: zero and five random), IPOPT from fatrop's last iterate took 224, 172 and 153 iterations in
#: all against 258, 286 and 313 from the seeds (an interior point's iterate is well inside its bounds, on
#: the way); after sqpmethod capped at 3 or 10 steps on the LWR's pose IK (60 targets from the middle
#: of the joint ranges, 60 from random seeds) IPOPT from the SQP's last iterate took 16424, 15589 and 14835
#: iterations against 14240, 13147 and 13061 from the seeds, and ended at a higher cost in 10 of each 60
#: (lower in 2–5): an SQP step stops on the bounds it hit, where IPOPT's barrier starts badly. DAQP's and
#: sqpmethod's backend errors return the seed itself.
LAST_ITERATE_SEEDS = ("fatrop",)


def _takes_steps(plugin: str, user: Mapping) -> bool:
    """True when ``plugin`` (with the user's options) gets a trajectory in step order: fatrop, and
    sqpmethod over HPIPM, unless the user states the structure."""
    if plugin in STAGED_PLUGINS:
        return "structure_detection" not in user
    inner = dict(user.get("qpsol_options", {}))
    return plugin == "sqpmethod" and user.get("qpsol") in STAGED_QP and "N" not in inner


#: NLP plugins whose step count bounds a solve (``real_time_iterations``)
REAL_TIME_PLUGINS = ("sqpmethod",)


def _real_time_steps(given_k: Any, plugin: str, user_options: Mapping, picked: Any) -> int:
    """``real_time_iterations`` checked: a step count for an SQP plugin, at odds with no option."""
    if isinstance(given_k, bool) or not isinstance(given_k, (int, np.integer)) or given_k < 0:
        raise ValueError(f"real_time_iterations must be a whole number of SQP steps (0: solve to convergence), "
                         f"got {given_k!r}")
    k = int(given_k)
    if not k:
        return 0
    if plugin not in REAL_TIME_PLUGINS:
        why = (f"setup('auto') picked {plugin!r} ({picked.reason})" if picked is not None
               else f"{plugin!r} is not an SQP plugin")
        qp = " A QP is solved exactly in one call: drop real_time_iterations." if plugin in QP_PLUGINS else ""
        raise ValueError(f"real_time_iterations applies to {', '.join(map(repr, REAL_TIME_PLUGINS))} on an NLP; "
                         f"{why}.{qp}")
    given = user_options.get("max_iter")
    if given is not None and given != k:
        raise ValueError(f"solver option max_iter={given!r} is at odds with real_time_iterations={k} (which sets "
                         "max_iter): give one of them")
    return k


def available_plugins() -> dict:
    """Installed CasADi plugins: ``{"nlp": [...], "qp": [...]}``."""
    return {"nlp": [p for p in NLP_PLUGINS if plugin_available("nlp", p)],
            "qp": [p for p in QP_PLUGINS if plugin_available("qp", p)]}


class CasADiSolver(Solver):
    """Solve with a CasADi plugin, created once in :meth:`setup` and reused by every :meth:`solve`."""

    #: SQP steps per solve (``setup(..., real_time_iterations=k)``); 0: every solve runs to convergence
    real_time_iterations: int = 0
    # set by setup(): the problem's kind ("qp" or "nlp"), the plugin's options, and how to make it
    _kind: str
    _options: dict
    _make_plugin: Callable[[dict], Any]
    _make_sx_plugin: Callable[[dict], Any]

    def setup(self, solver_name: str, solver_options: Optional[dict] = None, *,
              warm_start_duals: bool = False, fast: bool = False, compile: bool = False,
              feasibility_tol: Optional[float] = None, real_time_iterations: int = 0,
              rescue: Union[str, Sequence[str], bool, None] = None,
              elastic: Union[bool, float, None] = None) -> "CasADiSolver":
        """Create the backend.

        Args:
            solver_name: ``"auto"`` (the fastest reliable configuration for this problem, chosen
                by :mod:`optas.solvers.auto`: plugin, options, fast path and compiling; see
                :attr:`picked`), an NLP plugin (``"ipopt"``, ``"sqpmethod"``, ``"bonmin"``, ...) or a
                QP plugin (``"qpoases"``, ``"osqp"``, ``"qrqp"``, ``"proxqp"``, ``"highs"``, ...).
                ``"fatrop"`` gets a trajectory in step order (:mod:`optas.stages`,
                :attr:`stage_structure`) unless ``structure_detection`` is among the options, and so
                does ``"sqpmethod"`` with ``qpsol: "hpipm"`` unless HPIPM's ``N`` is. The QP plugin
                ``"hpipm"`` gets the whole QP as one stage unless ``N`` is among its options.
            solver_options: options passed to the plugin (copied, never mutated). They go over
                optas's defaults (:mod:`optas.solvers.casadi_options`): quiet (nothing printed per
                solve unless you set a print option), tight enough that a solved answer holds its
                constraints (OSQP: ``eps`` 1e-8), and what a plugin needs to run here.
                ``error_on_fail: True`` here means the same as the solver's own
                ``error_on_fail``: a failed solve raises :class:`~optas.exceptions.SolveError`.
            warm_start_duals: start each solve from the previous successful solve's multipliers
                (primal start: the seed from :meth:`reset_initial_seed`).
            fast: the control-loop fast path: the whole solve (bounds, QP data, plugin,
                feasibility check) runs as native calls on shared preallocated buffers; see
                :mod:`optas.solvers.fast_path`. It reports exactly as the normal path does; the
                plugin's statistics (and iteration count) are read only when asked for.
            compile: generate C for the fast path, compile it with gcc and cache it on disk by a
                hash of the problem (needs a C compiler, else it runs interpreted with a warning).
                For an NLP plugin the cost, constraints and their first and second derivatives
                become one library, built for this CPU (the plugin's loop is its own C++); for
                plugins that take derivative functions as options (sqpmethod, ipopt, bonmin,
                feasiblesqpmethod) exactly the ones the plugin would build, in ``x`` only (see
                :func:`optas.codegen.compiled_nlp`). A plan of at least 50 steps is compiled as
                one function per kind of step mapped over the steps, with every function the
                plugin builds from it (:mod:`optas.stage_functions`, :attr:`mapped_steps`). A QP
                plugin with C code generation (``qrqp``) is compiled loop and all, for the others
                the QP data is. A compiled loop reports no iteration count (``-1``).
            feasibility_tol: the solver's :attr:`feasibility_tol` (default: as constructed, 1e-6).
            real_time_iterations: ``k > 0``: every solve takes at most ``k`` SQP steps from the seed
                (real-time iterations, for a controller that seeds each cycle with its shifted
                previous plan; ``sqpmethod`` only). A solve that took all ``k`` is solved when its
                point holds the constraints (``did_solve()``), with a status that says it did not
                converge and ``stats()["converged"]`` False; one that converged sooner is an
                ordinary solve. 0 (default): solve to convergence.
            rescue: a plugin (``"ipopt"``), or several in turn (``("osqp", "ipopt")``), that solves
                again, within the same :meth:`solve` and at the same parameters, what this one fails (a
                backend error, not converged, or its point outside the constraints): each one what the
                one before it failed, from the caller's seed (after fatrop, from its last iterate where
                finite: :data:`LAST_ITERATE_SEEDS`). NLP plugins, and QP plugins on a QP. Each is set up
                at its first use, with the fast path where this solver has it; a solve this plugin's
                answer holds runs none of them. The status then names the plugins and the time each
                took (``"Solve_Succeeded (ipopt, after fatrop: maximum iterations (...); 12 ms + 60
                ms)"``, :attr:`SolveStatus.fallback`). ``"auto"`` sets a chain ending in IPOPT
                (:attr:`picked`'s ``fallback``); ``False``: none, not even auto's.
            elastic: solve the problem with its nonlinear equality rows made elastic (slacks with an
                exact ℓ1 penalty, ``True`` for ρ = 10 or a number for ρ; :mod:`optas.solvers.elastic`),
                so every SQP step is a feasible QP however far the seed is from holding them; answers
                are checked against the rows as stated. ``"auto"`` sets it where its choice says so;
                ``False``: never.
        """
        self.picked = None
        self._step_order: Optional[StepOrder] = None
        #: how the plugin sees the steps of a trajectory (fatrop): the layout used, or why there is none
        self.stage_structure = ""
        #: with ``compile=True`` on a long trajectory: the step functions its compiled code is made of
        self.mapped_steps = ""
        user_options = dict(solver_options or {})
        if solver_name == "auto":
            from .auto import choose, options_under

            self.picked = choose(self.opt, real_time_iterations=real_time_iterations
                                 if isinstance(real_time_iterations, (int, np.integer)) else 0)
            solver_name, fast, compile = self.picked.plugin, self.picked.fast, self.picked.compile
            rescue = rescue if rescue is not None else (self.picked.fallback or None)
            elastic = elastic if elastic is not None else (self.picked.elastic or None)
            solver_options = options_under(self.picked, dict(solver_options or {}))
        if rescue is False or rescue is True:  # False: none, not even auto's
            if rescue:
                raise ValueError("rescue=True names no plugin: give one (rescue='ipopt'), or False for none")
            rescue = None
        if compile and not fast:
            raise ValueError("compile=True applies to the fast path: use setup(..., fast=True)")
        if feasibility_tol is not None:
            if not feasibility_tol > 0:
                raise ValueError(f"feasibility_tol must be positive, got {feasibility_tol!r}")
            self.feasibility_tol = float(feasibility_tol)
        user = dict(solver_options or {})
        if user.pop("error_on_fail", False):
            self.error_on_fail = True
        options = plugin_options(solver_name, user)
        self.real_time_iterations = _real_time_steps(real_time_iterations, solver_name, user_options, self.picked)
        if self.real_time_iterations:
            options["max_iter"] = self.real_time_iterations
            if self.real_time_iterations == 1 and not warm_start_duals:
                options = without_unused_step_duals(options, user)
        self.solver_name = solver_name
        #: the plugins that solve again, in turn, what this one fails (``setup(rescue=...)``)
        self.fallback = self._checked_fallback(rescue)
        #: the first of them ("": none)
        self.rescue = self.fallback[0] if self.fallback else ""
        # their solvers, each made at its first use
        self._fallbacks: List[Optional[CasADiSolver]] = [None] * len(self.fallback)
        self._warm_start_duals = bool(warm_start_duals)
        self._lam_x = None
        self._lam_g = None
        self.num_backend_builds = getattr(self, "num_backend_builds", 0)
        is_mi = isinstance(self.opt, MixedIntegerNonlinearCostNonlinearConstrained)
        self._elastic: Optional[CasADiSolver] = None
        if elastic:
            return self._setup_elastic(solver_name, solver_options, float(DEFAULT_PENALTY if elastic is True
                                                                          else elastic),
                                       fast=fast, compile=compile, real_time_iterations=real_time_iterations,
                                       warm_start_duals=warm_start_duals)
        if solver_name in QP_PLUGINS or (plugin_available("qp", solver_name) and solver_name not in NLP_PLUGINS):
            self._setup_qp(solver_name, options, is_mi)
        elif solver_name in NLP_PLUGINS or plugin_available("nlp", solver_name):
            self._setup_nlp(solver_name, options, is_mi, compile=bool(compile) and bool(fast),
                            staged=_takes_steps(solver_name, user))
        else:
            plugins = available_plugins()
            raise UnknownSolverError(
                f"unknown CasADi solver {solver_name!r}; installed NLP plugins: {', '.join(plugins['nlp'])}; "
                f"QP plugins: {', '.join(plugins['qp'])}"
            )
        self._bounds = self.opt.bounds_function()
        self._fast = None
        self._solver: Any = None  # the CasADi plugin (a casadi.Function) without fast=True
        if fast:
            from .fast_path import FastCall

            self._fast = FastCall(self.opt, self._kind, self._make_plugin, self._options, compile=bool(compile),
                                  plugin_name=solver_name, feasibility_tol=self.feasibility_tol,
                                  step_order=self._step_order, real_time_iterations=self.real_time_iterations,
                                  make_sx_plugin=self._make_sx_plugin if self._kind == "nlp" else None)
            self._fast_lam_x = np.zeros(self.opt.nx)
            self._fast_lam_g = np.zeros(self._fast.n_lam_g)
        else:
            # Failures come back as statuses: with error_on_fail a plugin raises, and CasADi's
            # exception then carries no statistics of the solve.
            with native_stdout_silenced():
                self._solver = self._make_plugin(dict(self._options, error_on_fail=False))
            if self._step_order is not None:
                self._solver = StepOrderedCall(self._solver, self._step_order)
        self.num_backend_builds += 1
        self._finish_setup(measures_violation=self._fast is None)
        return self

    def __repr__(self) -> str:
        if not self._is_setup:
            return f"CasADiSolver({type(self.opt).__name__}, not set up)"
        how = (", fast path" + (f", compiled ({self._fast.compiled})" if self._fast.compiled != "no" else "")
               if self._fast is not None else "")
        k = self.real_time_iterations
        how += f", real-time iterations: {k} SQP step{'s' if k > 1 else ''} per solve" if k else ""
        how += f", steps: {self.stage_structure}" if self.stage_structure else ""
        how += f", compiled as {self.mapped_steps}" if self.mapped_steps else ""
        if self._elastic is not None:
            inner = self._elastic._fast
            how += ", elastic equalities" + (", fast path" if inner is not None else "") + (
                f", compiled ({inner.compiled})" if inner is not None and inner.compiled != "no" else "")
        how += f", then {', then '.join(self.fallback)} if {self.solver_name} fails" if self.fallback else ""
        picked = f"\n  auto: {self.picked.reason}" if self.picked is not None else ""
        return f"CasADiSolver({self.solver_name!r}{how}, {type(self.opt).__name__}, nx={self.opt.nx}){picked}"

    @property
    def _rescue(self) -> Optional["CasADiSolver"]:
        """The solver of the first fall-back plugin, once made (``None`` before its first use)."""
        return self._fallbacks[0] if self._fallbacks else None

    @_rescue.setter
    def _rescue(self, solver: Optional["CasADiSolver"]) -> None:
        self._fallbacks[0] = solver

    def _checked_fallback(self, rescue: Union[str, Sequence[str], None]) -> Tuple[str, ...]:
        """``setup``'s ``rescue`` as a chain of plugin names, each checked: an NLP plugin, or a QP
        plugin when the problem is a QP."""
        if rescue is None:
            return ()
        names = (rescue,) if isinstance(rescue, str) else tuple(rescue)
        qp = not self.opt.has_discrete_variables and bool(self.opt.is_cost_quadratic()) and bool(
            self.opt.is_constraints_linear())
        for name in names:
            if not isinstance(name, str) or not name:
                raise ValueError(f"rescue must name plugins (rescue='ipopt', or several in turn), got {name!r}")
            if name in NLP_PLUGINS or plugin_available("nlp", name) or (qp and plugin_available("qp", name)):
                continue
            plugins = available_plugins()
            if qp:
                raise UnknownSolverError(f"rescue={name!r} is neither an NLP nor a QP plugin installed here; NLP: "
                                         f"{', '.join(plugins['nlp'])}; QP: {', '.join(plugins['qp'])}")
            raise UnknownSolverError(f"rescue={name!r} is not an NLP plugin; installed: {', '.join(plugins['nlp'])}"
                                     + (" (a QP plugin solves again a QP only)" if name in QP_PLUGINS else ""))
        return names

    def _setup_elastic(self, name: str, solver_options: Optional[dict], penalty: float, **kw: Any) -> "CasADiSolver":
        """Set up :attr:`_elastic`, a solver of the problem with its nonlinear equalities made elastic
        (:mod:`optas.solvers.elastic`), whose answers this one checks against the rows as stated."""
        from .elastic import elastic_problem, elastic_rows

        if name not in NLP_PLUGINS and not plugin_available("nlp", name):
            raise ValueError(f"elastic=... is for NLP plugins; {name!r} is not one")
        if not elastic_rows(self.opt):
            raise ValueError("elastic=...: this problem has no nonlinear equality rows to make elastic")
        inner = CasADiSolver(elastic_problem(self.opt, penalty), feasibility_tol=self.feasibility_tol)
        self._elastic = inner.setup(name, solver_options, rescue=False, elastic=False, **kw)
        self._kind, self._options = inner._kind, inner._options
        self._make_plugin, self._make_sx_plugin = inner._make_plugin, inner._make_sx_plugin
        self._bounds = self.opt.bounds_function()
        self._fast = None
        self._solver = None
        self.num_backend_builds += 1
        self._finish_setup()
        return self

    def _solve_elastic(self) -> np.ndarray:
        """The elastic problem's answer from this seed (slacks from zero) at these parameters: its
        ``x`` entries, with its report but not its verdict (the caller measures the rows as stated)."""
        inner = self._elastic
        assert inner is not None
        nx = self.opt.nx
        inner._x0[:nx], inner._x0[nx:] = self._x0, 0.0
        inner._p[:] = self._p
        x = np.asarray(inner._solve(), dtype=float).ravel()
        report = inner._report
        assert report is not None
        self._report = report._replace(max_violation=None)  # of the elastic rows: measured again as stated
        return cast(np.ndarray, x[:nx].copy())

    def _require(self, kind: str, name: str) -> None:
        if not plugin_available(kind, name):
            hint = _INSTALL_HINTS.get(name, "it is not part of this CasADi build")
            raise SolverNotAvailableError(f"CasADi plugin {name!r} is not installed here: {hint}")

    def _setup_nlp(self, name: str, options: dict, is_mi: bool, compile: bool = False,
                   staged: bool = False) -> None:
        self._require("nlp", name)
        if is_mi:
            if name not in MIXED_INTEGER_NLP:
                raise ProblemTypeError(
                    f"{name!r} cannot handle the integer variables of this "
                    f"{type(self.opt).__name__} problem; use one of {', '.join(MIXED_INTEGER_NLP)}"
                )
            options.setdefault("discrete", self.opt.discrete())
        if name == "fatrop":
            check_fatrop_options(options)
        if options.get("qpsol") in STAGED_QP:
            check_hpipm_options(options.get("qpsol_options") or {})
        # optas never reads the parameters' multipliers; computing them costs a gradient in p per solve.
        options.setdefault("calc_lam_p", False)
        options.setdefault("print_time", False)  # every nlpsol prints a timing table per solve by default
        nlp = {"x": self.opt.x, "p": self.opt.p, "f": self.opt.cost, "g": self.opt.g}
        layout = self._stage_layout(name, options) if staged else None
        if layout is not None:
            nlp = reordered_nlp(nlp, layout)
        sx_nlp = dict(nlp)
        replaced = self._curvature_free_hessian(name, nlp, options) if layout is None else {}
        library = None
        if compile:
            from ..codegen import compiled_nlp

            # Cost, constraints and their derivatives as one cached C library: of a long trajectory, every
            # function the plugin builds from mapped step functions (optas.stage_functions); else the flat
            # problem's functions (and the derivatives the plugin takes as options).
            library = self._mapped_library(name, layout, options)
            if library is None:
                compiled = compiled_nlp(nlp["x"], nlp["p"], nlp["f"], nlp["g"], name, options, replaced=replaced)
                if compiled is not None:
                    nlp = compiled.nlp
                    options.update(compiled.options)
                    replaced = {}
        options.update(replaced)
        self._kind = "nlp"
        self._options = options

        self._step_order = StepOrder(layout) if layout is not None else None
        if library is not None:
            from ..codegen import nlpsol_from_library

            self._make_plugin = lambda opts: nlpsol_from_library(name, library, opts)
        else:
            self._make_plugin = lambda opts: cs.nlpsol("optas_nlp", name, nlp, opts)
        # the plugin over the SX functions, for a generated whole loop (optas.solvers.whole_loop)
        self._make_sx_plugin = lambda opts: cs.nlpsol("optas_nlp_loop", name, sx_nlp, opts)

    def _curvature_free_hessian(self, name: str, nlp: dict, options: dict) -> Dict[str, cs.Function]:
        """``{"hess_lag": function}`` without the curvature of rows added with ``curvature=False``
        (collision distances), for a plugin that takes its Hessian as an option and was not given
        one or told to approximate it; else empty."""
        from ..codegen import PLUGIN_DERIVATIVES

        if "hess_lag" not in PLUGIN_DERIVATIVES.get(name, {}) or "hess_lag" in options:
            return {}
        if options.get("hessian_approximation", "exact") != "exact" or \
                options.get("ipopt.hessian_approximation", "exact") != "exact":
            return {}
        if not self.opt.curvature_free_rows.any():
            return {}
        twin = cs.nlpsol("optas_twin", name, nlp, {k: v for k, v in options.items() if k != "error_on_fail"})
        H = self.opt.curvature_hessian(nlp["x"], nlp["g"], nlp["f"], twin.get_function("nlp_hess_l"))
        return {"hess_lag": H} if H is not None else {}

    def _mapped_library(self, name: str, layout: Optional[StageLayout], options: dict) -> Optional[Path]:
        """The compiled library of the NLP as mapped step functions (``None`` below
        :data:`~optas.stage_functions.MIN_STEPS` steps or without a compiler); in step order when the
        plugin sees it so (``layout``). A cached library is found from the flat problem, without
        mapping its steps again; what it was made of is kept beside it (:attr:`mapped_steps`)."""
        from ..codegen import compiled_dependencies, write_private
        from ..stage_functions import STAGING, staged_nlp, worth_staging

        found = layout
        if found is None:
            try:
                found = self.opt.stage_layout()
            except NotStaged:
                return None
        if not worth_staging(self.opt, found):
            return None
        in_step_order = layout is not None
        made: dict = {}

        def make() -> dict:
            made["staged"] = staged = staged_nlp(self.opt, found, in_step_order=in_step_order)
            return staged.nlp

        flat = cs.Function("optas_flat_nlp", [self.opt.x, self.opt.p], [self.opt.cost, self.opt.g])
        order = (hashlib.sha256(b"".join(a.tobytes() for a in (found.x_order, found.g_order, found.g_scale)))
                 .hexdigest() if in_step_order else "problem order")
        library = compiled_dependencies(flat, make, name, options, tag=f"{STAGING}, {order}")
        if library is None:
            return None
        about = library.with_suffix(".json")
        if "staged" in made:
            staged = made["staged"]
            write_private(about, json.dumps({"kinds": staged.kinds, "steps": staged.steps}).encode())
        known = json.loads(about.read_text()) if about.exists() else None
        self.mapped_steps = (f"{known['kinds']} step function{'s' if known['kinds'] != 1 else ''} mapped over "
                             f"{known['steps']} steps" if known else "mapped step functions")
        return library

    def _stage_layout(self, name: str, options: dict) -> Optional[StageLayout]:
        """The problem in step order for ``name`` (fatrop, or sqpmethod over HPIPM), its structure options
        set; ``None`` (and :attr:`stage_structure` says why) when the problem has no optimal-control layout."""
        try:
            layout = self.opt.stage_layout()
        except NotStaged as e:
            self.stage_structure = f"none ({e})"
            return None
        if name in STAGED_PLUGINS:
            options.update(structure_detection="manual", nx=list(layout.nx), nu=list(layout.nu),
                           ng=list(layout.ng), N=layout.N,
                           equality=[bool(e) for e in self.opt.is_equality_row[layout.g_order]])
        else:  # sqpmethod's QP plugin (STAGED_QP): CasADi's HPIPM interface allows no controls on the last
            # step, so an empty step follows it
            options["qpsol_options"] = dict(options.get("qpsol_options", {}), N=layout.N + 1,
                                            nx=[*layout.nx, 0], nu=[*layout.nu, 0], ng=[*layout.ng, 0])
        self.stage_structure = (f"{layout.N + 1} steps of {max(layout.nx)} states and {max(layout.nu)} controls, "
                                f"in step order{' for ' + options['qpsol'] if name not in STAGED_PLUGINS else ''}")
        return layout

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
                installed = [n for n in capable if plugin_available("qp", n)]
                reason = (f"QP plugin {name!r} cannot take the integer variables of this mixed-integer "
                          f"{'LP' if H_is_zero else 'QP'}; use 'bonmin'"
                          + (f" or {', '.join(map(repr, installed))}" if installed else "")
                          + (" (installed here: none of " + ", ".join(map(repr, capable)) + ")"
                             if not installed else ""))
            options.setdefault("discrete", self.opt.discrete())
        if reason is not None:
            raise ProblemTypeError(reason)
        if name == "daqp" and H_is_zero:
            # DAQP needs a proximal term for a linear cost (else it reports failure on any LP)
            options["daqp"] = {"eps_prox": 1e-2, **dict(options.get("daqp", {}))}
        self._qp_data = self.opt.qp_function(bounds_as_rows=False)
        sp = self._qp_data.sparsity_out
        if name in STAGED_QP:
            check_hpipm_options(options)
        if name in STAGED_QP and "N" not in options:
            # CasADi's HPIPM interface finds no stages by itself (NaN answers; a QP without rows crashed
            # the process): all of the QP as one stage of states
            options.update(N=0, nx=[self.opt.nx], nu=[0], ng=[sp(2).size1()])
        self._kind = "qp"
        self._options = options
        self._make_plugin = lambda opts: cs.conic("optas_qp", name, {"h": sp(0), "a": sp(2)}, opts)

    def _is_constant_zero_hessian(self) -> bool:
        P = self.opt.quadratic_cost_terms()[0]
        return P.nnz() == 0 or (P.is_constant() and not np.any(cs.DM(P).full()))

    def _solve(self) -> np.ndarray:
        if not self.fallback:
            return self._solve_with_plugin()
        start = time.perf_counter()
        try:
            x = self._solve_with_plugin()
        except Exception as e:  # a plugin that raises fails this go; its fall-back solves again
            x = self._x0.copy()
            self._report = BackendReport(False, None, {}, SEED, failure=f"backend error: {type(e).__name__}: {e}")
        # the check every solve makes anyway (the base solver reuses the violation measured here)
        report = self._measured(self, x)
        if _holds(report, self.feasibility_tol):
            return x
        return self._fell_back(x, report, time.perf_counter() - start)

    @staticmethod
    def _measured(solver: "CasADiSolver", x: np.ndarray) -> BackendReport:
        """``solver``'s last report with the violation at ``x`` measured (the fast path brings its own)."""
        report = solver._report
        assert report is not None  # every plugin solve leaves its report
        if report.max_violation is None:
            report = solver._report = report._replace(max_violation=solver._violation(np.asarray(x).ravel()))
        return report

    def _fallback_solver(self, k: int) -> "CasADiSolver":
        """The solver of the ``k``-th fall-back plugin, made at its first use: the fast path where this
        solver has it (interpreted: a compile would hold up this very solve), no fall-back of its own."""
        helper = self._fallbacks[k]
        if helper is None:
            fast = self._fast is not None or (self._elastic is not None and self._elastic._fast is not None)
            helper = self._fallbacks[k] = CasADiSolver(self.opt).setup(
                self.fallback[k], fast=fast, feasibility_tol=self.feasibility_tol, rescue=False, elastic=False)
        return helper

    def _fell_back(self, x: np.ndarray, first: BackendReport, seconds: float) -> np.ndarray:
        """The answer of the first fall-back plugin whose answer holds, after this plugin's failed
        ``first`` (its ``x``, in ``seconds``); else ``x``, with every plugin's reason."""
        tol = self.feasibility_tol
        start, label = self._x0, "seed"
        if self.solver_name in LAST_ITERATE_SEEDS and first.result == LAST_ITERATE and np.all(np.isfinite(x)):
            start, label = x, "last iterate"
        attempts = [Attempt(self.solver_name, seconds, _said(first), False)]
        failed: List[str] = []
        for k, name in enumerate(self.fallback):
            began = time.perf_counter()
            try:
                helper = self._fallback_solver(k)
                helper._x0[:], helper._p[:] = start, self._p
                x_again = np.asarray(helper._solve(), dtype=float).ravel()
                again = self._measured(helper, x_again)
            except Exception as e:  # a plugin that cannot be set up or raises: the next one tries
                x_again = x
                again = BackendReport(False, None, {}, SEED, failure=f"backend error: {type(e).__name__}: {e}")
            took = time.perf_counter() - began
            if _holds(again, tol):
                attempts.append(Attempt(name, took, _words(again), True, label))
                after = ", then ".join(f"{a.plugin}: {a.status}" for a in attempts[:-1])
                self._report = again._replace(status=f"{_words(again)} ({name}, after {after}; {_times(attempts)})",
                                              fallback=tuple(attempts))
                return x_again
            attempts.append(Attempt(name, took, _said(again), False, label))
            where = "the same seed" if label == "seed" else f"{self.solver_name}'s last iterate"
            failed.append(f"{name} from {where}: {attempts[-1].status}")
        # the category is the first plugin's (the status text names every plugin's, and each may match
        # another); then each plugin's words, the time each took, and the row the answer breaks most
        category = (first.failure.split(":")[0] if first.failure is not None else
                    failure_category(_words(first)) if not first.converged else "constraints violated")
        words = [_words(first), *failed, _times(attempts)]
        if first.result != SEED and not _holds(first._replace(converged=True), tol):
            words.append(f"worst at the returned point: {self._worst_row(x)}")
        self._report = first._replace(status="; ".join(words), failure=category, fallback=tuple(attempts))
        return x

    def _solve_with_plugin(self) -> np.ndarray:
        if self._elastic is not None:
            return self._solve_elastic()
        if self._fast is not None:
            x, lam_x, lam_g, report = self._fast(self._x0, self._p, self._fast_lam_x, self._fast_lam_g)
            stats, name = report.stats, self.solver_name
            if callable(stats):  # read on demand, like the plugin's own (about 60 µs)
                read = stats
                report = report._replace(stats=lambda: plugin_stats(name, read))
            elif stats:
                given: Mapping = stats
                report = report._replace(stats=plugin_stats(name, lambda: given))
            report = self._real_time_report(report)
            if not report.converged and self._no_iterate(report.stats):
                x, report = self._x0.copy(), report._replace(result=SEED)
            self._report = report
            if self._warm_start_duals and report.converged:
                self._fast_lam_x, self._fast_lam_g = lam_x, lam_g
            return x
        lbx, ubx, lbg, ubg = self._bounds(self._p)
        args = {"x0": self._x0, "lbx": lbx, "ubx": ubx}
        if self._kind == "nlp":
            args.update(p=self._p, lbg=lbg, ubg=ubg)
        else:
            H, h, A, lba, uba = self._qp_data(self._p)
            args.update(h=H, g=h, a=A, lba=lba, uba=uba)
        if self._warm_start_duals and self._lam_x is not None:
            args.update(lam_x0=self._lam_x,
                        **({"lam_g0": self._lam_g} if self._kind == "nlp" else {"lam_a0": self._lam_g}))
        try:
            out = self._solver(**args)
        except RuntimeError as e:
            # Raised before solving (numbers it refuses): the plugin's statistics are of an earlier call.
            self._report = BackendReport(False, None, {}, SEED, failure=f"backend error: {_message(e)}")
            return cast(np.ndarray, self._x0.copy())
        stats = plugin_stats(self.solver_name, self._solver.stats)
        converged = bool(stats.get("success", False))
        if converged:
            self._lam_x = out["lam_x"]
            self._lam_g = out["lam_g"] if self._kind == "nlp" else out["lam_a"]
        elif self._no_iterate(stats):
            self._report = BackendReport(False, str(stats.get("return_status", "")), stats, SEED)
            return cast(np.ndarray, self._x0.copy())
        self._report = self._real_time_report(BackendReport(converged, str(stats.get("return_status", "")), stats,
                                                            SOLUTION if converged else LAST_ITERATE))
        return cast(np.ndarray, out["x"].full().ravel())

    def _real_time_report(self, report: BackendReport) -> BackendReport:
        """A real-time iteration that took all its steps is an answer, not a failure: its point is then
        measured against the constraints like any other. Other failures (a QP step that failed, NaN)
        stay failures, in the plugin's words."""
        if not self.real_time_iterations or report.converged or report.result != LAST_ITERATE:
            return report
        stats = report.stats() if callable(report.stats) else report.stats
        backend = str(stats.get("return_status", ""))
        if failure_category(backend) != "maximum iterations":
            return report._replace(stats=stats)
        k = self.real_time_iterations
        words = real_time_words(k, f"backend: {backend}")
        return report._replace(converged=True, status=words, stats=stats, result=SOLUTION, optimal=False)

    def _no_iterate(self, stats) -> bool:
        """True when this plugin's ``x`` of a failed solve is no iterate (see ``NO_ITERATE_WHEN_INFEASIBLE``)."""
        if self.solver_name not in NO_ITERATE_WHEN_INFEASIBLE:
            return False
        stats = stats() if callable(stats) else stats
        return "infeasible" in str(stats.get("return_status", "")).lower()

    def _forget_warm_start(self) -> None:
        """Multipliers of a failed solve are no warm start."""
        self._lam_x = self._lam_g = None
        if self._fast is not None:
            self._fast_lam_x = np.zeros(self.opt.nx)
            self._fast_lam_g = np.zeros(self._fast.n_lam_g)


def _holds(report: BackendReport, tol: float) -> bool:
    """True when ``report`` is a converged solve whose point, where measured, is inside ``tol``."""
    return bool(report.converged) and (report.max_violation is None or report.max_violation <= tol)


def _said(report: BackendReport) -> str:
    """What a plugin's failed go says, as a failed solve's status would: ``"not converged (backend:
    0)"``, ``"backend error: ..."``, ``"constraints violated (scaled violation 0.002; backend: ...)"``."""
    words = _words(report)
    if report.failure is not None:
        return words
    if not report.converged:
        return f"{failure_category(words)} (backend: {words})"
    return f"constraints violated (scaled violation {report.max_violation:.3g}; backend: {words})"


def _times(attempts: Sequence[Attempt]) -> str:
    """Each plugin's time, in turn: ``"2.9 ms + 0.53 ms"``."""
    return " + ".join(f"{a.seconds * 1e3:.2g} ms" if a.seconds < 0.01 else f"{a.seconds * 1e3:.0f} ms"
                      for a in attempts)


def _words(report: BackendReport) -> str:
    """A report's status in the backend's words (read from its statistics when not given)."""
    if report.status is not None:
        return report.status
    if report.failure is not None:  # a backend error: its words, not the statistics of no solve
        return report.failure
    stats = report.stats() if callable(report.stats) else report.stats
    return str(stats.get("return_status", "unknown status"))
