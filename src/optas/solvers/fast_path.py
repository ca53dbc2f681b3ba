"""The control-loop fast path: a whole solve as one or three native calls on preallocated buffers.

:class:`FastCall` evaluates the numeric bounds and QP data, the plugin and a
feasibility check with no NumPy↔DM conversion at all. With ``compile=True``
the problem's functions are generated as C, compiled with gcc and cached on
disk by a hash of the problem (:mod:`optas.codegen`), and a plugin whose loop
has C code generation (``qrqp``) is compiled together with them into a single
function: the whole solve is one native call. Any other plugin keeps its own
native loop, and the solve is a chain of three buffered calls that share
their arrays (data → plugin → check), so nothing is copied between them.

A solve counts as successful when the plugin did not report failure and the
result satisfies every bound and constraint to ``feasibility_tol``.
"""

from __future__ import annotations

import warnings
from typing import Callable, List, Optional, Tuple

import casadi as cs
import numpy as np

from ..codegen import compile_function, find_compiler
from ..optimization import Optimization
from ._numeric import BufferedFunction

#: the plugin's numeric inputs that the data function provides, in its output order
_DATA_NAMES = {"qp": ("h", "g", "a", "lba", "uba", "lbx", "ubx"), "nlp": ("lbx", "ubx", "lbg", "ubg")}


class FastCall:
    """Solve ``opt`` with a CasADi plugin made by ``make_plugin(options)``, on preallocated buffers.

    Args:
        opt: the built problem.
        kind: ``"nlp"`` (an ``nlpsol`` plugin) or ``"qp"`` (a ``conic`` plugin).
        make_plugin: creates the plugin Function from an options dict.
        options: plugin options (``error_on_fail`` is forced on: failures surface as exceptions).
        compile: generate and compile C code (cached on disk).
        feasibility_tol: largest bound/constraint violation accepted as solved.
    """

    def __init__(self, opt: Optimization, kind: str, make_plugin: Callable[[dict], cs.Function], options: dict,
                 compile: bool = False, feasibility_tol: float = 1e-6):
        self.kind = kind
        self.feasibility_tol = float(feasibility_tol)
        options = dict(options)
        options["error_on_fail"] = True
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
        if want and kind == "qp":
            try:  # the whole solve, plugin loop included, as one C library
                self._single = BufferedFunction(_compile_quietly(self._graph(opt, data, check)))
                self.compiled = "solver loop and problem functions"
            except Exception:
                pass  # this plugin's loop has no C code generation: it keeps its native loop
        if self._single is None:
            if want:
                data, check = compile_function(data), compile_function(check)
                self.compiled = "problem functions"
            self._chain(data, check)

    # ------------------------------------------------------------------ building

    @staticmethod
    def _data_function(opt: Optimization, kind: str) -> cs.Function:
        """``p →`` every numeric input of the plugin but the seeds (see :data:`_DATA_NAMES`)."""
        p = cs.SX.sym("p", opt.np)
        lbx, ubx, lbg, ubg = opt.bounds_function()(p)
        if kind == "qp":
            H, h, A, lba, uba = opt.qp_function(bounds_as_rows=False)(p)
            return cs.Function("optas_qp_data", [p], [H, h, A, lba, uba, lbx, ubx])
        return cs.Function("optas_bounds", [p], [lbx, ubx, lbg, ubg])

    def _check_function(self, opt: Optimization, kind: str) -> cs.Function:
        """``(x, rows or A's nonzeros, bounds) →`` the largest bound or constraint violation.

        Infinite bounds give -inf terms, which mmax ignores.
        """
        x = cs.SX.sym("x", opt.nx)
        lbx, ubx = cs.SX.sym("lbx", opt.nx), cs.SX.sym("ubx", opt.nx)
        lbg, ubg = cs.SX.sym("lbg", self.n_lam_g), cs.SX.sym("ubg", self.n_lam_g)
        if kind == "qp":
            sp = self.plugin.sparsity_in("a")
            a = cs.SX.sym("a", sp.nnz())
            rows, given = cs.mtimes(cs.SX(sp, a), x), a
        else:
            rows = given = cs.SX.sym("g", self.n_lam_g)
        violation = cs.mmax(cs.vertcat(cs.SX(0), lbx - x, x - ubx, lbg - rows, rows - ubg))
        return cs.Function("optas_fast_check", [x, given, lbx, ubx, lbg, ubg], [violation])

    def _graph(self, opt: Optimization, data: cs.Function, check: cs.Function) -> cs.Function:
        """``[x0; p; lam_x0; lam_g0] → [x; lam_x; lam_g; violation]``: data, plugin and check in one graph."""
        z = cs.MX.sym("z", sum(self._sizes))
        x0, p, lam_x0, lam_g0 = cs.vertsplit(z, np.cumsum([0] + self._sizes).tolist())
        H, h, A, lba, uba, lbx, ubx = data(p)
        r = self.plugin(h=H, g=h, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=x0, lam_x0=lam_x0, lam_a0=lam_g0)
        violation = check(r["x"], A.nz[:], lbx, ubx, lba, uba)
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
        plugin_in = {self.plugin.index_in(n): a for n, a in zip(names, self._data.outputs)}
        seeds = ("x0", "lam_x0", "lam_a0" if self.kind == "qp" else "lam_g0")
        self._x0, self._lam_x0, self._lam_g0 = (np.zeros(self.plugin.nnz_in(s)) for s in seeds)
        plugin_in.update({self.plugin.index_in(s): a for s, a in zip(seeds, (self._x0, self._lam_x0, self._lam_g0))})
        if self.kind == "nlp":
            plugin_in[self.plugin.index_in("p")] = self._p
        self._solver = BufferedFunction(self.plugin, inputs=plugin_in)
        out = self._solver.outputs
        x = out[self.plugin.index_out("x")]
        self._x, self._lam_x = x, out[self.plugin.index_out("lam_x")]
        self._lam_g = out[self.plugin.index_out("lam_a" if self.kind == "qp" else "lam_g")]
        given = (self._data.outputs[names.index("a")] if self.kind == "qp"
                 else out[self.plugin.index_out("g")])
        bounds: List[np.ndarray] = [self._data.outputs[names.index(n)] for n in
                                    (("lbx", "ubx", "lba", "uba") if self.kind == "qp" else ("lbx", "ubx", "lbg", "ubg"))]
        self._check = BufferedFunction(check, inputs=dict(enumerate([x, given, *bounds])))

    # ------------------------------------------------------------------- solving

    def __call__(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray,
                 lam_g0: np.ndarray) -> Tuple[Optional[np.ndarray], np.ndarray, np.ndarray, bool, float]:
        """``(x, lam_x, lam_g, success, violation)``; ``x`` is ``None`` when the plugin raised."""
        if self._single is not None:
            return self._call_single(x0, p, lam_x0, lam_g0)
        self._p[:] = p
        self._x0[:] = x0
        self._lam_x0[:] = lam_x0
        self._lam_g0[:] = lam_g0
        try:
            self._data._trigger()
            self._solver._trigger()
        except RuntimeError:
            return None, lam_x0, lam_g0, False, np.inf
        self._check._trigger()
        v = float(self._check.outputs[0][0])
        return self._x.copy(), self._lam_x.copy(), self._lam_g.copy(), v <= self.feasibility_tol, v

    def _call_single(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray,
                     lam_g0: np.ndarray) -> Tuple[Optional[np.ndarray], np.ndarray, np.ndarray, bool, float]:
        nx, np_, _, ng = self._sizes
        z = self._single.inputs[0]
        z[:nx] = x0
        z[nx: nx + np_] = p
        z[nx + np_: 2 * nx + np_] = lam_x0
        z[2 * nx + np_:] = lam_g0
        try:
            self._single._trigger()
        except RuntimeError:
            return None, lam_x0, lam_g0, False, np.inf
        out = self._single.outputs[0]
        v = float(out[-1])
        return (out[:nx].copy(), out[nx: 2 * nx].copy(), out[2 * nx: 2 * nx + ng].copy(),
                v <= self.feasibility_tol, v)


def _compile_quietly(f: cs.Function) -> cs.Function:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a failed compile must fall back, not half-work
        return compile_function(f)
