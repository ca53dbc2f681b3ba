"""The control-loop fast path: a whole solve as one (compiled) CasADi call.

:class:`FastCall` wraps the numeric bounds, the QP data (for QP plugins), the
plugin itself and a feasibility check into a single ``casadi.Function``
``(x0, p, lam_x0, lam_g0) → (x, lam_x, lam_g, violation)``. Python then pays
one call per solve instead of one per piece. With ``compile=True`` that
Function is generated as C, compiled with gcc and cached on disk by a hash of
the problem (:mod:`optas.codegen`), so the solver loop itself (e.g.
``sqpmethod`` with ``qrqp``) runs as native code and a second run does not
recompile. Plugins whose loop cannot be generated as C keep their own native
loop, and only the problem's functions are compiled.

A solve counts as successful when the plugin did not report failure and the
result satisfies every bound and constraint to ``feasibility_tol``.
"""

from __future__ import annotations

import warnings
from typing import Callable, Optional, Tuple

import casadi as cs
import numpy as np

from ..codegen import compile_function, find_compiler
from ..optimization import Optimization
from ._numeric import BufferedFunction


class FastCall:
    """One-call solve of ``opt`` with a CasADi plugin made by ``make_plugin(options)``.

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
        data = self._data_function(opt, kind)
        want = compile and find_compiler() is not None
        if compile and not want:
            warnings.warn("optas: no C compiler found; the fast path runs interpreted", RuntimeWarning, stacklevel=3)
        self.call = self._graph(opt, data)
        if want and kind == "nlp":
            # The NLP's functions arrive compiled (codegen.compiled_nlp); the loop is the plugin's C++.
            compiled_data = compile_function(data)
            if compiled_data is not data:
                self.call = self._graph(opt, compiled_data)
            self.compiled = "problem functions"
        elif want:
            try:  # the whole solve, plugin loop included, as one C library
                self.call = _compile_quietly(self.call)
                self.compiled = "solver loop and problem functions"
            except Exception:
                # This plugin's loop has no C code generation: keep its native loop, compile the problem.
                compiled_data = compile_function(data)
                if compiled_data is not data:
                    self.call = self._graph(opt, compiled_data)
                    self.compiled = "problem functions"
        # Evaluate on preallocated arrays: no NumPy↔DM conversion at all per solve.
        self._buffered = BufferedFunction(self.call)
        self._z = self._buffered.inputs[0]

    def _graph(self, opt: Optimization, data: cs.Function) -> cs.Function:
        """``[x0; p; lam_x0; lam_g0] → [x; lam_x; lam_g; violation]`` around ``self.plugin``.

        One stacked input and one stacked output: each NumPy↔DM conversion at
        the Python boundary costs about as much as a small QP, so there is one of each.
        """
        sizes = [opt.nx, opt.np, opt.nx, self.n_lam_g]
        z = cs.MX.sym("z", sum(sizes))
        x0, p, lam_x0, lam_g0 = cs.vertsplit(z, np.cumsum([0] + sizes).tolist())
        if self.kind == "qp":
            H, h, A, lba, uba, lbx, ubx = data(p)
            r = self.plugin(h=H, g=h, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=x0, lam_x0=lam_x0, lam_a0=lam_g0)
            x, lam_g = r["x"], r["lam_a"]
            rows, lbg, ubg = cs.mtimes(A, x), lba, uba
        else:
            lbx, ubx, lbg, ubg = data(p)
            r = self.plugin(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, lam_x0=lam_x0, lam_g0=lam_g0)
            x, lam_g, rows = r["x"], r["lam_g"], r["g"]
        # Infinite bounds give -inf terms, which mmax ignores.
        violation = cs.mmax(cs.vertcat(cs.MX(0), lbx - x, x - ubx, lbg - rows, rows - ubg))
        self._sizes = sizes
        return cs.Function("optas_fast_solve", [z], [cs.vertcat(x, r["lam_x"], lam_g, violation)])

    @staticmethod
    def _data_function(opt: Optimization, kind: str) -> cs.Function:
        """``p →`` every numeric input of the plugin but the seeds."""
        p = cs.SX.sym("p", opt.np)
        lbx, ubx, lbg, ubg = opt.bounds_function()(p)
        if kind == "qp":
            H, h, A, lba, uba = opt.qp_function(bounds_as_rows=False)(p)
            return cs.Function("optas_qp_data", [p], [H, h, A, lba, uba, lbx, ubx])
        return cs.Function("optas_bounds", [p], [lbx, ubx, lbg, ubg])

    def __call__(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray,
                 lam_g0: np.ndarray) -> Tuple[Optional[np.ndarray], np.ndarray, np.ndarray, bool, float]:
        """``(x, lam_x, lam_g, success, violation)``; ``x`` is ``None`` when the plugin raised."""
        nx, np_, _, ng = self._sizes
        z = self._z
        z[:nx] = x0
        z[nx: nx + np_] = p
        z[nx + np_: 2 * nx + np_] = lam_x0
        z[2 * nx + np_:] = lam_g0
        try:
            out = self._buffered()[0]
        except RuntimeError:
            return None, lam_x0, lam_g0, False, np.inf
        v = float(out[-1])
        return (out[:nx].copy(), out[nx: 2 * nx].copy(), out[2 * nx: 2 * nx + ng].copy(),
                v <= self.feasibility_tol, v)


def _compile_quietly(f: cs.Function) -> cs.Function:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a failed compile must fall back, not half-work
        return compile_function(f)
