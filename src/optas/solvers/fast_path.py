"""The control-loop fast path: a whole solve as one or three native calls on preallocated buffers.

:class:`FastCall` evaluates the numeric bounds and QP data, the plugin and a
feasibility check with no NumPy↔DM conversion at all. With ``compile=True``
the problem's functions are generated as C, compiled with gcc and cached on
disk by a hash of the problem (:mod:`optas.codegen`), and a plugin whose loop
has C code generation (``qrqp``) is compiled together with them into a single
function: the whole solve is one native call. Any other plugin keeps its own
native loop, and the solve is a chain of three buffered calls that share
their arrays (data → plugin → check), so nothing is copied between them.

Every call's return code is read. The plugin runs with ``error_on_fail``, so a
failure is an exception: when the plugin ran and failed ("process failed"),
its statistics and its last iterate are this solve's; any other exception
(bad numbers) is a backend error and the seed is returned. A compiled loop
that fails (a nonzero return code, its outputs left as they were) is solved
again through the interpreted chain, which reports the status and the last
iterate. A success is measured by the check like any other
(:func:`optas.optimization.violation_measure`), and the solver base decides.
"""

from __future__ import annotations

import contextlib
import warnings
from typing import Callable, ContextManager, Iterator, List, Optional, Tuple

import casadi as cs
import numpy as np

from ..codegen import DEFAULT_FLAGS, compile_function, find_compiler, plugin_build_needs
from ..optimization import Optimization, violation_measure
from ._numeric import BufferedFunction
from .casadi_options import native_stdout_silenced
from .staged import StepOrder
from .status import LAST_ITERATE, SEED, SOLUTION, BackendReport, real_time_words
from .whole_loop import PATCH_ID, GeneratedLoop, KKTTest, complete_hpipm_options, generated_nlp_loop, lock_for

#: the plugin's numeric inputs that the data function provides, in its output order
# (for a QP, "b" — the constant of the linear rows g = A x + b — goes to the check only)
_DATA_NAMES = {"qp": ("h", "g", "a", "lba", "uba", "lbx", "ubx", "b"), "nlp": ("lbx", "ubx", "lbg", "ubg")}

#: what every fast result looks like: ``(x, lam_x, lam_g, report)``
FastResult = Tuple[np.ndarray, np.ndarray, np.ndarray, BackendReport]


#: instructions up to which the bounds and the feasibility check are compiled. They are a few
#: elementwise operations per entry, interpreted at about 3.5 ns per instruction (29 µs and 166 µs
#: for those of the 2786-variable T = 200 plan, whose solve takes 74–184 ms), while gcc spends 11 s
#: (bounds, 9k instructions, -O2) and 18 s (check, 44k, -O1) on them; the arm MPC's (0.9k and 4.3k)
#: stay compiled
ELEMENTWISE_COMPILE_LIMIT = 5_000


class FastCall:
    """Solve ``opt`` with a CasADi plugin made by ``make_plugin(options)``, on preallocated buffers.

    Args:
        opt: the built problem.
        kind: ``"nlp"`` (an ``nlpsol`` plugin) or ``"qp"`` (a ``conic`` plugin).
        make_plugin: creates the plugin Function from an options dict.
        options: plugin options (``error_on_fail`` is set here: a failure is an exception, the one
            signal that costs nothing on success).
        compile: generate and compile C code (cached on disk).
        real_time_iterations: the plugin's SQP steps per solve when it takes real-time iterations (0: none).
    """

    def __init__(self, opt: Optimization, kind: str, make_plugin: Callable[[dict], cs.Function], options: dict,
                 compile: bool = False, plugin_name: str = "",
                 make_sx_plugin: Optional[Callable[[dict], cs.Function]] = None, feasibility_tol: float = 1e-6,
                 step_order: Optional[StepOrder] = None, real_time_iterations: int = 0):
        self.kind = kind
        self.order = step_order
        self.real_time_iterations = int(real_time_iterations)
        self._real_time_status = real_time_words(self.real_time_iterations, "compiled solver loop")
        options = dict(options)
        options["error_on_fail"] = True
        with native_stdout_silenced():
            self.plugin = make_plugin(options)
        self.compiled = "no"
        self.n_lam_g = (opt.qp_function(bounds_as_rows=False).size1_out(2) if kind == "qp" else opt.ng)
        self._sizes = [opt.nx, opt.np, opt.nx, self.n_lam_g]
        data = self._data_function(opt, kind)
        check = self._check_function(opt, kind)
        want = compile and find_compiler() is not None
        if compile and not want:
            warnings.warn("optas: no C compiler found; the fast path runs interpreted", RuntimeWarning, stacklevel=3)
        self._single: Optional[BufferedFunction] = None
        #: the generated whole solve of an NLP (see :mod:`optas.solvers.whole_loop`) and the test of its answers
        self.loop: Optional[GeneratedLoop] = None
        self.kkt = KKTTest.of(kind, plugin_name, options, feasibility_tol, real_time=bool(real_time_iterations))
        self._loop_lock: ContextManager = contextlib.nullcontext()
        self._skip_loop = False
        if want and kind == "nlp" and make_sx_plugin is not None:
            with native_stdout_silenced():
                self.loop = generated_nlp_loop(opt, plugin_name, make_sx_plugin, options, step_order,
                                               real_time=bool(real_time_iterations))
            if self.loop is not None:
                self._single = BufferedFunction(self.loop.function)
                if not self.loop.thread_safe:
                    self._loop_lock = lock_for(self.loop.function)
                self.compiled = "solver loop and problem functions"
        needs = plugin_build_needs(plugin_name) if want and kind == "qp" else None
        if needs is not None:
            try:  # the whole solve, plugin loop included, as one C library
                self._single = BufferedFunction(_compile_quietly(self._graph(opt, data, check), *needs,
                                                                 plugin_options=options))
                self.compiled = "solver loop and problem functions"
            except Exception:
                pass  # this plugin's loop has no C code generation: it keeps its native loop
        if self._single is None and want:
            data, check = (compile_function(fn) if fn.n_instructions() <= ELEMENTWISE_COMPILE_LIMIT else fn
                           for fn in (data, check))
            self.compiled = "problem functions"
        # With a compiled loop the interpreted chain stays, to report why the loop failed.
        self._chain(data, check)

    # ------------------------------------------------------------------ building

    def _data_function(self, opt: Optimization, kind: str) -> cs.Function:
        """``p →`` every numeric input of the plugin but the seeds (see :data:`_DATA_NAMES`)."""
        p = cs.SX.sym("p", opt.np)
        lbx, ubx, lbg, ubg = opt.bounds_function()(p)
        if self.order is not None:  # the plugin's own order: the check's measure is the same in any order
            lbx, ubx, lbg, ubg = self.order.sx_bounds(lbx, ubx, lbg, ubg)
        if kind == "qp":
            H, h, A, lba, uba = opt.qp_function(bounds_as_rows=False)(p)
            b = opt.b(p) if opt.nlin else cs.SX(0, 1)
            return cs.Function("optas_qp_data", [p], [H, h, A, lba, uba, lbx, ubx, cs.densify(b)])
        return cs.Function("optas_bounds", [p], [lbx, ubx, lbg, ubg])

    def _check_function(self, opt: Optimization, kind: str) -> cs.Function:
        """``(x, g or A's nonzeros, bounds[, b]) →`` the scaled violation of the standard form.

        For a QP the rows are ``g = A x + b`` against ``lbg = lba + b``, ``ubg = uba + b``, so
        the measure is the one every other path uses (each row scaled by ``max(1, |g|)``).
        """
        x = cs.SX.sym("x", opt.nx)
        lbx, ubx = cs.SX.sym("lbx", opt.nx), cs.SX.sym("ubx", opt.nx)
        lbg, ubg = cs.SX.sym("lbg", self.n_lam_g), cs.SX.sym("ubg", self.n_lam_g)
        if kind == "qp":
            sp = self.plugin.sparsity_in("a")
            a = cs.SX.sym("a", sp.nnz())
            b = cs.SX.sym("b", self.n_lam_g)
            rows = cs.mtimes(cs.SX(sp, a), x) + b
            violation = violation_measure(cs.vertcat(x, rows), cs.vertcat(lbx, lbg + b), cs.vertcat(ubx, ubg + b))
            return cs.Function("optas_fast_check", [x, a, lbx, ubx, lbg, ubg, b], [violation])
        rows = cs.SX.sym("g", self.n_lam_g)
        measured = (rows, lbg, ubg)
        if self.order is not None:  # the problem's own rows: its measure is the same in any order, not any scale
            measured = self.order.sx_unscaled(rows, lbg, ubg)
        violation = violation_measure(cs.vertcat(x, measured[0]), cs.vertcat(lbx, measured[1]),
                                      cs.vertcat(ubx, measured[2]))
        return cs.Function("optas_fast_check", [x, rows, lbx, ubx, lbg, ubg], [violation])

    def _graph(self, opt: Optimization, data: cs.Function, check: cs.Function) -> cs.Function:
        """``[x0; p; lam_x0; lam_g0] → [x; lam_x; lam_g; violation]``: data, plugin and check in one graph."""
        z = cs.MX.sym("z", sum(self._sizes))
        x0, p, lam_x0, lam_g0 = cs.vertsplit(z, np.cumsum([0] + self._sizes).tolist())
        H, h, A, lba, uba, lbx, ubx, b = data(p)
        r = self.plugin(h=H, g=h, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=x0, lam_x0=lam_x0, lam_a0=lam_g0)
        violation = check(r["x"], A.nz[:], lbx, ubx, lba, uba, b)
        return cs.Function("optas_fast_solve", [z], [cs.vertcat(r["x"], r["lam_x"], r["lam_a"], violation)])

    def _chain(self, data: cs.Function, check: cs.Function) -> None:
        """Bind data → plugin → check on shared arrays.

        Three calls instead of one graph: a plugin that fails inside an MX graph makes CasADi
        print all of its inputs to stderr, which a controller that sometimes meets an
        infeasible problem would do on every such cycle; called on its own, it only raises.
        """
        self._data = BufferedFunction(data)
        self._p = self._data.inputs[0]
        names = _DATA_NAMES[self.kind]
        plugin_in = {self.plugin.index_in(n): a for n, a in zip(names, self._data.outputs) if n != "b"}
        seeds = ("x0", "lam_x0", "lam_a0" if self.kind == "qp" else "lam_g0")
        self._x0, self._lam_x0, self._lam_g0 = (np.zeros(self.plugin.nnz_in(s)) for s in seeds)
        plugin_in.update({self.plugin.index_in(s): a for s, a in zip(seeds, (self._x0, self._lam_x0, self._lam_g0))})
        if self.kind == "nlp":
            plugin_in[self.plugin.index_in("p")] = self._p
        with native_stdout_silenced():  # a buffer is a new plugin memory: qpOASES prints its banner
            self._solver = BufferedFunction(self.plugin, inputs=plugin_in)
        out = self._solver.outputs
        x = out[self.plugin.index_out("x")]
        self._x, self._lam_x = x, out[self.plugin.index_out("lam_x")]
        self._lam_g = out[self.plugin.index_out("lam_a" if self.kind == "qp" else "lam_g")]
        given = (self._data.outputs[names.index("a")] if self.kind == "qp"
                 else out[self.plugin.index_out("g")])
        bounds: List[np.ndarray] = [self._data.outputs[names.index(n)] for n in
                                    (("lbx", "ubx", "lba", "uba", "b") if self.kind == "qp"
                                     else ("lbx", "ubx", "lbg", "ubg"))]
        self._check = BufferedFunction(check, inputs=dict(enumerate([x, given, *bounds])))

    # ------------------------------------------------------------------- solving

    @contextlib.contextmanager
    def after_loop(self) -> Iterator[None]:
        """Within: solves skip the generated loop, for entries whose loop answer was already rejected
        (a batch's map ran it): the loop is deterministic, so running it again would only repeat that."""
        self._skip_loop = True
        try:
            yield
        finally:
            self._skip_loop = False

    def __call__(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> FastResult:
        """``(x, lam_x, lam_g, report)`` of one solve from seeds ``x0``, ``lam_x0``, ``lam_g0`` at parameters ``p``."""
        if self._skip_loop:
            return self._call_chain(x0, p, lam_x0, lam_g0)
        if self.loop is not None:
            return self._call_loop(x0, p, lam_x0, lam_g0)
        if self._single is not None:
            return self._call_single(x0, p, lam_x0, lam_g0)
        return self._call_chain(x0, p, lam_x0, lam_g0)

    def _call_chain(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> FastResult:
        self._p[:] = p
        order = self.order
        if order is None:
            self._x0[:] = x0
            self._lam_x0[:] = lam_x0
            self._lam_g0[:] = lam_g0
        else:
            self._x0[:], self._lam_x0[:], self._lam_g0[:] = order.x(x0), order.x(lam_x0), order.row_duals(lam_g0)
        try:
            code = self._data.run()
            what = f"return code {code}"
        except RuntimeError as e:
            code, what = -1, _message(e)
        if code != 0:
            return self._error(x0, lam_x0, lam_g0, f"problem data at these parameters: {what}")
        solver = self._solver
        try:
            code = solver.run()
        except RuntimeError as e:
            if "process failed" not in str(e):  # raised before solving: its statistics are of an earlier call
                return self._error(x0, lam_x0, lam_g0, _message(e))
            # statistics as a reader: CasADi may be unable to build them (see casadi_options.plugin_stats)
            report = BackendReport(False, None, solver.stats, LAST_ITERATE, max_violation=self._violation())
            return (*self._answer(), report)
        if code != 0:
            return self._error(x0, lam_x0, lam_g0, f"the plugin returned code {code}")
        # The plugin's statistics cost more than this whole solve to read: read them when asked.
        report = BackendReport(True, None, solver.stats, SOLUTION, max_violation=self._violation())
        return (*self._answer(), report)

    def _answer(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, lam_x, lam_g)`` of the plugin's last call, as new arrays in the problem's order."""
        if self.order is None:
            return self._x.copy(), self._lam_x.copy(), self._lam_g.copy()
        return self.order.x_back(self._x), self.order.x_back(self._lam_x), self.order.row_duals_back(self._lam_g)

    def _violation(self) -> float:
        return float(self._check.outputs[0][0]) if self._check.run() == 0 else float("inf")

    @staticmethod
    def _error(x0: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray, what: str) -> FastResult:
        return x0.copy(), lam_x0, lam_g0, BackendReport(False, None, {}, SEED, failure=f"backend error: {what}")

    def _call_single(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> FastResult:
        assert self._single is not None  # called only when the loop was compiled
        nx, np_, _, ng = self._sizes
        z = self._single.inputs[0]
        z[:nx] = x0
        z[nx: nx + np_] = p
        z[nx + np_: 2 * nx + np_] = lam_x0
        z[2 * nx + np_:] = lam_g0
        try:
            code = self._single.run()
        except RuntimeError:
            code = -1
        if code != 0:
            # A failed generated loop leaves its outputs as they were: ask the interpreted plugin why.
            return self._call_chain(x0, p, lam_x0, lam_g0)
        out = self._single.outputs[0]
        return self._single_result(out, x0, p, lam_x0, lam_g0)

    def _call_loop(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> FastResult:
        with self._loop_lock:
            return self._call_single(x0, p, lam_x0, lam_g0)

    def _single_result(self, out: np.ndarray, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray,
                       lam_g0: np.ndarray) -> FastResult:
        nx, _, _, ng = self._sizes
        x, lam_x, lam_g = out[:nx].copy(), out[nx: 2 * nx].copy(), out[2 * nx: 2 * nx + ng].copy()
        if self.loop is None:  # a QP's loop reports failure by its return code
            report = BackendReport(True, "solved (compiled solver loop)", {}, SOLUTION, max_violation=float(out[-1]))
            return x, lam_x, lam_g, report
        violation, stationarity, size, complementarity = out[-4:]
        if self.kkt.confirmed(violation, stationarity, size, complementarity):
            report = BackendReport(True, "solved (compiled solver loop, KKT checked)", {}, SOLUTION,
                                   max_violation=float(violation))
        elif self.kkt.real_time_answer(violation, stationarity, size, complementarity):
            # its steps ran, none of its QPs failed: a real-time answer, judged by its constraints
            report = BackendReport(True, self._real_time_status,
                                   {"iter_count": 1} if self.real_time_iterations == 1 else {}, SOLUTION,
                                   max_violation=float(violation), optimal=False)
        else:  # the generated loop returns 0 whatever happened: the plugin says what it was
            return self._call_chain(x0, p, lam_x0, lam_g0)
        return x, lam_x, lam_g, report


def _message(e: Exception) -> str:
    """The informative last line of a CasADi error (the others are source locations)."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return lines[-1] if lines else type(e).__name__


def _compile_quietly(f: cs.Function, flags: Tuple[str, ...], libraries: Tuple[str, ...],
                     plugin_options: dict) -> cs.Function:
    """A QP's whole solve ``f`` compiled (keyed by its plugin's options too), or an exception; an HPIPM
    call in its source gets HPIPM's defaults first (:func:`~optas.solvers.whole_loop.complete_hpipm_options`:
    CasADi's generated call leaves some options uninitialised)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a failed compile must fall back, not half-work
        return compile_function(f, (*DEFAULT_FLAGS, *flags), libraries=libraries, plugin_options=plugin_options,
                                patch=complete_hpipm_options, patch_id=f"{PATCH_ID}, complete")
