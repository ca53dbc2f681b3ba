"""A trajectory problem as one function per kind of time step, mapped over the steps.

A script that calls the kinematics step by step builds one flat expression for
the whole horizon: its derivatives are the whole horizon's, and compiled they
are megabytes of C (minutes of gcc at T = 200). Most steps are the same
function of their own variables and parameters (the tracking cost and the
obstacle row at step k of ``q_k`` and ``pg[:, k]``). :func:`staged_nlp` finds
those kinds: each step's cost terms and nonlinear rows (those that touch that
step alone, see :mod:`optas.stages`) become a function of the step's variables
and of the parameter entries it reads, and steps whose functions are the same
(CasADi's serialisation of the function on fresh symbols, an exact test) are
one ``Function.map`` over them. What touches several steps (linear dynamics,
a cost over all velocities) stays one expression. The result is an MX NLP
whose derivatives CasADi builds per kind of step: a few small functions and
their maps, which compile in seconds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Dict, Iterable, List, NamedTuple, Optional, Tuple

import casadi as cs
import numpy as np

from .stages import StageLayout, rows_by_column

if TYPE_CHECKING:
    from .optimization import Optimization


class StagedNLP(NamedTuple):
    """An MX NLP equal to the problem's, built from mapped per-step functions.

    Attributes:
        nlp: ``{"x", "p", "f", "g"}`` for ``casadi.nlpsol``; ``x`` in the problem's order, or in
            step order (and ``g`` reordered and scaled) when built with ``in_step_order``.
        kinds: number of distinct step functions (one map each).
        steps: number of steps they cover.
    """

    nlp: dict
    kinds: int
    steps: int


def staged_nlp(opt: "Optimization", layout: StageLayout, in_step_order: bool = False) -> StagedNLP:
    """The problem's NLP as mapped step functions (see the module docstring).

    Args:
        opt: the built problem.
        layout: its :meth:`~optas.optimization.Optimization.stage_layout`.
        in_step_order: ``x`` and ``g`` as :func:`optas.solvers.staged.reordered_nlp` has them (for
            fatrop), else in the problem's order.
    """
    step_vars = _step_variables(layout)
    step_of = np.empty(opt.nx, dtype=np.intp)
    for k, v in enumerate(step_vars):
        step_of[v] = k
    terms = list(opt.cost_terms.values())
    step_terms, rest_terms = _by_step(cs.vertcat(*terms) if terms else cs.SX(0, 1), opt.x, step_of, len(step_vars),
                                      range(len(terms)))
    step_rows, rest_rows = _by_step(opt.g, opt.x, step_of, len(step_vars), range(opt.nlin, opt.ng))
    p_index = {opt.p[i].element_hash(): i for i in range(opt.np)}
    kinds: Dict[Tuple, List[Tuple[np.ndarray, np.ndarray, List[int], cs.Function]]] = {}
    for k, v in enumerate(step_vars):
        if not step_terms[k] and not step_rows[k]:
            continue
        e = cs.vertcat(cs.sum1(cs.vertcat(*[terms[j] for j in step_terms[k]])) if step_terms[k] else cs.SX(0),
                       *[opt.g[r] for r in step_rows[k]])
        reads = np.array(sorted({p_index[s.element_hash()] for s in cs.symvar(e) if s.element_hash() in p_index}),
                         dtype=np.intp)
        fresh_v, fresh_p = cs.SX.sym("v", len(v)), cs.SX.sym("q", len(reads))
        # every x it reads is the step's own: the steps were assigned by CasADi's dependency sparsity,
        # which counts even floor() and comparisons
        fn = cs.Function("optas_step", [fresh_v, fresh_p], [cs.substitute(
            e, cs.vertcat(opt.x[v.tolist()], opt.p[reads.tolist()]), cs.vertcat(fresh_v, fresh_p))])
        key = (len(v), len(reads), e.numel(), fn.serialize())
        kinds.setdefault(key, []).append((v, reads, step_rows[k], fn))
    if in_step_order:
        x = cs.MX.sym("x", opt.nx)
        X = x[np.argsort(layout.x_order).tolist()]  # the problem's order, as an expression
    else:
        x = X = cs.MX.sym("x", opt.nx)
    p = cs.MX.sym("p", opt.np)
    costs, rows, placed = [], [], []
    for (n_v, n_p, n_e, _), members in kinds.items():
        K = len(members)
        V = np.column_stack([m[0] for m in members])
        R = np.column_stack([m[1] for m in members]) if n_p else np.zeros((0, K), dtype=np.intp)
        out = members[0][3].map(K)(cs.reshape(X[V.ravel(order="F").tolist()], n_v, K),
                                   cs.reshape(p[R.ravel(order="F").tolist()], n_p, K) if n_p else cs.MX(0, K))
        costs.append(cs.sum2(out[0, :]))
        if n_e > 1:
            rows.append(cs.vec(out[1:, :]))
            placed += [r for m in members for r in m[2]]
    quadratic = [j for j in rest_terms if cs.is_quadratic(terms[j], opt.x)]
    other = [j for j in rest_terms if j not in set(quadratic)]
    rest = cs.Function("optas_rest", [opt.x, opt.p],
                       [cs.sum1(cs.vertcat(*[terms[j] for j in other])) if other else cs.SX(0),
                        opt.g[rest_rows] if rest_rows else cs.SX(0, 1)])
    f_rest, g_rest = rest(X, p)
    if quadratic:  # ½xᵀHx + qᵀx + c: its derivatives are H and Hx + q (a call would be differentiated in blocks)
        H, q, c = _quadratic_form(cs.sum1(cs.vertcat(*[terms[j] for j in quadratic])), opt.x, opt.p, p)
        f_rest = f_rest + 0.5 * cs.bilin(H, X, X) + cs.dot(q, X) + c
    # the linear rows as A(p) x + b(p): their derivatives are A, where an SX call of every row would be
    # differentiated in blocks of directions (megabytes of C for the dynamics of 200 steps)
    A, b = cs.Function("optas_linear_rows", [opt.p], list(opt.linear_constraint_terms()))(p)
    g_linear = cs.mtimes(A, X) + b
    f = cs.sum1(cs.vertcat(f_rest, *costs))
    order = np.argsort(np.array(list(range(opt.nlin)) + rest_rows + placed, dtype=np.intp))
    g = cs.vertcat(g_linear, g_rest, *rows)[order.tolist()] if opt.ng else cs.MX(0, 1)
    if in_step_order and opt.ng:
        g = g[layout.g_order.tolist()] * cs.DM(layout.g_scale)
    covered = sum(len(m) for m in kinds.values())
    return StagedNLP({"x": x, "p": p, "f": f, "g": g}, len(kinds), covered)


#: names how :func:`staged_nlp` maps the steps, in the key of a compiled library (a change of the
#: method makes new libraries, never reuses one made the old way)
STAGING = "mapped step functions v1"

#: steps from which compiled code is made of mapped step functions; below, the flat problem is
#: compiled as before (the arm MPC of the benchmarks, T = 20, whose measured speed is that code's)
MIN_STEPS = 50


def worth_staging(opt: "Optimization", layout: Optional[StageLayout]) -> bool:
    """True when mapped step functions pay for compiling: a layout of at least :data:`MIN_STEPS` steps."""
    return layout is not None and len(layout.nx) >= MIN_STEPS


def _quadratic_form(e: cs.SX, x: cs.SX, p: cs.SX, p_mx: cs.MX) -> Tuple[cs.MX, cs.MX, cs.MX]:
    """``(H, q, c)`` of a quadratic ``e = ½xᵀHx + qᵀx + c`` as MX of the parameters ``p_mx``."""
    H, grad = cs.hessian(e, x)
    zero = cs.DM.zeros(x.numel())
    parts = cs.Function("optas_quadratic_form", [p], [H, cs.densify(cs.substitute(grad, x, zero)),
                                                      cs.substitute(e, x, zero)])
    H_mx, q_mx, c_mx = parts(p_mx)
    return H_mx, q_mx, c_mx


def _step_variables(layout: StageLayout) -> List[np.ndarray]:
    """The stacked-x indices of each step's variables (states, then controls)."""
    out, i = [], 0
    for n_x, n_u in zip(layout.nx, layout.nu):
        out.append(layout.x_order[i: i + n_x + n_u])
        i += n_x + n_u
    return out


def _by_step(e: cs.SX, x: cs.SX, step_of: np.ndarray, steps: int,
             entries: Iterable[int]) -> Tuple[List[List[int]], List[int]]:
    """Entries of ``e`` (indices in ``entries``) that touch one step, by step; the others."""
    entries = list(entries)
    by: List[List[int]] = [[] for _ in range(steps)]
    rest: List[int] = []
    if not entries:
        return by, rest
    columns = rows_by_column(cs.jacobian_sparsity(e, x), e.numel())
    for j in entries:
        touched = np.unique(step_of[columns[j]])
        (by[int(touched[0])] if touched.size == 1 else rest).append(j)
    return by, rest
