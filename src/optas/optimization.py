"""The optimisation problem a builder produces, and its seven problem types.

A problem only *describes*: stacked decision variables ``x`` (nx×1) and
parameters ``p`` (np×1), the cost ``f(x, p)``, simple variable bounds
``lbx(p) ≤ x ≤ ubx(p)`` and general constraint rows ``lbg(p) ≤ g(x, p) ≤ ubg(p)``
(linear rows first). An equality is one row with ``lbg = ubg``. Solvers read
what they need through the lazily built, cached CasADi functions below.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional

import casadi as cs
import numpy as np

from .sx_container import SXContainer


@dataclass
class Constraint:
    """One labelled constraint block: ``lb(p) ≤ g(x, p) ≤ ub(p)`` (column vectors)."""

    label: str
    g: cs.SX
    lb: cs.SX
    ub: cs.SX
    is_equality: bool
    is_linear: bool
    bound_indexes: Optional[List[int]] = None  # x indexes when every row is one bare variable

    @property
    def size(self) -> int:
        return self.g.numel()


@dataclass
class Violation:
    """A constraint row outside its bounds by ``amount`` (> tolerance)."""

    label: str
    index: int
    value: float
    lower: float
    upper: float
    amount: float
    is_equality: bool

    def __str__(self) -> str:
        if self.is_equality:
            return f"{self.label}[{self.index}]: {self.value:.6g} should equal {self.lower:.6g} (off by {self.amount:.3g})"
        return (f"{self.label}[{self.index}]: {self.value:.6g} not in [{self.lower:.6g}, {self.upper:.6g}]"
                f" (violated by {self.amount:.3g})")


class Optimization:
    """A built problem. See the module docstring for the standard form."""

    def __init__(self, decision_variables: SXContainer, parameters: SXContainer, cost_terms: SXContainer,
                 constraints: List[Constraint], models: list, is_quadratic: bool):
        self.decision_variables = decision_variables
        self.parameters = parameters
        self.cost_terms = cost_terms
        self.constraints = constraints
        self.models = models
        self._is_quadratic = is_quadratic
        self.x = decision_variables.vec()
        self.p = parameters.vec()
        self.nx = self.x.numel()
        self.np = self.p.numel()
        cost = cs.SX(0) if not cost_terms else cs.sum1(cs.vertcat(*cost_terms.values()))
        self.cost = cost
        self.f = cs.Function("f", [self.x, self.p], [cost], ["x", "p"], ["f"])

        # Containers in the published layout: equalities "== 0", inequalities "≥ 0".
        self.lin_eq_constraints = SXContainer()
        self.lin_ineq_constraints = SXContainer()
        self.eq_constraints = SXContainer()
        self.ineq_constraints = SXContainer()
        for c in constraints:
            if c.is_equality:
                target = self.lin_eq_constraints if c.is_linear else self.eq_constraints
                target[c.label] = c.g - c.lb
            else:
                target = self.lin_ineq_constraints if c.is_linear else self.ineq_constraints
                target[c.label] = _geq_form(c)

        self._split_rows()
        self._cache: Dict[str, object] = {}

    # --------------------------------------------------------------- standard form

    def _split_rows(self) -> None:
        """Separate bare-variable rows (→ x bounds) from general rows (linear first)."""
        lbx = [cs.SX(-np.inf)] * self.nx
        ubx = [cs.SX(np.inf)] * self.nx
        self.bounded = np.zeros(self.nx, dtype=bool)
        lin, nonlin = [], []
        for c in self.constraints:
            if c.bound_indexes is not None:
                for row, i in enumerate(c.bound_indexes):
                    lbx[i] = _tighter(lbx[i], c.lb[row], cs.fmax)
                    ubx[i] = _tighter(ubx[i], c.ub[row], cs.fmin)
                    self.bounded[i] = True
            elif c.is_linear:
                lin.append(c)
            else:
                nonlin.append(c)
        self.lbx = cs.vertcat(*lbx) if self.nx else cs.SX(0, 1)
        self.ubx = cs.vertcat(*ubx) if self.nx else cs.SX(0, 1)
        self.linear_rows = lin
        self.nonlinear_rows = nonlin
        rows = lin + nonlin
        self.g = cs.vertcat(*(c.g for c in rows)) if rows else cs.SX(0, 1)
        self.lbg = cs.vertcat(*(c.lb for c in rows)) if rows else cs.SX(0, 1)
        self.ubg = cs.vertcat(*(c.ub for c in rows)) if rows else cs.SX(0, 1)
        self.ng = self.g.numel()
        self.nlin = sum(c.size for c in lin)
        self.is_equality_row = np.concatenate(
            [np.full(c.size, c.is_equality) for c in rows]) if rows else np.zeros(0, dtype=bool)

    @property
    def has_constraints(self) -> bool:
        """True when there is any constraint (general rows or variable bounds)."""
        return bool(self.constraints)

    @property
    def has_discrete_variables(self) -> bool:
        """True when any decision variable is integer."""
        return self.decision_variables.has_discrete_variables()

    def discrete(self) -> List[bool]:
        """One bool per entry of ``x``, True where it is integer."""
        return self.decision_variables.discrete()

    def is_cost_quadratic(self) -> bool:
        """True when the cost is (at most) quadratic in ``x``."""
        return self._is_quadratic

    def is_constraints_linear(self) -> bool:
        """True when every constraint is linear in ``x``."""
        return not self.nonlinear_rows

    # ------------------------------------------------------------ cached functions

    def _cached(self, key: str, make):
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def bounds_function(self) -> cs.Function:
        """``p → (lbx, ubx, lbg, ubg)``, numeric bounds of the standard form."""
        return self._cached("bounds", lambda: cs.Function(
            "bounds", [self.p], [self.lbx, self.ubx, self.lbg, self.ubg], ["p"], ["lbx", "ubx", "lbg", "ubg"]))

    def g_function(self) -> cs.Function:
        """``(x, p) → g``, the general constraint rows."""
        return self._cached("g", lambda: cs.Function("g", [self.x, self.p], [self.g], ["x", "p"], ["g"]))

    def quadratic_cost_terms(self):
        """SX ``(P, q, c)`` with ``f = xᵀPx + qᵀx + c`` (P symmetric; a quadratic cost only)."""
        def make():
            H, grad = cs.hessian(self.cost, self.x)
            x0 = cs.DM.zeros(self.nx)
            q = cs.substitute(grad, self.x, x0)
            c = cs.substitute(self.cost, self.x, x0)
            return 0.5 * H, q, c
        return self._cached("quadratic_cost_terms", make)

    def linear_constraint_terms(self):
        """SX ``(A, b)`` with linear rows ``g_lin = A x + b`` (the first ``nlin`` rows of ``g``)."""
        def make():
            glin = self.g[: self.nlin]
            A = cs.jacobian(glin, self.x)
            b = cs.substitute(glin, self.x, cs.DM.zeros(self.nx))
            return A, b
        return self._cached("linear_constraint_terms", make)

    @property
    def P(self) -> cs.Function:
        """``p → P`` of the quadratic cost ``xᵀPx + qᵀx + c``."""
        return self._cached("P", lambda: cs.Function("P", [self.p], [self.quadratic_cost_terms()[0]], ["p"], ["P"]))

    @property
    def q(self) -> cs.Function:
        """``p → q`` of the quadratic cost ``xᵀPx + qᵀx + c``."""
        return self._cached("q", lambda: cs.Function("q", [self.p], [self.quadratic_cost_terms()[1]], ["p"], ["q"]))

    @property
    def A(self) -> cs.Function:
        """``p → A`` of the linear constraint rows ``A x + b``."""
        return self._cached("A", lambda: cs.Function("A", [self.p], [self.linear_constraint_terms()[0]], ["p"], ["A"]))

    @property
    def b(self) -> cs.Function:
        """``p → b`` of the linear constraint rows ``A x + b``."""
        return self._cached("b", lambda: cs.Function("b", [self.p], [self.linear_constraint_terms()[1]], ["p"], ["b"]))

    def qp_function(self, bounds_as_rows: bool = True) -> cs.Function:
        """``p → (H, h, A, lba, uba)``: the QP ``½xᵀHx + hᵀx`` s.t. ``lba ≤ A x ≤ uba``.

        With ``bounds_as_rows`` the rows of ``A`` are the linear constraint rows
        followed by one identity row per bounded variable (for backends without
        separate variable bounds, e.g. OSQP); otherwise only the linear rows,
        and the bounds come from :meth:`bounds_function`.
        """
        def make():
            P, q, _ = self.quadratic_cost_terms()
            A, b = self.linear_constraint_terms()
            lba = self.lbg[: self.nlin] - b
            uba = self.ubg[: self.nlin] - b
            idx = np.flatnonzero(self.bounded).tolist() if bounds_as_rows else []
            if idx:
                E = cs.DM(cs.Sparsity.triplet(len(idx), self.nx, list(range(len(idx))), idx), 1.0)
                A = cs.vertcat(A, E)
                lba = cs.vertcat(lba, self.lbx[idx])
                uba = cs.vertcat(uba, self.ubx[idx])
            return cs.Function("qp", [self.p], [2 * P, q, A, lba, uba], ["p"], ["H", "h", "A", "lba", "uba"])
        return self._cached(f"qp_rows={bounds_as_rows}", make)

    def qp_is_equality_row(self) -> np.ndarray:
        """Equality mask of the rows of :meth:`qp_function`'s ``A`` (bounds rows: lbx == ubx is decided at run time)."""
        return np.concatenate([self.is_equality_row[: self.nlin], np.zeros(int(self.bounded.sum()), dtype=bool)])

    # --------------------------------------------------------------- evaluation

    def violations_function(self) -> cs.Function:
        """``(x, p) → (g_all, lb_all, ub_all)`` over every constraint block in insertion order."""
        def make():
            if not self.constraints:
                z = cs.SX(0, 1)
                return cs.Function("violations", [self.x, self.p], [z, z, z])
            return cs.Function("violations", [self.x, self.p], [
                cs.vertcat(*(c.g for c in self.constraints)),
                cs.vertcat(*(c.lb for c in self.constraints)),
                cs.vertcat(*(c.ub for c in self.constraints))])
        return self._cached("violations", make)

    def cost_terms_function(self) -> cs.Function:
        """``(x, p) →`` every cost term, in insertion order."""
        return self._cached("cost_terms", lambda: cs.Function(
            "cost_terms", [self.x, self.p], list(self.cost_terms.values()) or [cs.SX(0)]))


def _geq_form(c: Constraint) -> cs.SX:
    parts = []
    for row in range(c.size):
        lb, ub = c.lb[row], c.ub[row]
        if not (lb.is_constant() and float(lb) == -np.inf):
            parts.append(c.g[row] - lb)
        if not (ub.is_constant() and float(ub) == np.inf):
            parts.append(ub - c.g[row])
    return cs.vertcat(*parts) if parts else cs.SX(0, 1)


def _tighter(current: cs.SX, new: cs.SX, op) -> cs.SX:
    if current.is_constant() and abs(float(current)) == np.inf:
        return new
    return op(current, new)


class QuadraticCostUnconstrained(Optimization):
    """Quadratic cost, no constraints."""


class QuadraticCostLinearConstraints(QuadraticCostUnconstrained):
    """Quadratic cost, linear constraints (a QP)."""


class QuadraticCostNonlinearConstraints(QuadraticCostLinearConstraints):
    """Quadratic cost, some nonlinear constraints."""


class NonlinearCostUnconstrained(Optimization):
    """Nonlinear cost, no constraints."""


class NonlinearCostLinearConstraints(NonlinearCostUnconstrained):
    """Nonlinear cost, linear constraints."""


class NonlinearCostNonlinearConstraints(NonlinearCostLinearConstraints):
    """Nonlinear cost, some nonlinear constraints."""


class MixedIntegerNonlinearCostNonlinearConstrained(NonlinearCostNonlinearConstraints):
    """Any problem with an integer decision variable."""


PROBLEM_TYPES = (
    QuadraticCostUnconstrained,
    QuadraticCostLinearConstraints,
    QuadraticCostNonlinearConstraints,
    NonlinearCostUnconstrained,
    NonlinearCostLinearConstraints,
    NonlinearCostNonlinearConstraints,
    MixedIntegerNonlinearCostNonlinearConstrained,
)


def problem_type(is_quadratic: bool, has_constraints: bool, all_linear: bool, has_discrete: bool) -> type:
    """The problem class for a cost/constraint structure."""
    if has_discrete:
        return MixedIntegerNonlinearCostNonlinearConstrained
    if is_quadratic:
        if not has_constraints:
            return QuadraticCostUnconstrained
        return QuadraticCostLinearConstraints if all_linear else QuadraticCostNonlinearConstraints
    if not has_constraints:
        return NonlinearCostUnconstrained
    return NonlinearCostLinearConstraints if all_linear else NonlinearCostNonlinearConstraints
