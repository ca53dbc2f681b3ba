"""Elastic equalities: an SQP whose every step is a feasible QP, for nonlinear equality rows far
from holding at the seed.

An SQP linearises each row at the current point; a nonlinear equality far from holding there (an IK
target 1.7 m from the seed's end effector) may have no step within the variables' bounds that holds
its linearisation, the QP is infeasible, and the SQP stops at its first iterate ("search direction
becomes too small"). Elastic mode solves instead

    min f(x) + ρ·Σ(s⁺ + s⁻)   s.t.  h(x) − s⁺ + s⁻ = b,  s⁺, s⁻ ≥ 0,  the other rows as they are,

whose QPs always have a step (the slacks absorb what the linearisation cannot reach). The penalty is
exact: where ρ exceeds the multipliers of the equalities the solution has zero slacks, so it solves
the original problem; the solver checks that against the original rows, as it checks every answer
(a point whose slacks stayed positive is not solved, and says which row it breaks).

On the LWR collision IK of the benchmarks (seeded at home, targets up to 1.7 m away) SQP over DAQP
solved 25 of 50 targets without it and 46 with it, in 9–12 iterations.
"""

from __future__ import annotations

from typing import List

import casadi as cs
import numpy as np

from ..optimization import Constraint, Optimization, problem_type

#: the penalty weight ρ of ``setup(..., elastic=True)``
DEFAULT_PENALTY = 10.0
#: labels of the slack variables (never among a built problem's: labels of the builder's own carry a
#: model name or a user's word, and cannot start with an underscore here)
PLUS, MINUS = "_elastic/plus", "_elastic/minus"


def elastic_rows(opt: Optimization) -> List[Constraint]:
    """The blocks elastic mode relaxes: the nonlinear equalities that are not bounds."""
    return [c for c in opt.constraints if c.is_equality and not c.is_linear and c.bound_indexes is None]


def elastic_problem(opt: Optimization, penalty: float = DEFAULT_PENALTY) -> Optimization:
    """``opt`` with its nonlinear equality rows made elastic (module docstring), its variables first.

    The new problem's ``x`` is ``opt``'s followed by ``s⁺`` and ``s⁻`` (one of each per relaxed row);
    its parameters are ``opt``'s, in the same order. Rows over slots filled at solve time
    (``selected_rows``) are left to the caller, who fills them for ``opt``.
    """
    if not penalty > 0:
        raise ValueError(f"elastic: the penalty must be positive, got {penalty!r}")
    relaxed = elastic_rows(opt)
    n = sum(c.size for c in relaxed)
    if n == 0:
        raise ValueError("elastic: the problem has no nonlinear equality rows to relax")
    variables = opt.decision_variables.copy()
    sp, sm = cs.SX.sym("s_plus", n), cs.SX.sym("s_minus", n)
    variables[PLUS], variables[MINUS] = sp, sm
    costs = opt.cost_terms.copy()
    costs["_elastic/penalty"] = penalty * cs.sum1(sp + sm)
    constraints, k = [], 0
    for c in opt.constraints:
        if any(c is r for r in relaxed):
            rows = slice(k, k + c.size)
            constraints.append(Constraint(c.label, c.g - sp[rows] + sm[rows], c.lb, c.ub, True, False,
                                          origin=c.origin, row_names=c.row_names, curvature=c.curvature))
            k += c.size
        else:
            constraints.append(c)
    nx = opt.nx
    for label, s, start in ((PLUS, sp, nx), (MINUS, sm, nx + n)):
        constraints.append(Constraint(f"{label} ≥ 0", s, cs.SX.zeros(n), cs.SX(np.full((n, 1), np.inf)), False, True,
                                      bound_indexes=list(range(start, start + n)), origin="elastic"))
    cls = problem_type(is_quadratic=opt.is_cost_quadratic(), has_constraints=True,
                       all_linear=all(c.is_linear for c in constraints),
                       has_discrete=variables.has_discrete_variables())
    return cls(variables, opt.parameters.copy(), costs, constraints, list(opt.models), opt.is_cost_quadratic())


def slack_count(opt: Optimization) -> int:
    """How many slack pairs :func:`elastic_problem` adds to ``opt``."""
    return sum(c.size for c in elastic_rows(opt))


__all__ = ["elastic_problem", "elastic_rows", "slack_count", "DEFAULT_PENALTY"]
