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
:data:`optas.solvers.whole_loop.STATIONARITY_TOL`), every multiplier consistent with its bound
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

import contextlib
import threading
from typing import TYPE_CHECKING, Any, ContextManager, Dict, NamedTuple, Optional

import casadi as cs
import numpy as np

from ..solvers._numeric import BufferedFunction
from ..solvers.casadi_options import native_stdout_silenced
from ..solvers.whole_loop import KKTTest, kkt_checks, lock_for

if TYPE_CHECKING:
    from ..solvers.casadi_solver import CasADiSolver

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
    if type(solver)._solve is not CasADiSolver._solve:  # a subclass's own solve must see every entry
        return f"{type(solver).__name__} overrides _solve, which a map of the plugin would bypass"
    if solver.opt.selected_rows:
        return "its rows over slots are filled for each entry's own seed (optas.selected_rows), which a map bypasses"
    if getattr(solver, "_elastic", None) is not None:
        return "it solves the problem with elastic equalities (optas.solvers.elastic), which a map bypasses"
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
    loop = solver._fast.loop if solver._fast is not None else None
    if loop is not None and not loop.thread_safe:
        return "its generated solver loop could not be made reentrant (optas.solvers.whole_loop)"
    return None


class MapAnswer(NamedTuple):
    """What :meth:`NativeBatch.solve` gives for a chunk of ``n`` entries.

    Attributes:
        confirmed: ``(n,)`` bools: the entry is solved (its KKT measures pass, or it is a real-time
            answer); the others must be solved again alone.
        x: ``(n, nx)`` answers.
        violation: ``(n,)`` scaled violations (``inf`` where the map did not run).
        real_time: ``(n,)`` bools: confirmed as a real-time iteration that took its steps (not converged).
    """

    confirmed: np.ndarray
    x: np.ndarray
    violation: np.ndarray
    real_time: np.ndarray


def serial_native(solver: Any) -> Optional["NativeBatch"]:
    """The serial-map batch function of ``solver``, built once per solver (``None`` where the plugin's
    answers in a map are not known to equal its own: :func:`thread_safety`)."""
    if thread_safety(solver) is not None:
        return None
    with _BUILDING:
        native = getattr(solver, "_serial_native", None)
        if native is None or not native.is_for(solver):
            native = NativeBatch(solver, 1, "serial")
            solver._serial_native = native
    return native


#: one symbolic build at a time: CasADi's expression graph and plugin loader are not thread-safe
_BUILDING = threading.RLock()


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
        #: SQP steps per solve of a solver of real-time iterations (0: none)
        self.real_time_iterations = int(getattr(solver, "real_time_iterations", 0) or 0)
        self._kkt = KKTTest.of(solver._kind, solver.solver_name, solver._options, self.tol,
                               real_time=bool(self.real_time_iterations))
        opt = solver.opt
        self._sizes = (opt.nx, opt.ng)
        # a generated whole loop (optas.solvers.whole_loop) is mapped itself: one C call per chunk
        loop = solver._fast.loop if solver._fast is not None else None
        self._loop = loop.function if loop is not None else None
        self._loop_lock: ContextManager = (lock_for(loop.function) if loop is not None and not loop.thread_safe
                                           else contextlib.nullcontext())
        self._maps: Dict[int, BufferedFunction] = {}
        if self._loop is not None:
            return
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
        checks = kkt_checks(opt)(r["x"], p, lam_g, r["lam_x"])
        self._f = cs.Function("optas_batch_entry", [x0, p], [r["x"], *checks])

    def retrying(self, solver: Any = None) -> ContextManager:
        """Where the rejected entries of :meth:`solve` are solved again alone, on ``solver`` (default: the
        one this was built for, or a twin built from its spec): with a generated loop, the solver's own
        path after that loop (which rejected them already), else the solver's whole path."""
        fast = (solver if solver is not None else self.solver)._fast
        return fast.after_loop() if self._loop is not None and fast is not None else contextlib.nullcontext()

    def is_for(self, solver: Any) -> bool:
        """True while ``solver`` is set up as when this was built (same plugin factory and tolerance)."""
        return self.solver is solver and self._made_by is solver._make_plugin and self.tol == solver.feasibility_tol

    def solve(self, X0: np.ndarray, P: np.ndarray) -> MapAnswer:
        """The :class:`MapAnswer` for rows of ``X0`` and ``P`` (every entry unconfirmed when the map call
        raised). A mapped plugin's real-time steps are never confirmed as such: in a map it cannot say
        whether a step's QP failed; a generated loop's can (:meth:`_solve_loop`)."""
        n = P.shape[0]
        if self._loop is not None:
            return self._solve_loop(X0, P)
        mapped = self._mapped(self._f, n)
        # column j of the nx × n input is entry j: X0's rows, in memory order
        mapped.inputs[0][:] = X0.ravel()
        mapped.inputs[1][:] = P.ravel()
        if not self._ran(mapped):
            return self._not_run(X0)
        x, violation, stationarity, size, complementarity = (v.copy() for v in mapped.outputs)
        return MapAnswer(self._kkt.confirmed(violation, stationarity, size, complementarity),
                         x.reshape(n, X0.shape[1]), violation, np.zeros(n, dtype=bool))

    @staticmethod
    def _not_run(X0: np.ndarray) -> MapAnswer:
        n = X0.shape[0]
        return MapAnswer(np.zeros(n, dtype=bool), X0.copy(), np.full(n, np.inf), np.zeros(n, dtype=bool))

    def _mapped(self, f: cs.Function, n: int) -> BufferedFunction:
        """``f`` mapped over ``n`` entries, on buffers of its own (built once per ``n``: a call then costs
        no conversion of its arrays, about 0.1 ms a call less than through ``DM``)."""
        mapped = self._maps.get(n)
        if mapped is None:
            if any(f.nnz_out(j) != f.numel_out(j) for j in range(f.n_out())):  # every entry of every output
                args = [cs.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
                f = cs.Function(f"{f.name()}_dense", args, [cs.densify(v) for v in f.call(args)])
            fn = f.map(n, "thread", self.workers) if self.parallelization == "thread" else f.map(n)
            mapped = self._maps[n] = BufferedFunction(fn)
        return mapped

    @staticmethod
    def _ran(mapped: BufferedFunction) -> bool:
        """One call; False when it raised or returned a failure code (a plugin that fails hard on one
        entry aborts the whole map)."""
        try:
            return mapped.run() == 0
        except RuntimeError:
            return False

    def _solve_loop(self, X0: np.ndarray, P: np.ndarray) -> MapAnswer:
        """:meth:`solve` through the map of the generated loop, from zero multipliers: the map ran only
        when every entry's loop returned 0 (no QP failed), so an entry that took its real-time steps and
        holds its constraints is answered here."""
        assert self._loop is not None
        n = P.shape[0]
        nx, ng = self._sizes
        mapped = self._mapped(self._loop, n)
        # entry j's column [x0; p; λ_x0 = 0; λ_g0 = 0], the columns side by side in memory
        rows = mapped.inputs[0].reshape(n, -1)
        rows[:, :nx], rows[:, nx: nx + P.shape[1]], rows[:, nx + P.shape[1]:] = X0, P, 0.0
        with self._loop_lock:
            ran = self._ran(mapped)
        if not ran:
            return self._not_run(X0)
        out = mapped.outputs[0].reshape(n, -1)  # entry j's output column, as a row
        violation, stationarity, size, complementarity = (out[:, -k].copy() for k in (4, 3, 2, 1))
        kkt = self._kkt.confirmed(violation, stationarity, size, complementarity)
        real_time = ~kkt & self._kkt.real_time_answers(violation, stationarity, size, complementarity)
        return MapAnswer(kkt | real_time, out[:, :nx].copy(), violation, real_time)
