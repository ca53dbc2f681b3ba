"""The time-step structure of a built problem, for solvers that exploit it (fatrop's Riccati recursion).

A trajectory problem stacks its decision variables label by label (all of
``q``, then all of ``dq``); an optimal-control solver wants them step by step,
``[x_0, u_0, x_1, u_1, …, x_N, u_N]``, with the rows of each step together:
first the dynamics rows ``x_{k+1} = f(x_k, u_k)`` in the order of ``x_{k+1}``,
then the step's other (path) rows. :func:`stage_layout` finds that order from
the problem alone:

* a variable's step is its column in its label (every label has ``T`` or
  ``T − 1`` columns);
* a row that touches one step is a path row of that step; a row that touches
  steps ``k`` and ``k + 1`` is a dynamics row of step ``k`` when it is an
  equality with exactly one variable of step ``k + 1``, with a constant
  coefficient (the variables that appear so are the states, the others the
  controls);
* the Hessian of the cost and of the nonlinear rows couples no two steps.

Anything else (a variable shared by all steps, a row over three steps, a cost
on ``q_{k+1} − q_k``) is refused with the reason, naming the entry: such a
problem is not an optimal-control layout, and a structure-exploiting solver
would factor the wrong matrix.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Dict, List, NamedTuple, Tuple

import casadi as cs
import numpy as np

if TYPE_CHECKING:  # for the annotations only: the problem imports this module (Optimization.stage_layout)
    from .optimization import Optimization


class NotStaged(ValueError):
    """The problem has no optimal-control layout; the message says which entry breaks it."""


class StageLayout(NamedTuple):
    """The problem's variables and rows in step order (``N + 1`` steps, ``N`` transitions).

    Attributes:
        x_order: (nx,) index into the stacked ``x`` of each variable, step by step: the step's
            states, then its controls.
        g_order: (ng,) index into ``g`` of each row, step by step: the step's dynamics rows (in
            the order of the next step's states), then its path rows.
        g_scale: (ng,) per reordered row, the factor that gives a dynamics row the coefficient +1
            on its next state (1 for path rows).
        nx: states per step (``N + 1`` entries).
        nu: controls per step.
        ng: path rows per step.
    """

    x_order: np.ndarray
    g_order: np.ndarray
    g_scale: np.ndarray
    nx: Tuple[int, ...]
    nu: Tuple[int, ...]
    ng: Tuple[int, ...]

    @property
    def N(self) -> int:
        """Number of transitions (steps − 1)."""
        return len(self.nx) - 1


def stage_layout(opt: "Optimization") -> StageLayout:
    """The :class:`StageLayout` of ``opt``; raises :class:`NotStaged` (with the reason) when it has none."""
    step = _steps_of_variables(opt)
    T = int(step.max()) + 1 if step.size else 0
    if T < 2:
        raise NotStaged("the problem has a single time step")
    rows = rows_by_column(cs.jacobian_sparsity(opt.g, opt.x), opt.ng)
    path: List[List[int]] = [[] for _ in range(T)]
    dynamics: List[Dict[int, int]] = [{} for _ in range(T)]  # per step: next-step variable → row
    for r, cols in enumerate(rows):
        if not cols.size:
            path[0].append(r)
            continue
        steps = step[cols]
        k, last = int(steps.min()), int(steps.max())
        if k == last:
            path[k].append(r)
            continue
        ahead = cols[steps == last]
        if last != k + 1 or ahead.size != 1:
            raise NotStaged(f"row {opt.g_row_name(r)} couples steps {k} and {last}"
                            + (f" through {ahead.size} variables of step {last}" if last == k + 1 else ""))
        if not opt.is_equality_row[r]:  # a solver in step order closes every such row as an equality
            raise NotStaged(f"row {opt.g_row_name(r)} couples steps {k} and {last} and is an inequality "
                            "(dynamics rows are equalities)")
        v = int(ahead[0])
        if v in dynamics[k]:
            raise NotStaged(f"rows {opt.g_row_name(dynamics[k][v])} and {opt.g_row_name(r)} both give "
                            f"{opt.x_entry_name(v)} from step {k}")
        dynamics[k][v] = r
    if not any(dynamics):
        raise NotStaged("no row links two steps (no dynamics)")
    state_keys = {_key(opt, v) for k in range(T) for v in dynamics[k]}
    states, controls = _split_steps(opt, step, T, state_keys)
    for k in range(T - 1):
        if set(dynamics[k]) != set(states[k + 1]):
            missing = sorted(set(states[k + 1]) - set(dynamics[k]))
            raise NotStaged(f"state {opt.x_entry_name(missing[0]) if missing else '?'} of step {k + 1} has no "
                            f"dynamics row from step {k}")
    dyn_rows = [dynamics[k][v] for k in range(T - 1) for v in states[k + 1]]
    coefficients = _next_state_coefficients(opt, dyn_rows, [v for k in range(T - 1) for v in states[k + 1]])
    _check_no_coupling(opt, step)
    scale_of = dict(zip(dyn_rows, 1.0 / coefficients))
    g_order: List[int] = []
    for k in range(T):
        if k < T - 1:
            g_order += [dynamics[k][v] for v in states[k + 1]]
        g_order += path[k]
    return StageLayout(
        x_order=np.array([v for k in range(T) for v in states[k] + controls[k]], dtype=np.intp),
        g_order=np.array(g_order, dtype=np.intp),
        g_scale=np.array([scale_of.get(r, 1.0) for r in g_order]),
        nx=tuple(len(s) for s in states),
        nu=tuple(len(c) for c in controls),
        ng=tuple(len(p) for p in path),
    )


def _steps_of_variables(opt: "Optimization") -> np.ndarray:
    """Step of each entry of the stacked ``x``: its column in its label."""
    T = max((slot.shape[1] for slot in opt.layout.x.values()), default=0)
    step = np.zeros(opt.nx, dtype=np.intp)
    for label, slot in opt.layout.x.items():
        m, n = slot.shape
        if T > 1 and n not in (T, T - 1):
            raise NotStaged(f"decision variable {label!r} has {n} column{'s' if n != 1 else ''}; a step layout "
                            f"needs one per step (T = {T} or T − 1)")
        step[slot.start: slot.start + m * n] = np.repeat(np.arange(n), m)
    return step


def _key(opt: "Optimization", v: int) -> Tuple[str, int]:
    """``(label, row)`` of stacked entry ``v``: the same state at every step."""
    for label, slot in opt.layout.x.items():
        if slot.start <= v < slot.start + slot.size:
            return label, (v - slot.start) % slot.shape[0]
    raise IndexError(v)


def _split_steps(opt: "Optimization", step: np.ndarray, T: int, state_keys: set) -> Tuple[List[List[int]],
                                                                                        List[List[int]]]:
    """Per step, its states and its controls (each in stacking order)."""
    states: List[List[int]] = [[] for _ in range(T)]
    controls: List[List[int]] = [[] for _ in range(T)]
    for label, slot in opt.layout.x.items():
        m = slot.shape[0]
        for i in range(slot.size):
            v = slot.start + i
            (states if (label, i % m) in state_keys else controls)[int(step[v])].append(v)
    for k in range(T):
        states[k].sort()
        controls[k].sort()
    return states, controls


def rows_by_column(sp: cs.Sparsity, n_rows: int) -> List[np.ndarray]:
    """The columns of each of the ``n_rows`` rows of ``sp`` (a Jacobian's: the variables each row reads)."""
    colind, row = sp.get_ccs()
    cols = np.repeat(np.arange(sp.size2()), np.diff(colind))
    order = np.argsort(np.asarray(row, dtype=np.intp), kind="stable")
    bounds = np.searchsorted(np.asarray(row)[order], np.arange(n_rows + 1))
    by_row = cols[order]
    return [by_row[bounds[r]: bounds[r + 1]] for r in range(n_rows)]


def _next_state_coefficients(opt: "Optimization", rows: List[int], nxt: List[int]) -> np.ndarray:
    """Each dynamics row's coefficient on its next state; refuses one that is not a nonzero constant."""
    if not rows:
        return np.zeros(0)
    J = cs.jacobian(opt.g[rows], opt.x[nxt])  # row i, column i: row rows[i] on state nxt[i]
    if not J.is_constant():
        raise NotStaged(f"row {opt.g_row_name(rows[0])}: its next state enters nonlinearly or with a "
                        "parameter-dependent coefficient")
    D = cs.DM(J)
    coefficients = np.zeros(len(rows))
    colind, row = D.sparsity().get_ccs()
    values = np.asarray(D.nonzeros())
    for j in range(len(rows)):
        for k in range(colind[j], colind[j + 1]):
            if row[k] == j:
                coefficients[j] = values[k]
    bad = np.flatnonzero(coefficients == 0.0)
    if bad.size:  # a zero on the diagonal: the row's next-step entry cancels at every point
        k = int(bad[0])
        raise NotStaged(f"row {opt.g_row_name(rows[k])} has no coefficient on {opt.x_entry_name(nxt[k])}")
    return coefficients


def _check_no_coupling(opt: "Optimization", step: np.ndarray) -> None:
    """Refuse a Hessian entry between two steps (cost or nonlinear rows).

    Only a cost term or row that reads two steps can make one, so the Hessian's pattern is taken of
    those alone (at T = 200 the whole Lagrangian's took 0.07 s, mostly its symbolic gradient)."""
    terms = list(opt.cost_terms.values())
    parts = cs.vertcat(*terms, opt.g[opt.nlin:]) if terms or opt.ng > opt.nlin else cs.SX(0, 1)
    reads = rows_by_column(cs.jacobian_sparsity(parts, opt.x), parts.numel())
    spans = [i for i, cols in enumerate(reads) if cols.size and step[cols].min() != step[cols].max()]
    if not spans:
        return
    lam = cs.SX.sym("lam", len(spans))
    lagrangian = cs.dot(lam, parts[spans])  # a multiplier on each: no entry cancels between two of them
    H = cs.jacobian_sparsity(cs.gradient(lagrangian, opt.x), opt.x)
    colind, row = H.get_ccs()
    cols = np.repeat(np.arange(H.size2()), np.diff(colind))
    rows = np.asarray(row, dtype=np.intp)
    across = np.flatnonzero(step[rows] != step[cols])
    if across.size:
        i, j = int(rows[across[0]]), int(cols[across[0]])
        raise NotStaged(f"the cost or a nonlinear row couples steps {step[j]} and {step[i]} "
                        f"({opt.x_entry_name(j)} with {opt.x_entry_name(i)})")
