"""The bounds of the standard form: fixed values, limits, and what to do when they disagree.

A constraint block whose rows are each one bare decision variable becomes
variable bounds. Blocks of two kinds meet there:

* **fixings** — equalities on bare variables (``initial_configuration``,
  ``fix_configuration``, ``x == value``);
* **limits** — inequalities on bare variables (``enforce_model_limits``,
  ``lo ≤ x ≤ up``); an entry limited twice gets the tighter bound.

The rules, which hold for every backend:

1. A fixed value wins: the entry's bounds are ``[value, value]``, so a value
   outside its limits by round-off (IPOPT's bound relaxation puts a measured
   velocity at 1.0000000043 against a limit of 1) never makes an ill-posed
   problem.
2. How far it is outside is measured, scaled by ``max(1, |value|)``
   (:attr:`StandardBounds.conflict`). A solver compares that with its
   ``feasibility_tol``: within it, the solve goes on; beyond it, the solve
   fails as infeasible and :meth:`StandardBounds.describe` names the entry,
   both values and both constraints.
3. A block marked ``overrides_limits`` (``initial_configuration``: the
   measured state of a controller) is exempt from the limits at its entries;
   the limits hold from the next time step on. Likewise a general row that
   depends on nothing but fixed entries is not part of the problem: entries
   fixed by a bound, or by a linear equality row whose other entries are fixed
   (the integration row ``x₁ = x₀ + dt·v₀`` fixes ``x₁`` when ``x₀`` and
   ``v₀`` are measured). No decision can change such a row (an obstacle row
   at the measured state, or at the step the measurement fixes), and a
   measurement that drifted into a safety margin would otherwise make every
   solve of the cycle infeasible; the solver checks it at each answer
   instead and names it when it is broken (:attr:`StandardBounds.measured_rows`).
4. An entry fixed twice must get one value (within the tolerance); a lower
   limit above an upper one, or a general row with ``lbg > ubg``, is a
   conflict of the same kind (the upper side is raised to the lower one so
   the problem stays well posed).

Parameters are finite at run time (the solvers refuse non-finite ones), so
only numeric bounds can be infinite; those are handled with NumPy when the
problem is built, and only parameter-dependent entries cost symbolic terms.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union, cast

import casadi as cs
import numpy as np

from .sx_container import SXContainer


@dataclass(frozen=True)
class BoundConflict:
    """Bounds that cannot hold together at the current parameters.

    Attributes:
        entry: the entry, e.g. ``"pm/dy/x[0,0]"`` (a variable) or ``"box[3]"`` (a constraint row).
        kind: ``"fixed outside limits"``, ``"fixed twice"`` or ``"lower above upper"``.
        value: the fixed value (or, for ``"fixed twice"``, the first one; for ``"lower above upper"``, the lower bound).
        lower: the lower limit (or the second fixed value, or the lower bound).
        upper: the upper limit (or the second fixed value, or the upper bound).
        sources: the constraints the values came from, in the order of the message.
        amount: how far apart, scaled by ``max(1, |value|)``.
    """

    entry: str
    kind: str
    value: float
    lower: float
    upper: float
    sources: Tuple[str, ...]
    amount: float

    def __str__(self) -> str:
        if self.kind == "fixed outside limits":
            limits = f"limits [{self.lower:.10g}, {self.upper:.10g}] by {' and '.join(self.sources[1:])}"
            return f"{self.entry} fixed at {self.value:.10g} by {self.sources[0]}, {limits}"
        if self.kind == "fixed twice":
            return (f"{self.entry} fixed at {self.value:.10g} by {self.sources[0]} and at {self.lower:.10g} "
                    f"by {self.sources[1]}")
        return (f"{self.entry}: lower bound {self.lower:.10g} by {self.sources[0]} above upper bound "
                f"{self.upper:.10g} by {self.sources[-1]}")


def _scale(v):
    return cs.fmax(1.0, cs.fabs(v))


class StandardBounds:
    """Effective variable and row bounds of a problem, with their conflict measure.

    Args:
        constraints: every constraint block (bare-variable blocks become variable bounds).
        rows: the general-row blocks in the order of ``g``.
        x: the stacked decision variables (SX, nx×1).
        entry_name: ``i → "label[r,c]"`` for entry ``i`` of ``x``.

    Attributes:
        lbx, ubx: effective variable bounds (SX, nx×1); ``lbx ≤ ubx`` for every parameter value.
        lbg, ubg: effective row bounds (SX, ng×1).
        bounded: bool mask of the entries of ``x`` that have bounds.
        conflict: SX scalar ≥ 0 of the parameters: the largest scaled disagreement (0 when none).
        conflict_is_constant: True when ``conflict`` does not depend on the parameters.
        measured_rows: bool per row of ``g``: True where the row depends only on fixed entries
            (see the module docstring; the rows that fix entries are not among them); such rows get
            infinite bounds, and the solver checks them against their own at each answer.
    """

    def __init__(self, constraints: Sequence, rows: Sequence, x: cs.SX, entry_name: Callable[[int], str]):
        nx = x.numel()
        self._blocks = [c for c in constraints if c.bound_indexes is not None]
        self._rows = list(rows)
        self._entry_name = entry_name
        self._describe_fn: Optional[cs.Function] = None
        lo, up = np.full(nx, -np.inf), np.full(nx, np.inf)
        sym_lo: Dict[int, List[cs.SX]] = {}
        sym_up: Dict[int, List[cs.SX]] = {}
        fixed: Dict[int, List[Union[float, cs.SX]]] = {}  # entry → its fixed values (floats or SX), first one wins
        exempt = np.zeros(nx, dtype=bool)
        self.bounded = np.zeros(nx, dtype=bool)
        for c in self._blocks:
            idx = np.asarray(c.bound_indexes, dtype=int)
            self.bounded[idx] = True
            if c.is_equality:
                for i, v in zip(idx.tolist(), _entries(c.lb)):
                    fixed.setdefault(i, []).append(v)
                exempt[idx] |= c.overrides_limits
            else:
                _merge_bounds(lo, sym_lo, idx, c.lb, np.maximum)
                _merge_bounds(up, sym_up, idx, c.ub, np.minimum)
        terms: List[cs.SX] = []
        worst = 0.0  # the numeric part of the conflict, found with NumPy
        # Not fixed: a lower limit above an upper one (the upper side is raised to it).
        both = np.isfinite(lo) & np.isfinite(up) & ~np.isin(np.arange(nx), list(fixed))
        crossed = both & (lo > up)
        if crossed.any():
            worst = max(worst, float(np.max((lo - up)[crossed]
                                            / np.maximum(1.0, np.minimum(abs(lo), abs(up))[crossed]))))
            up = np.where(crossed, lo, up)
        lbx = _bounds_vector(lo, sym_lo, cs.fmax)
        ubx = _bounds_vector(up, sym_up, cs.fmin)
        for i in sorted(set(sym_lo) | set(sym_up)):
            if i in fixed or not (np.isfinite(lo[i]) or i in sym_lo) or not (np.isfinite(up[i]) or i in sym_up):
                continue
            lo_i, up_i = lbx[i], ubx[i]
            terms.append((lo_i - up_i) / cs.fmax(1.0, cs.fmin(cs.fabs(lo_i), cs.fabs(up_i))))
            ubx[i] = cs.fmax(up_i, lo_i)
        # Fixed: the first value wins; measure how far it is from its limits and from other fixings.
        for i, values in fixed.items():
            first = values[0]
            for other in values[1:]:
                if _is_num(first) and _is_num(other):
                    worst = max(worst, abs(float(other) - float(first)) / max(1.0, abs(float(first))))
                else:
                    terms.append(cs.fabs(cs.SX(other) - first) / _scale(cs.SX(first)))
            if not exempt[i] and (np.isfinite(lo[i]) or np.isfinite(up[i]) or i in sym_lo or i in sym_up):
                if _is_num(first) and i not in sym_lo and i not in sym_up:
                    f = float(first)
                    worst = max(worst, max(lo[i] - f, f - up[i]) / max(1.0, abs(f)))
                else:
                    f = cs.SX(first)
                    terms.append(cs.fmax(lbx[i] - f, f - ubx[i]) / _scale(f))
            lbx[i] = first
            ubx[i] = first
        self.lbx, self.ubx = lbx, ubx
        measured = np.zeros(nx, dtype=bool)
        measured[list(fixed)] = True
        self.measured_rows = self._measured_rows(x, measured)
        self.lbg, self.ubg, worst = self._row_bounds(worst, terms)
        if terms:
            self.conflict = cs.mmax(cs.vertcat(cs.SX(max(worst, 0.0)), *terms))
        else:
            self.conflict = cs.SX(max(worst, 0.0))
        self.conflict_is_constant = bool(self.conflict.is_constant())

    def _measured_rows(self, x: cs.SX, fixed: np.ndarray) -> np.ndarray:
        """Rows of ``g`` that depend on no decision variable but ``fixed`` ones and on the entries the
        linear equality rows fix from them, one after the other (the fixing rows themselves excluded)."""
        ng = sum(c.size for c in self._rows)
        if not ng:
            return np.zeros(ng, dtype=bool)
        g = cs.vertcat(*(c.g for c in self._rows))
        sp = cs.jacobian_sparsity(g, x)
        row_ptr, cols = (np.asarray(a, dtype=np.int64) for a in sp.get_crs())
        col_ptr, rows_of = (np.asarray(a, dtype=np.int64) for a in sp.get_ccs())
        fixed = fixed.copy()
        unfixed = np.add.reduceat(~fixed[cols], row_ptr[:-1]) if cols.size else np.zeros(ng, dtype=np.int64)
        unfixed[row_ptr[:-1] == row_ptr[1:]] = 0  # reduceat reads the next row's first entry for an empty row
        unfixed = unfixed.astype(np.int64)
        coefficient = self._fixing_coefficients(x, ng)
        used = np.zeros(ng, dtype=bool)
        queue = [r for r in coefficient if unfixed[r] == 1]
        while queue:
            r = queue.pop()
            if used[r] or unfixed[r] != 1:
                continue
            j = int(next(c for c in cols[row_ptr[r]:row_ptr[r + 1]] if not fixed[c]))
            if not coefficient[r](j):  # a coefficient that may be zero (a parameter) fixes nothing
                continue
            used[r], fixed[j] = True, True
            for r2 in rows_of[col_ptr[j]:col_ptr[j + 1]].tolist():
                unfixed[r2] -= 1
                if unfixed[r2] == 1 and r2 in coefficient:
                    queue.append(r2)
        return cast(np.ndarray, (unfixed == 0) & ~used)

    def _fixing_coefficients(self, x: cs.SX, ng: int) -> Dict[int, Callable[[int], bool]]:
        """Row of ``g`` → ``j ↦`` True when the row is a linear equality whose coefficient of ``x[j]``
        is a nonzero number (so the row fixes ``x[j]`` once its other entries are fixed). A block's
        Jacobian is made when one of its rows is first asked (most problems ask none)."""
        out: Dict[int, Callable[[int], bool]] = {}
        jacobians: Dict[int, cs.SX] = {}

        def nonzero_number(j: int, block: int, r: int) -> bool:
            if block not in jacobians:
                jacobians[block] = cs.jacobian(self._rows[block].g, x)
            a = jacobians[block][r, j]
            return bool(a.is_constant() and float(cs.evalf(a)) != 0.0)

        k = 0
        for b, c in enumerate(self._rows):
            if c.is_equality and c.is_linear:
                for r in range(c.size):
                    out[k + r] = functools.partial(nonzero_number, block=b, r=r)
            k += c.size
        return out

    def _row_bounds(self, worst: float, terms: List[cs.SX]) -> Tuple[cs.SX, cs.SX, float]:
        """``lbg``, ``ubg`` of the general rows, with ``ubg`` raised where a lower bound could pass it."""
        if not self._rows:
            return cs.SX(0, 1), cs.SX(0, 1), worst
        lbs, ubs = [], []
        k = 0
        for c in self._rows:
            lb, ub = c.lb, c.ub
            skip = np.flatnonzero(self.measured_rows[k: k + c.size]).tolist()
            k += c.size
            if skip:  # rows of the measurement alone: not enforced (see the module docstring)
                lb, ub = cs.SX(lb), cs.SX(ub)
                lb[skip], ub[skip] = -np.inf, np.inf
                if len(skip) == c.size:
                    lbs.append(lb)
                    ubs.append(ub)
                    continue
            if not c.is_equality:
                if lb.is_constant() and ub.is_constant():
                    lo, up = (np.asarray(cs.evalf(b)).ravel() for b in (lb, ub))
                    crossed = np.isfinite(lo) & np.isfinite(up) & (lo > up)
                    if crossed.any():
                        worst = max(worst, float(np.max((lo - up)[crossed]
                                                        / np.maximum(1.0, np.minimum(abs(lo), abs(up))[crossed]))))
                        ub = cs.SX(cs.DM(np.where(crossed, lo, up)))
                else:
                    ub = cs.SX(ub)
                    for r, (l_r, u_r) in enumerate(zip(_entries(lb), _entries(ub))):
                        if _is_num(l_r) and _is_num(u_r):
                            if float(l_r) > float(u_r):
                                worst = max(worst, (float(l_r) - float(u_r))
                                            / max(1.0, min(abs(float(l_r)), abs(float(u_r)))))
                                ub[r] = float(l_r)
                            continue
                        if (_is_num(l_r) and float(l_r) == -np.inf) or (_is_num(u_r) and float(u_r) == np.inf):
                            continue
                        l_s, u_s = cs.SX(l_r), cs.SX(u_r)
                        terms.append((l_s - u_s) / cs.fmax(1.0, cs.fmin(cs.fabs(l_s), cs.fabs(u_s))))
                        ub[r] = cs.fmax(u_s, l_s)
            lbs.append(lb)
            ubs.append(ub)
        return cs.vertcat(*lbs), cs.vertcat(*ubs), worst

    # ------------------------------------------------------------- describing

    def describe(self, p: cs.SX, p_value: np.ndarray, tol: float) -> List[BoundConflict]:
        """The conflicts larger than ``tol`` at parameter values ``p_value`` (``p``: the problem's SX parameters).

        Run only after a solve failed on a conflict, so it favours clarity over speed.
        """
        if self._describe_fn is None:
            parts = [e for c in self._blocks for e in (c.lb, c.ub)] + [e for c in self._rows for e in (c.lb, c.ub)]
            self._describe_fn = cs.Function("describe_bounds", [p], [cs.vertcat(*[cs.vec(e) for e in parts])]
                                            if parts else [cs.SX(0, 1)])
        values = np.asarray(self._describe_fn(p_value)).ravel()
        out: List[BoundConflict] = []
        k = 0
        nx = self.bounded.size
        lo, up = np.full(nx, -np.inf), np.full(nx, np.inf)
        lo_src, up_src = np.full(nx, -1), np.full(nx, -1)
        fixings: Dict[int, List[Tuple[float, int]]] = {}
        exempt = np.zeros(nx, dtype=bool)
        for b, c in enumerate(self._blocks):
            n = c.size
            lb, ub = values[k: k + n], values[k + n: k + 2 * n]
            k += 2 * n
            idx = np.asarray(c.bound_indexes, dtype=int)
            if c.is_equality:
                for i, v in zip(idx.tolist(), lb.tolist()):
                    fixings.setdefault(i, []).append((v, b))
                exempt[idx] |= c.overrides_limits
                continue
            for i, lv, uv in zip(idx.tolist(), lb.tolist(), ub.tolist()):
                if lv > lo[i]:
                    lo[i], lo_src[i] = lv, b
                if uv < up[i]:
                    up[i], up_src[i] = uv, b
        src = [c.source() for c in self._blocks]
        for i, values_i in sorted(fixings.items()):
            f, fb = values_i[0]
            for v, vb in values_i[1:]:
                amount = abs(v - f) / max(1.0, abs(f))
                if amount > tol:
                    out.append(BoundConflict(self._entry_name(i), "fixed twice", f, v, v, (src[fb], src[vb]), amount))
            if exempt[i]:
                continue
            amount = max(lo[i] - f, f - up[i]) / max(1.0, abs(f))
            if amount > tol:
                limit_sources = tuple(dict.fromkeys(src[s] for s in (lo_src[i], up_src[i]) if s >= 0))
                out.append(BoundConflict(self._entry_name(i), "fixed outside limits", f, lo[i], up[i],
                                         (src[fb],) + limit_sources, amount))
        for i in np.flatnonzero(np.isfinite(lo) & np.isfinite(up) & (lo > up)).tolist():
            if i in fixings:
                continue
            amount = (lo[i] - up[i]) / max(1.0, min(abs(lo[i]), abs(up[i])))
            if amount > tol:
                out.append(BoundConflict(self._entry_name(i), "lower above upper", lo[i], lo[i], up[i],
                                         (src[lo_src[i]], src[up_src[i]]), amount))
        row = 0
        for c in self._rows:
            n = c.size
            lb, ub = values[k: k + n], values[k + n: k + 2 * n]
            k += 2 * n
            measured = self.measured_rows[row: row + n]
            row += n
            if c.is_equality:
                continue
            for r in np.flatnonzero(np.isfinite(lb) & np.isfinite(ub) & (lb > ub) & ~measured).tolist():
                amount = (lb[r] - ub[r]) / max(1.0, min(abs(lb[r]), abs(ub[r])))
                if amount > tol:
                    out.append(BoundConflict(f"{c.label}[{r}]", "lower above upper", lb[r], lb[r], ub[r],
                                             (c.source(),), amount))
        return out


def entry_namer(container: SXContainer) -> Callable[[int], str]:
    """``i → "label[row,col]"`` for entry ``i`` of ``container.vec()`` (column-major within each label)."""
    starts, labels, rows = [], [], []
    i = 0
    for label, value in container.items():
        starts.append(i)
        labels.append(label)
        rows.append(value.shape[0])
        i += value.numel()
    starts_a = np.asarray(starts)

    def name(k: int) -> str:
        j = int(np.searchsorted(starts_a, k, side="right")) - 1
        offset = k - starts[j]
        return f"{labels[j]}[{offset % rows[j]},{offset // rows[j]}]"

    return name


# ------------------------------------------------------------------ helpers

def _is_num(v: object) -> bool:
    return isinstance(v, float)


def _entries(v: cs.SX) -> List[Union[float, cs.SX]]:
    """The entries of a column: floats where constant, SX scalars where they depend on parameters."""
    if v.is_constant():
        return cast(List[Union[float, cs.SX]], np.asarray(cs.evalf(v)).ravel().tolist())
    return [float(e) if e.is_constant() else e for e in cs.vertsplit(cs.densify(v))]


def _merge_bounds(num: np.ndarray, sym: Dict[int, List[cs.SX]], idx: np.ndarray, bound: cs.SX,
                  op: np.ufunc) -> None:
    """Tighten ``num[idx]`` with the numeric entries of ``bound``; collect its symbolic entries in ``sym``."""
    if bound.is_constant():
        op.at(num, idx, np.asarray(cs.evalf(bound)).ravel())
        return
    for i, e in zip(idx.tolist(), _entries(bound)):
        if _is_num(e):
            num[i] = op(num[i], e)
        else:
            sym.setdefault(i, []).append(e)


def _bounds_vector(num: np.ndarray, sym: Dict[int, List[cs.SX]], op: Callable) -> cs.SX:
    """Column of bounds: numeric entries, replaced by ``op`` (fmax/fmin) of the symbolic ones where present."""
    out = cs.SX(cs.DM(num))
    if sym:
        keys = sorted(sym)
        values = []
        for i in keys:
            e = sym[i][0]
            for other in sym[i][1:]:
                e = op(e, other)
            if np.isfinite(num[i]):
                e = op(e, float(num[i]))
            values.append(e)
        out[keys] = cs.vertcat(*values)
    return out
