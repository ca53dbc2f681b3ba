"""The optimisation problem a builder produces, and its seven problem types.

A problem only *describes*. Its standard form is

* stacked decision variables ``x`` (nx×1) and parameters ``p`` (np×1), each
  label stacked column-major in insertion order (``decision_variables.vec()``);
* the cost ``f(x, p)``, the sum of the cost terms;
* simple variable bounds ``lbx(p) ≤ x ≤ ubx(p)``, gathered from every
  constraint block whose rows are each one bare decision variable (a variable
  bounded twice gets the tighter bound; ``lbx = ubx`` fixes it);
* general rows ``lbg(p) ≤ g(x, p) ≤ ubg(p)``, the ``nlin`` linear rows first,
  then the nonlinear ones. An equality is one row with ``lbg = ubg``
  (:attr:`Optimization.is_equality_row`), never two opposite inequalities;
* for QP backends: the cost as ``xᵀP(p)x + q(p)ᵀx + c(p)`` and the linear rows
  as ``A(p) x + b(p)`` (:attr:`P`, :attr:`q`, :attr:`A`, :attr:`b`,
  :meth:`qp_function`);
* for NLP backends: :meth:`nlp_derivatives` — the gradient of ``f``, the
  sparse Jacobian of ``g`` and the sparse Hessian of the Lagrangian.

Every CasADi ``Function`` is built on first request and cached, so a solver
asking twice (or several solvers sharing one problem) pays once. ``build()``
itself only stacks; differentiation happens when a solver needs it.

The published package's four constraint containers (``lin_eq_constraints``,
``eq_constraints`` as ``g = 0``; ``lin_ineq_constraints``,
``ineq_constraints`` as ``g ≥ 0``) are available too, computed on first access.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Dict, List, Optional, Sequence, Tuple, Type, TypeVar, cast

import casadi as cs
import numpy as np

from .bounds import BoundConflict, StandardBounds, entry_namer
from .layout import Layout
from .sx_container import SXContainer

if TYPE_CHECKING:  # imported where used: the stage analysis is needed by one plugin only
    from .stages import StageLayout

_T = TypeVar("_T")


@dataclass
class Constraint:
    """One labelled constraint block: ``lb(p) ≤ g(x, p) ≤ ub(p)`` (column vectors of one length).

    ``row_names``, when given, says in words what each row is (one string per row), for messages.
    ``curvature=False`` leaves the block's second derivatives out of the Hessian an NLP plugin is
    given (:meth:`Optimization.curvature_hessian`): for rows such as signed distances, whose
    curvature costs far more to evaluate than it helps a solver (a Gauss–Newton treatment of the
    rows; the answer and its check are unchanged).

    ``bound_indexes`` is set when every row of ``g`` is one bare decision
    variable: the indexes of those variables in the stacked ``x``. ``origin``
    names the builder method that made the block (empty for the ``add_*``
    methods), for messages; ``overrides_limits`` marks a block of fixed values
    (``initial_configuration``) that wins over the variables' limits.
    """

    label: str
    g: cs.SX
    lb: cs.SX
    ub: cs.SX
    is_equality: bool
    is_linear: bool
    bound_indexes: Optional[List[int]] = None
    origin: str = ""
    overrides_limits: bool = False
    row_names: Optional[List[str]] = None  # what each row means, for messages ("panda_hand to table at step 3")
    curvature: bool = True  # False: its second derivatives are left out of the Lagrangian's Hessian

    def source(self) -> str:
        """How messages name this block: ``"fix_configuration ('kuka_fix_configuration_0')"``."""
        return f"{self.origin} ({self.label!r})" if self.origin else f"constraint {self.label!r}"

    @property
    def size(self) -> int:
        """Number of rows."""
        return cast(int, self.g.numel())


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
            return (f"{self.label}[{self.index}]: {self.value:.6g} should equal {self.lower:.6g}"
                    f" (off by {self.amount:.3g})")
        return (f"{self.label}[{self.index}]: {self.value:.6g} not in [{self.lower:.6g}, {self.upper:.6g}]"
                f" (violated by {self.amount:.3g})")


@dataclass
class ConstraintCheck:
    """One constraint block checked at a point, as :meth:`Solver.violated_constraints` reports it.

    Attributes:
        label: the block's label.
        ctype: ``"lin_eq"``, ``"eq"``, ``"lin_ineq"`` or ``"ineq"``.
        diff: the block in the published package's form at the point (DM): ``g − b`` for an
            equality, the rows ``g − lb`` and ``ub − g`` of its finite sides (≥ 0 when held) for an
            inequality.
        pattern: ``diff ≥ 0`` (DM of 0/1), as the published package gives it.
        violations: the rows violated by more than the tolerance, with their amounts.
    """

    label: str
    ctype: str
    diff: cs.DM
    pattern: cs.DM
    violations: List[Violation]

    @property
    def violated(self) -> bool:
        """True when a row is violated by more than the tolerance."""
        return bool(self.violations)

    def __str__(self) -> str:
        state = "; ".join(map(str, self.violations)) if self.violations else "holds"
        return f"{self.label} [{self.ctype}]: {state}"


@dataclass(frozen=True)
class NLPDerivatives:
    """Derivative functions of the standard form, for NLP backends (each built once, cached).

    Attributes:
        grad_f: ``(x, p) → ∇ₓf`` (nx×1, dense).
        jac_g: ``(x, p) → ∂g/∂x`` (ng×nx, sparse; rows in the order of ``g``).
        hess_lag: ``(x, p, sigma, lam) → ∇²ₓ(σ f + lamᵀ g)`` (nx×nx, sparse,
            full symmetric — both triangles stored). Variable bounds do not enter.
    """

    grad_f: cs.Function
    jac_g: cs.Function
    hess_lag: cs.Function


class Optimization:
    """A built problem. See the module docstring for the standard form.

    Args:
        decision_variables: label → SX of the decision variables (with discreteness).
        parameters: label → SX of the parameters.
        cost_terms: label → scalar SX cost terms (summed).
        constraints: the constraint blocks, in insertion order.
        models: the robot and task models of the builder.
        is_quadratic: True when the cost is at most quadratic in ``x``.
        selected_rows: families of rows whose slots the solver fills at solve time
            (:mod:`optas.selected_rows`).
    """

    def __init__(self, decision_variables: SXContainer, parameters: SXContainer, cost_terms: SXContainer,
                 constraints: List[Constraint], models: list, is_quadratic: bool, selected_rows: Sequence = ()):
        self.decision_variables = decision_variables
        self.parameters = parameters
        self.cost_terms = cost_terms
        self.constraints = list(constraints)
        self.models = list(models)
        self._is_quadratic = bool(is_quadratic)
        self.x = decision_variables.vec()
        self.p = parameters.vec()
        self.nx = self.x.numel()
        self.np = self.p.numel()
        self.cost = cs.SX(0) if not cost_terms else cs.sum1(cs.vertcat(*cost_terms.values()))
        self.f = cs.Function("f", [self.x, self.p], [self.cost], ["x", "p"], ["f"])
        self._cache: Dict[str, object] = {}
        self.layout = Layout.of(decision_variables, parameters, self.models)
        self._split_rows()
        #: rows over slots the solver fills at solve time and checks in full (:mod:`optas.selected_rows`)
        self.selected_rows = list(selected_rows)
        for rows in self.selected_rows:
            rows.bind(self)

    # ------------------------------------------------------------------ pickling

    def __reduce__(self):
        """Pickle as the constructor's arguments, CasADi expressions in one shared context.

        Symbols are shared between expressions (``x`` appears in the cost and in every
        constraint), which CasADi keeps only inside ``casadi.global_pickle_context()``; the
        state is pickled inside one here, so ``pickle``, cloudpickle (Ray, Dask) and loky can
        send a problem to another process. Cached functions are not sent: they are rebuilt there
        on first use (a compiled one points at its library by path, which need not exist there).
        """
        import pickle

        state = (self.decision_variables, self.parameters, self.cost_terms, self.constraints, self.models,
                 self._is_quadratic, self.selected_rows)
        with cs.global_pickle_context():
            data = pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
        return _unpickle_problem, (type(self), data)

    # --------------------------------------------------------------- standard form

    def _split_rows(self) -> None:
        """Separate bare-variable blocks (→ x bounds) from general rows (linear first).

        The bounds follow :mod:`optas.bounds`: a fixed value wins over its
        limits, and how far apart they are is measured by :attr:`bounds_conflict`.
        Numeric bounds are merged with NumPy; only parameter-dependent entries
        become expressions, so this is linear in the number of rows.
        """
        lin = [c for c in self.constraints if c.bound_indexes is None and c.is_linear]
        nonlin = [c for c in self.constraints if c.bound_indexes is None and not c.is_linear]
        self.linear_rows = lin
        self.nonlinear_rows = nonlin
        rows = lin + nonlin
        self._rows = rows
        self._bounds = StandardBounds(self.constraints, rows, self.x, self.x_entry_name)
        self.bounded = self._bounds.bounded
        self.lbx, self.ubx = self._bounds.lbx, self._bounds.ubx
        self.lbg, self.ubg = self._bounds.lbg, self._bounds.ubg
        self.g = cs.vertcat(*(c.g for c in rows)) if rows else cs.SX(0, 1)
        self.ng = self.g.numel()
        self.nlin = sum(c.size for c in lin)
        self.is_equality_row = np.concatenate(
            [np.full(c.size, c.is_equality) for c in rows]) if rows else np.zeros(0, dtype=bool)

    # ------------------------------------------------------------ entries by name

    def x_entry_name(self, i: int) -> str:
        """Name of entry ``i`` of the stacked ``x``: ``"label[row,col]"``."""
        namer = cast(Optional[Callable[[int], str]], self._cache.get("x_namer"))
        if namer is None:
            namer = self._cache["x_namer"] = entry_namer(self.decision_variables)
        return namer(i)

    def g_row_name(self, k: int) -> str:
        """Name of row ``k`` of ``g``: ``"label[row]"`` of its constraint block."""
        for c in self._rows:
            if k < c.size:
                return f"{c.label}[{k}]" + (f" ({c.row_names[k]})" if c.row_names else "")
            k -= c.size
        raise IndexError(f"row {k} is out of range for g ({self.ng} rows)")

    # ------------------------------------------------------------ feasibility

    @property
    def measured_rows(self) -> np.ndarray:
        """Bool per row of ``g``: True where the row depends on nothing but the measured initial
        state (``initial_configuration``); such rows are not enforced (see :mod:`optas.bounds`)."""
        return self._bounds.measured_rows

    @property
    def fixed_rows(self) -> np.ndarray:
        """Indexes of the rows of ``g`` that no decision can change (:attr:`measured_rows`)."""
        return cast(np.ndarray, self._cached("fixed_rows", lambda: np.flatnonzero(self.measured_rows)))

    def fixed_rows_function(self) -> cs.Function:
        """``(x, p) →`` (each row of :attr:`fixed_rows` below its lower bound or above its upper,
        in the row's units: ``> 0`` where broken; the same divided by ``max(1, |value|)``), with the
        rows' own bounds (the problem's are infinite there)."""
        def make() -> cs.Function:
            idx = self.fixed_rows.tolist()
            g = self.g[idx]
            lb = cs.vertcat(*(c.lb for c in self._rows))[idx]
            ub = cs.vertcat(*(c.ub for c in self._rows))[idx]
            short = cs.fmax(lb - g, g - ub)
            return cs.Function("fixed_rows", [self.x, self.p], [short, short / cs.fmax(1.0, cs.fabs(g))],
                               ["x", "p"], ["short", "scaled"])
        return self._cached("fixed_rows_function", make)

    @property
    def bounds_conflict(self) -> cs.SX:
        """``p →`` the largest disagreement between fixed values, limits and row bounds, scaled by
        ``max(1, |value|)`` (SX scalar, 0 when none; see :mod:`optas.bounds`)."""
        return self._bounds.conflict

    def bounds_conflict_is_constant(self) -> bool:
        """True when :attr:`bounds_conflict` does not depend on the parameters."""
        return self._bounds.conflict_is_constant

    def bounds_conflict_function(self) -> cs.Function:
        """``p →`` :attr:`bounds_conflict`."""
        return self._cached("bounds_conflict", lambda: cs.Function(
            "bounds_conflict", [self.p], [self._bounds.conflict], ["p"], ["conflict"]))

    def describe_bounds_conflicts(self, p, tol: float) -> List[BoundConflict]:
        """The bound conflicts larger than ``tol`` at parameter values ``p`` (stacked vector), each
        naming its entry, the values and the constraints they come from."""
        return self._bounds.describe(self.p, np.asarray(p, dtype=float).ravel(), tol)

    def violation_function(self) -> cs.Function:
        """``(x, p) →`` the largest violation of a bound or row, each divided by ``max(1, |value|)``
        (absolute for small rows, relative for large ones); ``inf`` when ``x`` or ``g`` holds NaN or inf."""
        def make():
            x, p = self.x, self.p
            r = cs.vertcat(x, self.g)
            v = violation_measure(r, cs.vertcat(self.lbx, self.lbg), cs.vertcat(self.ubx, self.ubg))
            return cs.Function("violation", [x, p], [v], ["x", "p"], ["violation"])
        return self._cached("violation", make)

    def parameter_used(self) -> np.ndarray:
        """One bool per entry of ``p``: True where the cost, a constraint or a bound depends on it."""
        def make() -> np.ndarray:
            if not self.np:
                return np.zeros(0, dtype=bool)
            exprs = cs.vertcat(self.cost, self.g, self.lbg, self.ubg, self.lbx, self.ubx)
            return np.asarray(cs.which_depends(exprs, self.p, 1, False), dtype=bool)
        return self._cached("parameter_used", make)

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

    # ------------------------------------------- the published constraint layout

    def _published_layout(self) -> Tuple[SXContainer, SXContainer, SXContainer, SXContainer]:
        def make() -> Tuple[SXContainer, SXContainer, SXContainer, SXContainer]:
            lin_eq, lin_ineq, eq, ineq = SXContainer(), SXContainer(), SXContainer(), SXContainer()
            for c in self.constraints:
                if c.is_equality:
                    (lin_eq if c.is_linear else eq)[c.label] = c.g - c.lb
                else:
                    (lin_ineq if c.is_linear else ineq)[c.label] = _geq_form(c)
            return lin_eq, lin_ineq, eq, ineq
        return self._cached("published_layout", make)

    @property
    def lin_eq_constraints(self) -> SXContainer:
        """Linear equality blocks as ``g(x, p) − b(p) = 0``, by label."""
        return self._published_layout()[0]

    @property
    def lin_ineq_constraints(self) -> SXContainer:
        """Linear inequality blocks as rows ``≥ 0`` (``g − lb`` and ``ub − g`` for the finite sides), by label."""
        return self._published_layout()[1]

    @property
    def eq_constraints(self) -> SXContainer:
        """Nonlinear equality blocks as ``g(x, p) − b(p) = 0``, by label."""
        return self._published_layout()[2]

    @property
    def ineq_constraints(self) -> SXContainer:
        """Nonlinear inequality blocks as rows ``≥ 0``, by label."""
        return self._published_layout()[3]

    # ------------------------------------------------------------ cached functions

    def _cached(self, key: str, make: Callable[[], _T]) -> _T:
        if key not in self._cache:
            self._cache[key] = make()
        return cast(_T, self._cache[key])

    def bounds_function(self) -> cs.Function:
        """``p → (lbx, ubx, lbg, ubg)``, numeric bounds of the standard form."""
        return self._cached("bounds", lambda: cs.Function(
            "bounds", [self.p], [self.lbx, self.ubx, self.lbg, self.ubg], ["p"], ["lbx", "ubx", "lbg", "ubg"]))

    def g_function(self) -> cs.Function:
        """``(x, p) → g``, the general constraint rows."""
        return self._cached("g", lambda: cs.Function("g", [self.x, self.p], [self.g], ["x", "p"], ["g"]))

    def grad_f_function(self) -> cs.Function:
        """``(x, p) → ∇ₓf`` (nx×1)."""
        return self._cached("grad_f", lambda: cs.Function(
            "grad_f", [self.x, self.p], [cs.densify(cs.gradient(self.cost, self.x))], ["x", "p"], ["grad_f"]))

    def jac_g_function(self) -> cs.Function:
        """``(x, p) → ∂g/∂x`` (ng×nx, sparse)."""
        return self._cached("jac_g", lambda: cs.Function(
            "jac_g", [self.x, self.p], [cs.jacobian(self.g, self.x)], ["x", "p"], ["jac_g"]))

    def hess_lag_function(self) -> cs.Function:
        """``(x, p, sigma, lam) → ∇²ₓ(σ f + lamᵀg)`` (nx×nx, sparse, full symmetric)."""
        def make():
            sigma = cs.SX.sym("sigma")
            lam = cs.SX.sym("lam", self.ng)
            lag = sigma * self.cost + (cs.dot(lam, self.g) if self.ng else 0)
            H, _ = cs.hessian(lag, self.x)
            return cs.Function("hess_lag", [self.x, self.p, sigma, lam], [H],
                               ["x", "p", "sigma", "lam"], ["hess_lag"])
        return self._cached("hess_lag", make)

    @property
    def curvature_free_rows(self) -> np.ndarray:
        """Bool per row of ``g``: True where the block was added with ``curvature=False``."""
        return self._cached("curvature_free_rows", lambda: np.concatenate(
            [np.full(c.size, not c.curvature) for c in self._rows]) if self._rows else np.zeros(0, dtype=bool))

    def curvature_hessian(self, x: cs.SX, g: cs.SX, cost: cs.SX, like: cs.Function) -> Optional[cs.Function]:
        """The Lagrangian Hessian a plugin would build, without the rows of :attr:`curvature_free_rows`.

        Args:
            x: the NLP's variables as the plugin sees them (SX).
            g: its rows (SX).
            cost: its cost (SX).
            like: the plugin's own Hessian function (``nlp_hess_l``): inputs ``(x, p, lam_f,
                lam_g)``, output of its sparsity (one triangle or both), whose names and sparsity
                the result takes.

        Returns:
            the function, or ``None`` when every row keeps its curvature.
        """
        free = self.curvature_free_rows
        if not free.any():
            return None
        lam_f = cs.SX.sym("lam_f")
        lam_g = cs.SX.sym("lam_g", g.numel())
        kept = np.flatnonzero(~free).tolist()
        lag = lam_f * cost + (cs.dot(lam_g[kept], g[kept]) if kept else 0)
        H = cs.hessian(lag, x)[0]
        target = like.sparsity_out(0)
        if target.is_triu():
            H = cs.triu(H)
        elif target.is_tril():
            H = cs.tril(H)
        H = cs.project(H, target)
        return cs.Function(like.name(), [x, self.p, lam_f, lam_g], [H], like.name_in(), like.name_out())

    def stage_layout(self) -> "StageLayout":
        """Variables and rows in time-step order, for an optimal-control solver (:mod:`optas.stages`).

        Raises :class:`optas.stages.NotStaged` with the reason when the problem has no such layout.
        """
        from .stages import NotStaged, stage_layout

        def make() -> object:
            try:
                return stage_layout(self)
            except NotStaged as e:
                return e
        found = self._cached("stage_layout", make)
        if isinstance(found, NotStaged):
            raise found
        return cast("StageLayout", found)

    def nlp_derivatives(self) -> NLPDerivatives:
        """The gradient of ``f``, the sparse Jacobian of ``g`` and the sparse Hessian of the Lagrangian."""
        return NLPDerivatives(self.grad_f_function(), self.jac_g_function(), self.hess_lag_function())

    def quadratic_cost_terms(self) -> Tuple[cs.SX, cs.SX, cs.SX]:
        """SX ``(P, q, c)`` with ``f = xᵀPx + qᵀx + c`` (P symmetric, sparse; exact for a quadratic cost only)."""
        def make() -> Tuple[cs.SX, cs.SX, cs.SX]:
            H, grad = cs.hessian(self.cost, self.x)
            x0 = cs.DM.zeros(self.nx)
            q = cs.densify(cs.substitute(grad, self.x, x0))
            c = cs.substitute(self.cost, self.x, x0)
            return 0.5 * H, q, c
        return self._cached("quadratic_cost_terms", make)

    def linear_constraint_terms(self) -> Tuple[cs.SX, cs.SX]:
        """SX ``(A, b)`` with linear rows ``g_lin = A x + b`` (the first ``nlin`` rows of ``g``; A sparse)."""
        def make() -> Tuple[cs.SX, cs.SX]:
            glin = self.g[: self.nlin] if self.nlin else cs.SX(0, 1)
            A = cs.jacobian(glin, self.x)
            b = cs.densify(cs.substitute(glin, self.x, cs.DM.zeros(self.nx)))
            return A, b
        return self._cached("linear_constraint_terms", make)

    @property
    def P(self) -> cs.Function:
        """``p → P`` of the quadratic cost ``xᵀPx + qᵀx + c`` (sparse, symmetric)."""
        return self._cached("P", lambda: cs.Function("P", [self.p], [self.quadratic_cost_terms()[0]], ["p"], ["P"]))

    @property
    def q(self) -> cs.Function:
        """``p → q`` of the quadratic cost ``xᵀPx + qᵀx + c``."""
        return self._cached("q", lambda: cs.Function("q", [self.p], [self.quadratic_cost_terms()[1]], ["p"], ["q"]))

    @property
    def A(self) -> cs.Function:
        """``p → A`` of the linear constraint rows ``A x + b`` (sparse)."""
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

    def published_constraints_function(self) -> cs.Function:
        """``(x, p) →`` every block in the published package's form (see :attr:`lin_eq_constraints`),
        in the order lin_eq, eq, lin_ineq, ineq."""
        def make():
            outs = [e for container in self._published_layout() for e in container.values()]
            return cs.Function("published_constraints", [self.x, self.p], outs or [cs.SX(0, 1)])
        return self._cached("published_constraints", make)

    def cost_terms_function(self) -> cs.Function:
        """``(x, p) →`` every cost term, in insertion order."""
        return self._cached("cost_terms", lambda: cs.Function(
            "cost_terms", [self.x, self.p], list(self.cost_terms.values()) or [cs.SX(0)]))


# ------------------------------------------------------------------ helpers

def _infinite_rows(v: cs.SX, sign: float) -> np.ndarray:
    """Mask of the rows of ``v`` that are the constant ``sign·∞`` (no bound on that side)."""
    if v.is_constant():
        return cast(np.ndarray, np.asarray(cs.evalf(v)).ravel() == sign * np.inf)
    # Parameter-dependent bounds: only their constant entries can be infinite.
    return np.array([e.is_constant() and float(e) == sign * np.inf for e in cs.vertsplit(cs.densify(v))],
                    dtype=bool)


def _geq_form(c: Constraint) -> cs.SX:
    """Rows ``g − lb ≥ 0`` (finite lower bounds) then ``ub − g ≥ 0`` (finite upper bounds)."""
    lo_rows = np.flatnonzero(~_infinite_rows(c.lb, -1.0)).tolist()
    up_rows = np.flatnonzero(~_infinite_rows(c.ub, +1.0)).tolist()
    parts = []
    if lo_rows:
        parts.append(c.g[lo_rows] - c.lb[lo_rows])
    if up_rows:
        parts.append(c.ub[up_rows] - c.g[up_rows])
    return cs.vertcat(*parts) if parts else cs.SX(0, 1)


def _unpickle_problem(cls: Type["Optimization"], data: bytes) -> "Optimization":
    import pickle

    with cs.global_unpickle_context():
        state = pickle.loads(data)
    return cls(*state)


def violation_measure(r: cs.SX, lo: cs.SX, up: cs.SX) -> cs.SX:
    """``max_i max(lo_i − r_i, r_i − up_i, 0) / max(1, |r_i|)``; ``inf`` when any ``r_i`` is NaN or inf.

    C's ``fmax`` drops a NaN operand, so a NaN row would pass unnoticed (and an
    infinite one, whose scaled violation is inf/inf): :func:`finite_or_inf`.
    """
    if r.numel() == 0:
        return cs.SX(0)
    v = cs.mmax(cs.vertcat(cs.SX(0), cs.fmax(lo - r, r - up) / cs.fmax(1.0, cs.fabs(r))))
    return finite_or_inf(v, r)


def finite_or_inf(value: cs.SX, of: cs.SX) -> cs.SX:
    """``value`` where every entry of ``of`` is finite, else ``inf``.

    The sum of the magnitudes carries any NaN or inf (a comparison with ``inf`` is false for
    both). Not ``s − s == 0`` nor ``s == s``: CasADi simplifies those to constants.
    """
    return cs.if_else(cs.sum1(cs.fabs(cs.vec(of))) < np.inf, value, np.inf)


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


def problem_type(is_quadratic: bool, has_constraints: bool, all_linear: bool,
                 has_discrete: bool) -> Type["Optimization"]:
    """The problem class for a cost/constraint structure (any integer variable → mixed integer)."""
    if has_discrete:
        return MixedIntegerNonlinearCostNonlinearConstrained
    if is_quadratic:
        if not has_constraints:
            return QuadraticCostUnconstrained
        return QuadraticCostLinearConstraints if all_linear else QuadraticCostNonlinearConstraints
    if not has_constraints:
        return NonlinearCostUnconstrained
    return NonlinearCostLinearConstraints if all_linear else NonlinearCostNonlinearConstraints
