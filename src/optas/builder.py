"""OptimizationBuilder: state a task as variables, parameters, costs and constraints.

For every model and each of its time-derivative orders ``d`` the builder makes
a decision variable ``"{name}/{'d'*d}{symbol}/x"`` of shape
``num_opt × (T − d)`` (``× T`` with ``derivs_align``) and, for robots, a
parameter ``"…/p"`` for the parameter joints. :meth:`OptimizationBuilder.build`
turns it all into an :class:`~optas.optimization.Optimization` of the right
problem type.

Each constraint is classified (linear or not in the decision variables; every
row a bare variable or not) when it is added, looking only at the symbols it
contains (``cs.symvar``), never at the whole stacked ``x``; so building a
problem costs time linear in its size.

Labels: decision variables and parameters share one namespace (they are the
keys of the solvers' seed, parameter and result dicts); cost terms and
constraints each have their own, as in the published package. A label used
twice in one namespace is a ``KeyError`` naming it.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import casadi as cs
import numpy as np

from .exceptions import ShapeError, unknown_name
from .models import Model, RobotModel
from .optimization import Constraint, Optimization, problem_type
from .sx_container import SXContainer

_MIN_DT = 1e-6  # seconds; lower bound that keeps optimised time steps positive


def _as_list(models) -> list:
    if models is None:
        return []
    if isinstance(models, Model):
        return [models]
    return list(models)


class OptimizationBuilder:
    """Collects a problem for ``T`` time steps of the given robots and task models.

    Args:
        T: number of time steps (≥ 1).
        robots: a :class:`~optas.models.RobotModel` or a list of them.
        tasks: a :class:`~optas.models.TaskModel` or a list of them.
        derivs_align: give every derivative order ``T`` columns (default: order ``d`` has ``T − d``).
        optimize_time: make the ``T − 1`` time steps (seconds) positive decision
            variables ``"dt"`` (each ≥ 1e-6 s), see :meth:`get_dt`; they are what
            :meth:`integrate_model_states` uses when it is given no ``dt``.
    """

    def __init__(self, T: int, robots=[], tasks=[], derivs_align: bool = False,  # noqa: B006 (never mutated)
                 optimize_time: bool = False):
        if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 1:
            raise ValueError(f"T must be a positive integer number of time steps, got {T!r}")
        self.T = int(T)
        self.derivs_align = bool(derivs_align)
        self.optimize_time = bool(optimize_time)
        self._models: List[Model] = _as_list(robots) + _as_list(tasks)
        for m in self._models:
            if not isinstance(m, Model):
                raise TypeError(f"robots/tasks must be optas models, got {type(m).__name__}")
        names = [m.get_name() for m in self._models]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"model names must be unique; repeated: {duplicates} (give RobotModel(name=...))")
        self._decision_variables = SXContainer()
        self._parameters = SXContainer()
        self._cost_terms = SXContainer()
        self._cost_xs: Dict[str, List[cs.SX]] = {}
        self._cost_is_quadratic: Dict[str, bool] = {}  # filled lazily by is_cost_quadratic
        self._constraints: Dict[str, Constraint] = {}
        self._selected_rows: list = []  # rows over slots filled at solve time (optas.selected_rows)
        # element hash of each of this builder's symbols -> ("x" | "p", index in the stacked vector)
        self._symbols: Dict[int, Tuple[str, int]] = {}
        self._nx = 0
        self._np = 0
        # (builder method, whether its fixed values win over limits) of the constraints being added
        self._origin: Tuple[str, bool] = ("", False)
        for model in self._models:
            self._add_model(model)
        self._dt: Optional[cs.SX] = None
        if self.optimize_time:
            if self.T < 2:
                raise ValueError("optimize_time needs T ≥ 2 (there are T − 1 time steps)")
            self._dt = self.add_decision_variables("dt", self.T - 1)
            with self._made_by("optimize_time"):
                self.add_bound_inequality_constraint("dt_positive", _MIN_DT, self._dt, np.inf)

    # ------------------------------------------------------------------ variables

    def _register(self, kind: str, sym: cs.SX) -> None:
        offset = self._nx if kind == "x" else self._np
        for i, e in enumerate(cs.vertsplit(cs.vec(sym))):
            self._symbols[e.element_hash()] = (kind, offset + i)
        if kind == "x":
            self._nx += sym.numel()
        else:
            self._np += sym.numel()

    def _check_label(self, label: str, namespace: str) -> None:
        if not isinstance(label, str) or not label:
            raise ValueError(f"labels must be non-empty strings, got {label!r}")
        if namespace == "variable":
            for what, container in (("decision variable", self._decision_variables),
                                    ("parameter", self._parameters)):
                if label in container:
                    raise KeyError(f"label {label!r} is already used by a {what}; "
                                   "decision-variable and parameter labels must be unique")
        elif namespace == "cost":
            if label in self._cost_terms:
                raise KeyError(f"cost term label {label!r} is already used; cost term labels must be unique")
        elif label in self._constraints:
            raise KeyError(f"constraint label {label!r} is already used; constraint labels must be unique")

    def _unique_constraint_label(self, base: str) -> str:
        """``base``, or ``base_2``, ``base_3``, ... for labels the builder makes itself."""
        label, k = base, 1
        while label in self._constraints:
            k += 1
            label = f"{base}_{k}"
        return label

    @staticmethod
    def _check_dims(name: str, m, n, allow_empty: bool = False) -> Tuple[int, int]:
        out = []
        for what, v in (("m", m), ("n", n)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (0 if allow_empty else 1):
                raise ValueError(f"{name!r}: {what} must be a positive integer, got {v!r}")
            out.append(int(v))
        return out[0], out[1]

    def _n_columns(self, model: Model, time_deriv: int) -> int:
        # A model may carry its own number of time steps (e.g. a control signal with T − 1 columns).
        T = self.T if model.T is None else int(model.T)
        return T if self.derivs_align else T - time_deriv

    def _add_model(self, model: Model) -> None:
        for d in model.time_derivs:
            n = self._n_columns(model, d)
            if n < 1:
                raise ValueError(
                    f"T={self.T if model.T is None else model.T} is too small for model {model.get_name()!r}: "
                    f"time derivative {d} needs "
                    f"T ≥ {d + 1} (or derivs_align=True)"
                )
            if isinstance(model, RobotModel):
                self._new_variable(model.state_optimized_name(d), model.num_opt_joints, n, False)
                self._new_parameter(model.state_parameter_name(d), model.num_param_joints, n)
            else:
                self._new_variable(model.state_optimized_name(d), model.dim, n, getattr(model, "is_discrete", False))

    def _new_variable(self, name: str, m: int, n: int, is_discrete: bool) -> cs.SX:
        self._check_label(name, "variable")
        x = cs.SX.sym(name, m, n)
        self._decision_variables.add(name, x, is_discrete)
        self._register("x", x)
        return x

    def _new_parameter(self, name: str, m: int, n: int) -> cs.SX:
        self._check_label(name, "variable")
        p = cs.SX.sym(name, m, n)
        self._parameters[name] = p
        self._register("p", p)
        return p

    def add_decision_variables(self, name: str, m: int = 1, n: int = 1, is_discrete: bool = False) -> cs.SX:
        """Add an m×n decision variable labelled ``name`` (integer if ``is_discrete``) and return it."""
        m, n = self._check_dims(name, m, n)
        return self._new_variable(name, m, n, bool(is_discrete))

    def add_parameter(self, name: str, m: int = 1, n: int = 1) -> cs.SX:
        """Add an m×n parameter labelled ``name`` (its value is set with a solver's ``reset_parameters``)."""
        m, n = self._check_dims(name, m, n)
        return self._new_parameter(name, m, n)

    # --------------------------------------------------------------------- lookup

    def get_model_names(self) -> List[str]:
        """Names of the models, robots first."""
        return [m.get_name() for m in self._models]

    def get_model_index(self, name: str) -> int:
        """Position of model ``name`` in :meth:`get_model_names`."""
        names = self.get_model_names()
        if name not in names:
            raise unknown_name("model", name, names)
        return names.index(name)

    def get_model(self, name: str) -> Model:
        """The model called ``name``."""
        return self._models[self.get_model_index(name)]

    def _model_and_check(self, name: str, time_deriv: int) -> Model:
        model = self.get_model(name)
        if time_deriv not in model.time_derivs:
            raise ValueError(
                f"model {name!r} has no time derivative {time_deriv}; it was given time_derivs={model.time_derivs}"
            )
        return model

    @staticmethod
    def _column(states: cs.SX, t: int, name: str, time_deriv: int) -> cs.SX:
        n = states.shape[1]
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)):
            raise TypeError(f"time index t for {name!r} must be an integer, got {t!r}")
        if not -n <= t < n:
            raise IndexError(f"time index t={t} is out of range for {name!r} (order {time_deriv}): "
                             f"it has {n} columns, so -{n} ≤ t < {n}")
        return states[:, int(t) % n]

    def get_model_states(self, name: str, time_deriv: int = 0) -> cs.SX:
        """Decision-variable states of model ``name`` of order ``time_deriv`` (optimised joints for robots).

        Shape ``num_opt × (T − time_deriv)`` (``× T`` with ``derivs_align``); units
        are the model's (rad or m for robot joints) per second per order.
        """
        model = self._model_and_check(name, time_deriv)
        return self._decision_variables[model.state_optimized_name(time_deriv)]

    def get_model_state(self, name: str, t: int, time_deriv: int = 0) -> cs.SX:
        """Column ``t`` (negative counts from the end) of :meth:`get_model_states`."""
        return self._column(self.get_model_states(name, time_deriv), t, name, time_deriv)

    def get_model_parameters(self, name: str, time_deriv: int = 0) -> cs.SX:
        """Parameter states of robot ``name`` (its parameter joints, ``num_param × n``)."""
        model = self._model_and_check(name, time_deriv)
        if not isinstance(model, RobotModel):
            raise TypeError(f"model {name!r} is a task model; only robots have parameter states")
        return self._parameters[model.state_parameter_name(time_deriv)]

    def get_model_parameter(self, name: str, t: int, time_deriv: int = 0) -> cs.SX:
        """Column ``t`` (negative counts from the end) of :meth:`get_model_parameters`."""
        return self._column(self.get_model_parameters(name, time_deriv), t, name, time_deriv)

    def get_robot_states_and_parameters(self, name: str, time_deriv: int = 0) -> cs.SX:
        """Full ``ndof × n`` joint trajectory of robot ``name``: decision and parameter joints merged.

        Rows follow ``actuated_joint_names``; ``n`` is the number of columns of
        that order (``T − time_deriv``, or ``T`` with ``derivs_align``).
        """
        model = self._model_and_check(name, time_deriv)
        if not isinstance(model, RobotModel):
            return self.get_model_states(name, time_deriv)
        X = self.get_model_states(name, time_deriv)
        if not model.num_param_joints:
            return X
        P = self.get_model_parameters(name, time_deriv)
        rows: List[Optional[cs.SX]] = [None] * model.ndof
        for k, i in enumerate(model.optimized_joint_indexes):
            rows[i] = X[k, :]
        for k, i in enumerate(model.parameter_joint_indexes):
            rows[i] = P[k, :]
        return cs.vertcat(*rows)

    def get_dt(self) -> cs.SX:
        """The ``(T − 1)×1`` optimised time steps (seconds); needs ``optimize_time=True``."""
        if self._dt is None:
            raise ValueError("get_dt() needs OptimizationBuilder(..., optimize_time=True)")
        return self._dt

    # ---------------------------------------------------------------- expressions

    @staticmethod
    def _as_sx(value, label: str, what: str) -> cs.SX:
        if isinstance(value, cs.SX):
            return value
        if isinstance(value, cs.MX):
            raise TypeError(f"{label!r}: {what} is an MX expression; the builder works with SX "
                            "(use the SX symbols the builder returns)")
        if isinstance(value, cs.DM):
            return cs.SX(value)
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"{label!r}: {what} of type {type(value).__name__} is not an array of numbers "
                            "or a casadi expression") from None
        if a.ndim > 2:
            raise ShapeError(f"{label!r}: {what} has {a.ndim} dimensions (shape {a.shape}); at most 2 are allowed")
        return cs.SX(cs.DM(a))

    def _x_symbols(self, expr: cs.SX, label: str) -> List[cs.SX]:
        """The decision-variable symbols ``expr`` contains; rejects symbols that are not this builder's."""
        xs = []
        for s in cs.symvar(expr):
            entry = self._symbols.get(s.element_hash())
            if entry is None:
                raise ValueError(
                    f"{label!r} depends on symbol {s.name()!r}, which is not a decision variable or parameter "
                    "of this builder (a variable of another builder, or a free casadi symbol)"
                )
            if entry[0] == "x":
                xs.append(s)
        return xs

    @staticmethod
    def _broadcast(a: cs.SX, b: cs.SX, label: str, names=("lhs", "rhs")) -> Tuple[cs.SX, cs.SX]:
        """NumPy-style broadcasting of two ≤2-D arrays; a row and a column of one length pair up elementwise."""
        if a.shape == b.shape:
            return a, b
        if a.is_vector() and b.is_vector() and a.numel() == b.numel():
            return cs.vec(a), cs.vec(b)
        shape = []
        for da, db in zip(a.shape, b.shape):
            if da != db and 1 not in (da, db):
                raise ShapeError(f"{label!r}: {names[0]} shape {a.shape} and {names[1]} shape {b.shape} "
                                 "do not broadcast")
            shape.append(max(da, db) if 0 not in (da, db) else 0)
        m, n = shape
        return (cs.repmat(a, m // a.shape[0], n // a.shape[1]) if a.shape != (m, n) else a,
                cs.repmat(b, m // b.shape[0], n // b.shape[1]) if b.shape != (m, n) else b)

    def add_cost_term(self, name: str, cost_term) -> None:
        """Add a scalar cost term labelled ``name`` (all terms are summed into the cost)."""
        self._check_label(name, "cost")
        c = self._as_sx(cost_term, name, "the cost term")
        if c.numel() != 1:
            raise ShapeError(f"cost term {name!r} must be scalar (1×1), got shape {c.shape} "
                             "(reduce it, e.g. with optas.sumsqr or optas.sum1)")
        xs = self._x_symbols(c, name)
        self._cost_terms[name] = c
        # Classified lazily (see is_cost_quadratic): one nonquadratic term settles the question.
        self._cost_xs[name] = xs

    def _term_is_quadratic(self, name: str) -> bool:
        if name not in self._cost_is_quadratic:
            xs = self._cost_xs[name]
            self._cost_is_quadratic[name] = not xs or bool(cs.is_quadratic(self._cost_terms[name], cs.vertcat(*xs)))
        return self._cost_is_quadratic[name]

    def is_cost_quadratic(self) -> bool:
        """True when the summed cost is at most quadratic in the decision variables (parameters may enter freely)."""
        # Terms already known to be nonquadratic first, so the answer usually costs one test at most.
        known_bad = any(v is False for v in self._cost_is_quadratic.values())
        return not known_bad and all(self._term_is_quadratic(name) for name in self._cost_terms)

    @contextmanager
    def _made_by(self, method: str, overrides_limits: bool = False) -> Iterator[None]:
        """Record ``method`` as the origin of the constraints added inside the block (for messages
        such as "fixed at 1.2 by fix_configuration"); ``overrides_limits``: their fixed values win
        over the variables' limits (see :meth:`initial_configuration`)."""
        outer = self._origin
        self._origin = (method, overrides_limits)
        try:
            yield
        finally:
            self._origin = outer

    def _add_constraint(self, label: str, g: cs.SX, lb, ub, is_equality: bool, xs: List[cs.SX]) -> None:
        """Store ``lb ≤ g ≤ ub`` (``lb``/``ub`` free of decision variables); ``xs``: the x symbols of ``g``."""
        g = cs.densify(cs.vec(g))
        n = g.numel()
        if n == 0:
            raise ShapeError(f"constraint {label!r} is empty")
        if not xs:
            raise ValueError(f"constraint {label!r} does not depend on any decision variable; a solver cannot "
                             "change it")
        lb, ub = (cs.densify(cs.vec(b if isinstance(b, cs.SX) else cs.SX(b))) for b in (lb, ub))
        lb = lb if lb.numel() == n else cs.repmat(lb, n, 1)
        ub = ub if ub.numel() == n else cs.repmat(ub, n, 1)
        if len(xs) > 1:  # symbols gathered from several sides may repeat; is_linear needs them distinct
            xs = list({e.element_hash(): e for e in xs}.values())
        is_linear = bool(cs.is_linear(g, cs.vertcat(*xs)))
        bound_indexes = None
        if is_linear and g.is_valid_input():  # every row one bare symbol
            entries = [self._symbols[e.element_hash()] for e in cs.vertsplit(g)]
            if all(kind == "x" for kind, _ in entries):
                bound_indexes = [i for _, i in entries]
        origin, overrides_limits = self._origin
        self._constraints[label] = Constraint(label, g, lb, ub, bool(is_equality), is_linear, bound_indexes,
                                              origin=origin, overrides_limits=overrides_limits)

    def _sides(self, name: str, lhs, rhs, what=("lhs", "rhs")):
        self._check_label(name, "constraint")
        lhs = self._as_sx(lhs, name, what[0])
        rhs = self._as_sx(0.0 if rhs is None else rhs, name, what[1])
        lhs, rhs = self._broadcast(lhs, rhs, name, what)
        return lhs, rhs, self._x_symbols(lhs, name), self._x_symbols(rhs, name)

    def add_equality_constraint(self, name: str, lhs, rhs=None, reduce_constraint: bool = False) -> None:
        """Add ``lhs == rhs`` elementwise (``rhs`` defaults to 0).

        With ``reduce_constraint`` the block becomes the single row
        ``‖lhs − rhs‖² == 0`` (nonlinear). Solvers receive equalities as rows
        with equal lower and upper bounds.

        A squared norm of something linear set to zero is stated as that
        linear thing set to zero, which has the same solutions: ``‖e‖² == 0``
        with ``e`` linear in the decision variables (one side a sum of squares
        of linear terms, such as ``optas.sumsqr(goal − x_T)``, the other side
        0, in either order) becomes the rows ``e == 0``, and with
        ``reduce_constraint`` a linear ``lhs − rhs`` stays the rows ``lhs −
        rhs == 0``. The squared form has a zero gradient wherever it holds,
        which solvers cannot work with (bonmin fails on the published
        package's mixed-integer planner written that way); the linear rows
        are what a solver handles best, and keep a QP a QP. Rows that each fix
        one variable (``goal − x_T``) are stated as ``x_T == goal``, exactly as
        if written that way (variable bounds, for the solvers that take them).
        """
        lhs, rhs, lx, rx = self._sides(name, lhs, rhs)
        rows = _zero_norm_as_linear_rows(lhs, rhs, lx + rx, reduce_constraint)
        if rows is not None:
            g, b = _as_variable_values(rows, lx + rx)
            self._add_constraint(name, g, b, b, True, lx + rx)
        elif reduce_constraint:
            self._add_constraint(name, cs.sumsqr(lhs - rhs), 0.0, 0.0, True, lx + rx)
        elif lx and not rx:
            self._add_constraint(name, lhs, rhs, rhs, True, lx)
        elif rx and not lx:
            self._add_constraint(name, rhs, lhs, lhs, True, rx)
        else:
            self._add_constraint(name, lhs - rhs, 0.0, 0.0, True, lx + rx)

    def add_leq_inequality_constraint(self, name: str, lhs, rhs=None) -> None:
        """Add ``lhs ≤ rhs`` elementwise (``rhs`` defaults to 0)."""
        lhs, rhs, lx, rx = self._sides(name, lhs, rhs)
        if lx and not rx:
            square = _square_of_linear(lhs, rhs, lx)
            if square is not None:  # e² ≤ c with e linear ⇔ -√c ≤ e ≤ √c: a linear constraint
                e, root = square
                self._add_constraint(name, e, -root, root, False, lx)
            else:
                self._add_constraint(name, lhs, -np.inf, rhs, False, lx)
        elif rx and not lx:
            self._add_constraint(name, rhs, lhs, np.inf, False, rx)
        else:
            self._add_constraint(name, lhs - rhs, -np.inf, 0.0, False, lx + rx)

    def add_geq_inequality_constraint(self, name: str, lhs, rhs=None) -> None:
        """Add ``lhs ≥ rhs`` elementwise (``rhs`` defaults to 0)."""
        self.add_leq_inequality_constraint(name, 0.0 if rhs is None else rhs, lhs)

    def add_bound_inequality_constraint(self, name: str, lhs, mid, rhs) -> None:
        """Add ``lhs ≤ mid ≤ rhs`` elementwise."""
        self._check_label(name, "constraint")
        lhs = self._as_sx(lhs, name, "lower bound")
        mid = self._as_sx(mid, name, "mid")
        rhs = self._as_sx(rhs, name, "upper bound")
        lhs, mid = self._broadcast(lhs, mid, name, ("lower bound", "mid"))
        mid, rhs = self._broadcast(mid, rhs, name, ("mid", "upper bound"))
        lhs, mid = self._broadcast(lhs, mid, name, ("lower bound", "mid"))
        lx, mx, rx = (self._x_symbols(e, name) for e in (lhs, mid, rhs))
        if lx or rx:  # bounds that move with x: two rows ≥ 0
            self._add_constraint(name, cs.vertcat(cs.vec(mid - lhs), cs.vec(rhs - mid)), 0.0, np.inf, False,
                                 lx + mx + rx)
        else:
            self._add_constraint(name, mid, lhs, rhs, False, mx)

    # ---------------------------------------------------------- common constraints

    def integrate_model_states(self, name: str, time_deriv: int, dt=None) -> None:
        """Explicit Euler between orders ``time_deriv − 1`` and ``time_deriv``: ``x_{k+1} = x_k + dt_k · ẋ_k``.

        Args:
            name: the model.
            time_deriv: the higher order (≥ 1); the model needs both orders.
            dt: time step in seconds: a number, a vector with one entry per step
                (the first ones are used when it has ``T − 1`` entries), or
                symbolic (a parameter or decision variables). With
                ``optimize_time`` and no ``dt``, the optimised steps :meth:`get_dt`.
        """
        if time_deriv < 1:
            raise ValueError(f"integrate_model_states: time_deriv must be ≥ 1, got {time_deriv}")
        model = self._model_and_check(name, time_deriv)
        self._model_and_check(name, time_deriv - 1)
        x = self.get_model_states(name, time_deriv - 1)
        xd = self.get_model_states(name, time_deriv)
        steps = x.shape[1] - 1
        if steps < 1:
            raise ValueError(f"integrate_model_states: {name!r} has a single column for order {time_deriv - 1}")
        if dt is None:
            if self._dt is None:
                raise ValueError("integrate_model_states needs dt (or OptimizationBuilder(..., optimize_time=True))")
            dt = self._dt
        dt = self._as_sx(dt, name, "dt")
        if dt.numel() == 1:
            dt_row = cs.repmat(dt, 1, steps)
        elif dt.is_vector() and dt.numel() in (steps, self.T - 1):
            dt_row = cs.vec(dt)[:steps].T
        else:
            raise ShapeError(f"integrate_model_states({name!r}): dt must be a scalar or a vector of {steps} "
                             f"(or T − 1 = {self.T - 1}) steps, got shape {dt.shape}")
        rhs = x[:, :-1] + cs.repmat(dt_row, x.shape[0], 1) * xd[:, :steps]
        label = self._unique_constraint_label(f"{model.state_name(time_deriv - 1)}_integration")
        with self._made_by("integrate_model_states"):
            self.add_equality_constraint(label, x[:, 1:], rhs)

    def enforce_model_limits(self, name: str, time_deriv: int = 0, lo=None, up=None, safe_frac: float = 1.0) -> None:
        """Keep every state of order ``time_deriv`` within limits: the model's, unless ``lo``/``up`` are given.

        ``lo``/``up``: a scalar, a vector with one entry per row of the states,
        or an array of the states' shape; numbers or parameters. *Fix*:
        ``safe_frac`` in (0, 1] shrinks each finite range ``[lo, up]`` about its
        middle to that fraction of its width (the published package scales
        the limits about zero, which moves an asymmetric range); an infinite
        side is left as it is. Symbolic limits are assumed finite.
        """
        model = self._model_and_check(name, time_deriv)
        if not 0 < safe_frac <= 1:
            raise ValueError(f"enforce_model_limits({name!r}): safe_frac must be in (0, 1], got {safe_frac}")
        if lo is None or up is None:
            mlo, mup = model.get_limits(time_deriv)
            lo = mlo if lo is None else lo
            up = mup if up is None else up
        X = self.get_model_states(name, time_deriv)
        label = self._unique_constraint_label(f"{model.state_name(time_deriv)}_limits")
        lo = self._as_sx(lo, label, "lower limit")
        up = self._as_sx(up, label, "upper limit")
        if lo.is_vector() and lo.numel() == X.shape[0]:
            lo = cs.vec(lo)
        if up.is_vector() and up.numel() == X.shape[0]:
            up = cs.vec(up)
        if safe_frac != 1.0:
            if lo.is_constant() and up.is_constant():
                lo_n, up_n = cs.evalf(lo).full(), cs.evalf(up).full()
                lo_n, up_n = np.broadcast_arrays(lo_n, up_n)
                finite = np.isfinite(lo_n) & np.isfinite(up_n)
                with np.errstate(invalid="ignore"):  # inf − inf where a side is unbounded; masked out below
                    mid, half = 0.5 * (lo_n + up_n), 0.5 * (up_n - lo_n) * safe_frac
                    lo_s, up_s = mid - half, mid + half
                lo = cs.SX(cs.DM(np.where(finite, lo_s, lo_n)))
                up = cs.SX(cs.DM(np.where(finite, up_s, up_n)))
            else:
                mid, half = 0.5 * (lo + up), 0.5 * (up - lo) * safe_frac
                lo, up = mid - half, mid + half
        with self._made_by("enforce_model_limits"):
            self.add_bound_inequality_constraint(label, lo, X, up)

    def _config_column(self, name: str, config, x: cs.SX, what: str) -> cs.SX:
        model = self.get_model(name)
        if config is None:
            return cs.SX.zeros(x.shape)
        config = self._as_sx(config, name, what)
        if (isinstance(model, RobotModel) and model.num_param_joints and config.is_vector()
                and config.numel() == model.ndof != x.numel()):
            config = model.extract_optimized_dimensions(cs.vec(config))  # a full joint vector was given
        if config.numel() != x.numel() or not config.is_vector():
            raise ShapeError(f"{what} for {name!r} has shape {config.shape}, expected {x.shape}")
        return cs.vec(config)

    def initial_configuration(self, name: str, init=None, time_deriv: int = 0) -> None:
        """Fix the first state (``t = 0``) of order ``time_deriv`` to ``init`` (default zeros; number or parameter).

        The initial state is the measurement, so it wins over the model's limits at ``t = 0``
        (*fix*: the published package makes the problem infeasible when a measured state is
        outside its limits, which a controller meets after any overshoot or sensor noise): the
        limits of that column are not enforced, those of every later column are, so the plan
        steers back within them from ``t = 1`` on. Rows that depend on nothing but the initial
        state (an obstacle row at ``t = 0``) are not enforced either: no decision can change
        them, and a measurement that drifted into a safety margin would otherwise make the
        cycle infeasible. Use :meth:`fix_configuration` with ``t=0`` for a fixed start that must
        itself hold the limits (within the solver's ``feasibility_tol``; beyond it the solve
        fails as infeasible, naming the entry).
        """
        x = self.get_model_state(name, 0, time_deriv)
        init = self._config_column(name, init, x, "initial_configuration: init")
        label = self._unique_constraint_label(f"{name}_initial_{'d' * time_deriv}configuration")
        with self._made_by("initial_configuration", overrides_limits=True):
            self.add_equality_constraint(label, x, init)

    def fix_configuration(self, name: str, config=None, time_deriv: int = 0, t: int = 0) -> None:
        """Fix the state of order ``time_deriv`` at time index ``t`` (negative from the end) to ``config``
        (default zeros).

        A fixed value outside the state's limits by no more than the solver's ``feasibility_tol``
        (scaled by ``max(1, |value|)``) is accepted as it is; beyond that the solve fails as
        infeasible, naming the entry, both values and both constraints.
        """
        x = self.get_model_state(name, t, time_deriv)
        config = self._config_column(name, config, x, "fix_configuration: config")
        label = self._unique_constraint_label(f"{name}_fix_{'d' * time_deriv}configuration_{t}")
        with self._made_by("fix_configuration"):
            self.add_equality_constraint(label, x, config)

    def sphere_collision_avoidance_constraints(self, name: str, obstacle_names: Sequence[str],
                                               link_names: Optional[Sequence[str]] = None,
                                               base_link: Optional[str] = None) -> None:
        """Keep a sphere about each robot link out of each spherical obstacle, at every time step.

        Adds (where not already present) the parameters ``"<link>_radii"`` (m),
        ``"<obstacle>_position"`` (3×1, metres, in ``base_link``'s frame; the
        robot's root frame by default) and ``"<obstacle>_radii"`` (m), and the
        rows ``‖p_link(q_t) − p_obs‖² ≥ (r_link + r_obs)²``.
        """
        robot = self.get_model(name)
        if not isinstance(robot, RobotModel):
            raise TypeError(f"sphere_collision_avoidance_constraints needs a robot; {name!r} is a task model")
        if isinstance(obstacle_names, str):
            obstacle_names = [obstacle_names]
        link_names = list(link_names) if link_names is not None else list(robot.link_names)
        Q = self.get_robot_states_and_parameters(name)
        n = Q.shape[1]
        rows = []
        for link in link_names:
            if base_link is None:
                pos = robot.get_global_link_position_function(link, n=n)
            else:
                pos = robot.get_link_position_function(link, base_link, n=n)
            P = pos(Q)  # 3×n link positions, metres
            r_link = self._parameter_or_new(f"{link}_radii", 1)
            for obs in obstacle_names:
                p_obs = self._parameter_or_new(f"{obs}_position", 3)
                r_obs = self._parameter_or_new(f"{obs}_radii", 1)
                d2 = cs.sum1((P - cs.repmat(p_obs, 1, n)) ** 2)
                rows.append(cs.vec(d2 - (r_link + r_obs) ** 2))
        if not rows:
            return
        label = self._unique_constraint_label(f"{name}_sphere_collision_avoidance")
        with self._made_by("sphere_collision_avoidance_constraints"):
            self.add_geq_inequality_constraint(label, cs.vertcat(*rows))

    def add_collision_avoidance(self, name: str, obstacles: Sequence = (), margin=0.0, self_collision: bool = True,
                                links: Optional[Sequence[str]] = None, geometry=None) -> List[str]:
        """Keep robot ``name``'s whole geometry at least ``margin`` (m) from every obstacle, and from
        itself, at every time step of its states.

        The links are the URDF's ``<collision>`` geometry as fitted balls
        (:class:`optas.collision.RobotGeometry`: never more clearance than the real geometry has), in
        the robot's root frame. One constraint block per (link, obstacle) and per checked pair of
        links, labelled ``"<name>_collision/<link>/<obstacle>"`` and
        ``"<name>_self_collision/<link>/<link>"``, one row per time step; a failed solve names the
        link, the obstacle and the step.

        Args:
            name: the robot model.
            obstacles: :mod:`optas.collision` obstacles (``Sphere``, ``Box``, ``Capsule``, ``Plane``);
                their fields may be this builder's parameters.
            margin: smallest allowed signed distance (m), a number or a parameter expression.
            self_collision: also keep the robot's links apart (the pairs of
                :meth:`~optas.collision.RobotGeometry.self_pairs`).
            links: the links to keep clear (default: every link with collision geometry).
            geometry: a :class:`~optas.collision.RobotGeometry` of the robot to use (default: one
                made with its default options, shared by every problem of this robot).

        Returns:
            the labels of the blocks added.

        Rows that no decision variable can change (a link rigid with the root) are not part of the
        problem: against fixed obstacles they are checked here (``GeometryError`` naming them if
        broken); against obstacles that move with parameters, at every solve (a broken one fails the
        solve by name, "no decision can change it", and the answer solves the rest).
        """
        from .collision import robot_geometry
        from .collision.obstacle import GeometryError, check_unique_names
        from .collision.rows import collision_blocks

        robot = self.get_model(name)
        if not isinstance(robot, RobotModel):
            raise TypeError(f"add_collision_avoidance needs a robot; {name!r} is a task model")
        geometry = geometry if geometry is not None else robot_geometry(robot)
        if geometry.robot is not robot:
            raise ValueError(f"add_collision_avoidance: the geometry given is of robot {geometry.robot.get_name()!r}, "
                             f"not of {name!r}")
        obstacles = list(obstacles)
        check_unique_names(obstacles)
        known = {e.element_hash() for label in self._parameters for e in cs.symvar(self._parameters[label])}
        for o in obstacles:
            foreign = [s.name() for s in o.symbols() if s.element_hash() not in known]
            if foreign:
                raise ValueError(f"add_collision_avoidance: obstacle {o.name!r} depends on symbols that are not "
                                 f"parameters of this builder: {foreign}; make them with add_parameter")
        margin = self._as_sx(margin, f"{name}_collision", "margin")
        if margin.numel() != 1:
            raise ShapeError(f"add_collision_avoidance: margin must be a scalar, got shape {margin.shape}")
        if self._x_symbols(margin, f"{name}_collision"):
            raise ValueError("add_collision_avoidance: margin must not depend on decision variables")
        Q = self.get_robot_states_and_parameters(name)
        steps = Q.shape[1]
        blocks, selections = collision_blocks(geometry, Q, obstacles, margin, links, self_collision,
                                              f"{name}_collision", name, self.add_parameter)
        added = []
        fixed_broken = []
        parameter_only = []
        with self._made_by("add_collision_avoidance"):
            for label, row, what in blocks:
                g = cs.vec(row)
                xs = self._x_symbols(g, label)
                if not xs:  # nothing the solver decides moves this link
                    if g.is_constant() and margin.is_constant():  # fixed for good: checked now
                        gap = np.asarray(cs.evalf(g)).ravel() - float(cs.evalf(margin))
                        if np.any(gap < 0):
                            fixed_broken.append(f"{what}: {float(gap.min()) + float(cs.evalf(margin)):.4g} m, margin "
                                                f"{float(cs.evalf(margin)):g} m")
                    else:  # moved by parameters: checked at every solve
                        parameter_only += [(g[t], f"{what} at step {t}") for t in range(steps)]
                    continue
                self._check_label(label, "constraint")
                self._add_constraint(label, g, margin, cs.inf, False, xs)
                block = self._constraints[label]
                block.row_names = [f"{what} at step {t}" for t in range(steps)]
                block.curvature = False  # distances: their second derivatives cost more than they help
                added.append(label)
        if fixed_broken:
            for label in added:
                del self._constraints[label]
            raise GeometryError("add_collision_avoidance: rows no decision variable can change are broken: "
                                + "; ".join(fixed_broken))
        for sel in selections:
            sel.block_labels = [label for label in sel.block_labels if label in self._constraints]
        if parameter_only:
            from .selected_rows import ParameterRows

            g = cs.vertcat(*[row for row, _ in parameter_only])
            selections.append(ParameterRows(g, cs.repmat(margin, g.numel(), 1), [w for _, w in parameter_only],
                                            f"collision rows of {name!r} that depend on parameters only"))
        self._selected_rows += selections
        return added

    def _parameter_or_new(self, label: str, m: int) -> cs.SX:
        if label in self._parameters:
            p = self._parameters[label]
            if p.shape != (m, 1):
                raise ShapeError(f"parameter {label!r} exists with shape {p.shape}; expected ({m}, 1)")
            return p
        return self.add_parameter(label, m)

    # ---------------------------------------------------------------------- build

    def build(self) -> Optimization:
        """Transcribe into a problem of the right type (see :mod:`optas.optimization`).

        The problem gets copies of the builder's containers, so adding to the
        builder afterwards never changes a problem already built.
        """
        constraints = list(self._constraints.values())
        is_quadratic = self.is_cost_quadratic()
        cls = problem_type(
            is_quadratic=is_quadratic,
            has_constraints=bool(constraints),
            all_linear=all(c.is_linear for c in constraints),
            has_discrete=self._decision_variables.has_discrete_variables(),
        )
        return cls(self._decision_variables.copy(), self._parameters.copy(), self._cost_terms.copy(),
                   constraints, list(self._models), is_quadratic, selected_rows=list(self._selected_rows))


def _square_of_linear(lhs: cs.SX, rhs: cs.SX, xs: List[cs.SX]):
    """``(e, √c)`` when every entry of ``lhs`` is ``e_i²`` with ``e_i`` linear in ``xs`` and ``rhs`` a constant ≥ 0.

    ``e² ≤ c`` and ``|e| ≤ √c`` have the same feasible set, but the second is
    linear, which turns e.g. a differential-IK problem written with squared
    tolerances into a QP that a QP solver takes in microseconds.
    """
    if not rhs.is_constant():
        return None
    c = np.asarray(cs.DM(rhs).full(), dtype=float).ravel(order="F")
    if np.any(c < 0) or not np.all(np.isfinite(c)):
        return None
    entries = cs.vertsplit(cs.vec(lhs))
    if not all(e.is_op(cs.OP_SQ) for e in entries):
        return None
    e = cs.vertcat(*(entry.dep(0) for entry in entries))
    unique = list({x.element_hash(): x for x in xs}.values())
    if not cs.is_linear(e, cs.vertcat(*unique)):
        return None
    return e, cs.SX(cs.DM(np.sqrt(c)))


def _zero_norm_as_linear_rows(lhs: cs.SX, rhs: cs.SX, xs: List[cs.SX], reduce_constraint: bool):
    """Linear rows ``e`` with ``lhs == rhs`` ⇔ ``e == 0`` (``reduce_constraint``: ``‖lhs − rhs‖² == 0`` ⇔
    ``e == 0``), or ``None``.

    ``e`` is ``lhs − rhs`` itself when that is linear and the block is
    reduced; otherwise, when one side is 0 and every entry of the other is a
    sum of squares of terms linear in ``xs`` (weights of one sign), ``e``
    stacks those terms.
    """
    if not xs:
        return None
    unique = cs.vertcat(*{x.element_hash(): x for x in xs}.values())
    if reduce_constraint:
        d = lhs - rhs
        if cs.is_linear(cs.vec(d), unique):
            return cs.vec(d)
    if rhs.is_zero():
        side = lhs
    elif lhs.is_zero():
        side = rhs
    else:
        return None
    terms = []
    for entry in cs.vertsplit(cs.vec(side)):
        entry_terms = _squared_terms(entry)
        if entry_terms is None:
            return None
        terms += entry_terms
    if not terms:
        return None
    e = cs.vertcat(*terms)
    return e if cs.is_linear(e, unique) else None


def _squared_terms(s: cs.SX) -> Optional[List[cs.SX]]:
    """``[e_1, …, e_k]`` when the scalar ``s`` is ``Σ w_i e_i²`` with constant weights ``w_i`` all of one sign,
    else ``None``.

    Walks the expression with an explicit stack (a long sum is a deep tree).
    """
    terms: List[cs.SX] = []
    signs = set()
    stack = [(s, 1.0)]
    while stack:
        node, w = stack.pop()
        if node.is_constant():
            if float(cs.evalf(node)) != 0.0:
                return None  # Σ w e² + c == 0 is a sphere (or nothing), not e == 0
        elif node.is_op(cs.OP_ADD):  # right operand pushed first, so terms come out left to right
            stack += [(node.dep(1), w), (node.dep(0), w)]
        elif node.is_op(cs.OP_SUB):
            stack += [(node.dep(1), -w), (node.dep(0), w)]
        elif node.is_op(cs.OP_NEG):
            stack.append((node.dep(0), -w))
        elif node.is_op(cs.OP_TWICE):
            stack.append((node.dep(0), 2.0 * w))
        elif node.is_op(cs.OP_SQ):
            terms.append(node.dep(0))
            signs.add(w > 0)
        elif node.is_op(cs.OP_MUL):
            a, b = node.dep(0), node.dep(1)
            if cs.is_equal(a, b, 2):
                terms.append(a)
                signs.add(w > 0)
            elif a.is_constant():
                stack.append((b, w * float(cs.evalf(a))))
            elif b.is_constant():
                stack.append((a, w * float(cs.evalf(b))))
            else:
                return None
        elif node.is_op(cs.OP_DIV) and node.dep(1).is_constant() and float(cs.evalf(node.dep(1))) != 0.0:
            stack.append((node.dep(0), w / float(cs.evalf(node.dep(1)))))
        else:
            return None
        if w == 0.0:
            return None
    return terms if len(signs) == 1 else None


def _as_variable_values(e: cs.SX, xs: List[cs.SX]) -> Tuple[cs.SX, cs.SX]:
    """``(g, b)`` with ``e == 0`` ⇔ ``g == b``: ``g`` the variables and ``b`` their values when each
    row of the linear ``e`` is ``a x_j + c`` (``a`` a nonzero constant, ``c`` free of decision
    variables), else ``(e, 0)``."""
    unique = cs.vertcat(*{x.element_hash(): x for x in xs}.values())
    J = cs.jacobian(e, unique)
    rows, cols = J.sparsity().get_triplet()
    if len(rows) != e.numel() or sorted(rows) != list(range(e.numel())) or not J.is_constant():
        return e, cs.SX(0.0)
    col_of = dict(zip(rows, cols))
    a = np.array([float(cs.evalf(J[i, col_of[i]])) for i in range(e.numel())])
    offset = cs.substitute(e, unique, cs.SX.zeros(unique.shape))
    g = cs.vertcat(*(unique[col_of[i]] for i in range(e.numel())))
    return g, -offset / cs.SX(cs.DM(a))
