"""An NLP plugin that sees the problem step by step, while the solver keeps the problem's own order.

fatrop's Riccati recursion needs the variables and rows in step order, with
each dynamics row's coefficient on its next state +1 (:mod:`optas.stages`:
such a row is scaled by the inverse of its coefficient). The plugin is created
on :func:`reordered_nlp`; :class:`StepOrder` moves seeds, bounds and multipliers
into its order (a row scaled by ``s`` has its values and bounds times ``s``, a
negative ``s`` swapping the bounds, and its multiplier over ``s``) and the
answer back. The permutation happens on arrays around the plugin's own call,
never inside an MX graph around it: a plugin that fails inside a graph makes
CasADi print all of its inputs, which a controller would then do on every
failed cycle.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Tuple, TypeVar

import casadi as cs
import numpy as np

from ..stages import StageLayout

#: a symbolic type: the moves work alike on SX and MX
Sym = TypeVar("Sym", cs.SX, cs.MX)


def reordered_nlp(nlp: dict, layout: StageLayout) -> dict:
    """``{"x", "p", "f", "g"}`` (SX) with ``x`` and ``g`` in step order and each row scaled."""
    x, g = nlp["x"], nlp["g"]
    return {"x": x[layout.x_order.tolist()], "p": nlp["p"], "f": nlp["f"],
            "g": g[layout.g_order.tolist()] * cs.DM(layout.g_scale)}


class StepOrder:
    """Moves vectors between the problem's order and the plugin's step order (see the module docstring)."""

    def __init__(self, layout: StageLayout):
        self.layout = layout
        self._x, self._g, self._scale = layout.x_order, layout.g_order, layout.g_scale
        self._x_back, self._g_back = np.argsort(self._x), np.argsort(self._g)

    def x(self, v: np.ndarray) -> np.ndarray:
        """A variable-sized vector (seed, bounds, ``lam_x``) in step order."""
        out: np.ndarray = np.asarray(v, dtype=float).ravel()[self._x]
        return out

    def row_bounds(self, lbg: np.ndarray, ubg: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Row bounds in step order, scaled; a negative scale swaps them."""
        lo = self._scale * np.asarray(lbg, dtype=float).ravel()[self._g]
        up = self._scale * np.asarray(ubg, dtype=float).ravel()[self._g]
        return np.minimum(lo, up), np.maximum(lo, up)

    def row_duals(self, v: np.ndarray) -> np.ndarray:
        """Row multipliers (``lam_g``) in step order: over the scale, so that ``λ'ᵀg' = λᵀg``."""
        out: np.ndarray = np.asarray(v, dtype=float).ravel()[self._g] / self._scale
        return out

    def x_back(self, v: np.ndarray) -> np.ndarray:
        """A variable-sized vector of the plugin back in the problem's order."""
        out: np.ndarray = np.asarray(v, dtype=float).ravel()[self._x_back]
        return out

    def rows_back(self, v: np.ndarray) -> np.ndarray:
        """Row values of the plugin back in the problem's order (scale undone)."""
        out: np.ndarray = (np.asarray(v, dtype=float).ravel() / self._scale)[self._g_back]
        return out

    def row_duals_back(self, v: np.ndarray) -> np.ndarray:
        """Row multipliers of the plugin back in the problem's order (scale undone)."""
        out: np.ndarray = (np.asarray(v, dtype=float).ravel() * self._scale)[self._g_back]
        return out

    def sx_bounds(self, lbx: Sym, ubx: Sym, lbg: Sym, ubg: Sym) -> Tuple[Sym, Sym, Sym, Sym]:
        """The same moves on symbolic bounds (SX or MX), for a function that computes them in step order."""
        scale = cs.DM(self._scale)
        lo, up = scale * lbg[self._g.tolist()], scale * ubg[self._g.tolist()]
        return lbx[self._x.tolist()], ubx[self._x.tolist()], cs.fmin(lo, up), cs.fmax(lo, up)


    def symbolic_call(self, plugin: cs.Function, x0: cs.MX, p: cs.MX, lbx: cs.MX, ubx: cs.MX, lbg: cs.MX,
                      ubg: cs.MX, lam_x0: cs.MX, lam_g0: cs.MX) -> Tuple[cs.MX, cs.MX, cs.MX]:
        """``(x, λ_x, λ_g)`` of ``plugin`` (on :func:`reordered_nlp`) in the problem's order, its
        arguments in the problem's order: the moves of :class:`StepOrderedCall` inside a graph, for
        generated code (whose failures print nothing)."""
        x_order, g_order, scale = self._x.tolist(), self._g.tolist(), cs.DM(self._scale)
        lbx_s, ubx_s, lbg_s, ubg_s = self.sx_bounds(lbx, ubx, lbg, ubg)
        r = plugin(x0=x0[x_order], p=p, lbx=lbx_s, ubx=ubx_s, lbg=lbg_s, ubg=ubg_s, lam_x0=lam_x0[x_order],
                   lam_g0=lam_g0[g_order] / scale)
        x_back, g_back = self._x_back.tolist(), self._g_back.tolist()
        return r["x"][x_back], r["lam_x"][x_back], (r["lam_g"] * scale)[g_back]

    def sx_unscaled(self, rows: cs.SX, lbg: cs.SX, ubg: cs.SX) -> Tuple[cs.SX, cs.SX, cs.SX]:
        """Rows and their bounds in step order with the scale undone (for measuring violations)."""
        scale = cs.DM(self._scale)
        lo, up = lbg / scale, ubg / scale
        return rows / scale, cs.fmin(lo, up), cs.fmax(lo, up)


class StepOrderedCall:
    """An nlpsol plugin on :func:`reordered_nlp`, called with and answering in the problem's order."""

    def __init__(self, plugin: cs.Function, order: StepOrder):
        self.plugin = plugin
        self.order = order

    def __call__(self, **args: Any) -> Dict[str, np.ndarray]:
        o = self.order
        given: Mapping[str, Any] = {k: np.asarray(cs.DM(v).full()).ravel() if isinstance(v, cs.DM) else v
                                    for k, v in args.items()}
        call = {"x0": o.x(given["x0"]), "lbx": o.x(given["lbx"]), "ubx": o.x(given["ubx"]), "p": given["p"]}
        call["lbg"], call["ubg"] = o.row_bounds(given["lbg"], given["ubg"])
        if "lam_x0" in given:
            call["lam_x0"] = o.x(given["lam_x0"])
        if "lam_g0" in given:
            call["lam_g0"] = o.row_duals(given["lam_g0"])
        out = self.plugin(**call)
        return {"x": cs.DM(o.x_back(out["x"].full())), "f": out["f"], "g": cs.DM(o.rows_back(out["g"].full())),
                "lam_x": cs.DM(o.x_back(out["lam_x"].full())), "lam_g": cs.DM(o.row_duals_back(out["lam_g"].full())),
                "lam_p": out["lam_p"]}

    def stats(self) -> dict:
        """The plugin's statistics of its last call."""
        return dict(self.plugin.stats())
