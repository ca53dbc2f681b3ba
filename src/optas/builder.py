"""OptimizationBuilder: state a task as variables, parameters, costs and constraints.

For every model and each of its time-derivative orders ``d`` the builder makes
a decision variable ``"{name}/{'d'*d}{symbol}/x"`` of shape
``num_opt × (T − d)`` (``× T`` with ``derivs_align``) and, for robots, a
parameter ``"…/p"`` for the parameter joints. :meth:`build` turns it all into
an :class:`~optas.optimization.Optimization` of the right problem type.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple, Union

import casadi as cs
import numpy as np

from .exceptions import ShapeError, unknown_name
from .models import Model, RobotModel, TaskModel
from .optimization import Constraint, problem_type
from .spatialmath import ArrayType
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
        robots: a :class:`RobotModel` or a list of them.
        tasks: a :class:`TaskModel` or a list of them.
        derivs_align: give every derivative order ``T`` columns (default: ``T − d``).
        optimize_time: make the ``T − 1`` time steps (seconds) positive decision
            variables ``"dt"``, see :meth:`get_dt`.
    """

    def __init__(self, T: int, robots=None, tasks=None, derivs_align: bool = False, optimize_time: bool = False):
        if not isinstance(T, (int, np.integer)) or T < 1:
            raise ValueError(f"T must be a positive integer number of time steps, got {T!r}")
        self.T = int(T)
        self.derivs_align = bool(derivs_align)
        self.optimize_time = bool(optimize_time)
        self._models: List[Model] = _as_list(robots) + _as_list(tasks)
        names = [m.get_name() for m in self._models]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"model names must be unique; repeated: {duplicates} (give RobotModel(name=...))")
        self._decision_variables = SXContainer()
        self._parameters = SXContainer()
        self._cost_terms = SXContainer()
        self._constraints: Dict[str, Constraint] = {}
        # element hash of each symbol -> ("x" | "p", index in the stacked vector)
        self._symbols: Dict[int, Tuple[str, int]] = {}
        self._nx = 0
        self._np = 0
        for model in self._models:
            self._add_model(model)
        self._dt = None
        if self.optimize_time:
            if self.T < 2:
                raise ValueError("optimize_time needs T ≥ 2 (there are T − 1 time steps)")
            self._dt = self.add_decision_variables("dt", self.T - 1)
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

    def _check_new_label(self, label: str) -> None:
        if not isinstance(label, str) or not label:
            raise ValueError(f"labels must be non-empty strings, got {label!r}")
        for what, container in (("decision variable", self._decision_variables), ("parameter", self._parameters),
                                ("cost term", self._cost_terms), ("constraint", self._constraints)):
            if label in container:
                raise KeyError(f"label {label!r} is already used by a {what}; labels must be unique")

    def _n_columns(self, time_deriv: int) -> int:
        return self.T if self.derivs_align else self.T - time_deriv

    def _add_model(self, model: Model) -> None:
        for d in model.time_derivs:
            n = self._n_columns(d)
            if n < 1:
                raise ValueError(
                    f"T={self.T} is too small for model {model.get_name()!r}: time derivative {d} needs "
                    f"T ≥ {d + 1} (or derivs_align=True)"
                )
            if isinstance(model, RobotModel):
                self.add_decision_variables(model.state_optimized_name(d), model.num_opt_joints, n)
                self.add_parameter(model.state_parameter_name(d), model.num_param_joints, n)
            else:
                self.add_decision_variables(model.state_optimized_name(d), model.dim, n,
                                            is_discrete=getattr(model, "is_discrete", False))

    def add_decision_variables(self, name: str, m: int = 1, n: int = 1, is_discrete: bool = False) -> cs.SX:
        """Add an m×n decision variable labelled ``name`` (integer if ``is_discrete``) and return it."""
        self._check_new_label(name)
        x = cs.SX.sym(name, int(m), int(n))
        self._decision_variables.add(name, x, is_discrete)
        self._register("x", x)
        return x

    def add_parameter(self, name: str, m: int = 1, n: int = 1) -> cs.SX:
        """Add an m×n parameter labelled ``name`` (set with ``reset_parameters``) and return it."""
        self._check_new_label(name)
        p = cs.SX.sym(name, int(m), int(n))
        self._parameters[name] = p
        self._register("p", p)
        return p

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

    def _column(self, states: cs.SX, t: int, name: str, time_deriv: int) -> cs.SX:
        n = states.shape[1]
        if not -n <= t < n:
            raise IndexError(f"time index t={t} is out of range for {name!r} (order {time_deriv}): "
                             f"it has {n} columns, so -{n} ≤ t < {n}")
        return states[:, t % n]

    def get_model_states(self, name: str, time_deriv: int = 0) -> cs.SX:
        """Decision-variable states of model ``name`` (optimised joints for robots)."""
        model = self._model_and_check(name, time_deriv)
        return self._decision_variables[model.state_optimized_name(time_deriv)]

    def get_model_state(self, name: str, t: int, time_deriv: int = 0) -> cs.SX:
        """Column ``t`` (negative counts from the end) of :meth:`get_model_states`."""
        return self._column(self.get_model_states(name, time_deriv), t, name, time_deriv)

    def get_model_parameters(self, name: str, time_deriv: int = 0) -> cs.SX:
        """Parameter states of robot ``name`` (its parameter joints)."""
        model = self._model_and_check(name, time_deriv)
        if not isinstance(model, RobotModel):
            raise TypeError(f"model {name!r} is a task model; only robots have parameter states")
        return self._parameters[model.state_parameter_name(time_deriv)]

    def get_model_parameter(self, name: str, t: int, time_deriv: int = 0) -> cs.SX:
        """Column ``t`` of :meth:`get_model_parameters`."""
        return self._column(self.get_model_parameters(name, time_deriv), t, name, time_deriv)

    def get_robot_states_and_parameters(self, name: str, time_deriv: int = 0) -> cs.SX:
        """Full ``ndof × n`` joint trajectory of robot ``name``: decision and parameter joints merged."""
        model = self._model_and_check(name, time_deriv)
        if not isinstance(model, RobotModel):
            return self.get_model_states(name, time_deriv)
        X = self.get_model_states(name, time_deriv)
        P = self.get_model_parameters(name, time_deriv)
        rows = [None] * model.ndof
        for k, i in enumerate(model.optimized_joint_indexes):
            rows[i] = X[k, :]
        for k, i in enumerate(model.parameter_joint_indexes):
            rows[i] = P[k, :]
        return cs.vertcat(*rows)

    def get_dt(self) -> cs.SX:
        """The ``T − 1`` optimised time steps (seconds); needs ``optimize_time=True``."""
        if self._dt is None:
            raise ValueError("get_dt() needs OptimizationBuilder(..., optimize_time=True)")
        return self._dt

    # ---------------------------------------------------------------- expressions

    def _as_sx(self, value, label: str, what: str) -> cs.SX:
        if isinstance(value, cs.SX):
            return value
        if isinstance(value, cs.MX):
            raise TypeError(f"{label!r}: {what} is an MX expression; the builder works with SX (use SX symbols)")
        try:
            return cs.SX(cs.DM(np.asarray(value, dtype=float)) if not isinstance(value, cs.DM) else value)
        except Exception:
            raise TypeError(f"{label!r}: {what} of type {type(value).__name__} is not an array") from None

    def _dependencies(self, expr: cs.SX, label: str) -> List[int]:
        """Indexes into ``x`` that ``expr`` depends on; rejects foreign symbols."""
        xs = []
        for s in cs.symvar(expr):
            entry = self._symbols.get(s.element_hash())
            if entry is None:
                raise ValueError(
                    f"{label!r} depends on symbol {s.name()!r}, which is not a decision variable or parameter "
                    "of this builder (another builder's variable, or a free casadi symbol)"
                )
            if entry[0] == "x":
                xs.append(entry[1])
        return xs

    def _broadcast(self, lhs: cs.SX, rhs: cs.SX, label: str) -> Tuple[cs.SX, cs.SX]:
        if lhs.shape == rhs.shape:
            return lhs, rhs
        if rhs.numel() == 1:
            return lhs, cs.repmat(rhs, *lhs.shape)
        if lhs.numel() == 1:
            return cs.repmat(lhs, *rhs.shape), rhs
        if lhs.numel() == rhs.numel() and 1 in lhs.shape and 1 in rhs.shape:
            return cs.vec(lhs), cs.vec(rhs)  # a row and a column of the same length
        raise ShapeError(f"constraint {label!r}: shapes {lhs.shape} and {rhs.shape} do not broadcast")

    def add_cost_term(self, name: str, cost_term) -> None:
        """Add a scalar cost term (terms are summed)."""
        self._check_new_label(name)
        c = self._as_sx(cost_term, name, "the cost term")
        if c.numel() != 1:
            raise ShapeError(f"cost term {name!r} must be scalar, got shape {c.shape} (use optas.sumsqr or sum)")
        self._dependencies(c, name)
        self._cost_terms[name] = c

    def is_cost_quadratic(self) -> bool:
        """True when the summed cost is at most quadratic in the decision variables."""
        return all(self._term_is_quadratic(c) for c in self._cost_terms.values())

    def _term_is_quadratic(self, c: cs.SX) -> bool:
        xs = [s for s in cs.symvar(c) if self._symbols[s.element_hash()][0] == "x"]
        return not xs or bool(cs.is_quadratic(c, cs.vertcat(*xs)))

    def _add_constraint(self, label: str, g: cs.SX, lb, ub, is_equality: bool) -> None:
        self._check_new_label(label)
        g = cs.vec(g)
        n = g.numel()
        if n == 0:
            raise ShapeError(f"constraint {label!r} is empty")
        lb, ub = (cs.vec(cs.SX(b) if not isinstance(b, cs.SX) else b) for b in (lb, ub))
        lb = lb if lb.numel() == n else cs.repmat(lb, n, 1)
        ub = ub if ub.numel() == n else cs.repmat(ub, n, 1)
        deps = self._dependencies(g, label)
        for side in (lb, ub):
            if self._dependencies(side, label):
                raise AssertionError("internal: bounds must not depend on decision variables")
        if not deps:
            raise ValueError(
                f"constraint {label!r} does not depend on any decision variable; a solver cannot change it"
            )
        syms = [s for s in cs.symvar(g) if self._symbols[s.element_hash()][0] == "x"]
        is_linear = bool(cs.is_linear(g, cs.vertcat(*syms)))
        bound_indexes = None
        if is_linear:
            entries = cs.vertsplit(g)
            if all(e.is_symbolic() for e in entries):
                bound_indexes = [self._symbols[e.element_hash()][1] for e in entries]
        self._constraints[label] = Constraint(label, g, lb, ub, is_equality, is_linear, bound_indexes)

    def _depends_on_x(self, expr: cs.SX, label: str) -> bool:
        return bool(self._dependencies(expr, label))

    def add_equality_constraint(self, name: str, lhs, rhs=None, reduce_constraint: bool = False) -> None:
        """Add ``lhs == rhs`` (``rhs`` defaults to 0); ``reduce_constraint`` states it as ``‖lhs − rhs‖² == 0``."""
        lhs = self._as_sx(lhs, name, "lhs")
        rhs = self._as_sx(0.0 if rhs is None else rhs, name, "rhs")
        lhs, rhs = self._broadcast(lhs, rhs, name)
        if reduce_constraint:
            self._add_constraint(name, cs.sumsqr(lhs - rhs), 0.0, 0.0, True)
            return
        lx, rx = self._depends_on_x(lhs, name), self._depends_on_x(rhs, name)
        if lx and not rx:
            self._add_constraint(name, lhs, rhs, rhs, True)
        elif rx and not lx:
            self._add_constraint(name, rhs, lhs, lhs, True)
        else:
            self._add_constraint(name, lhs - rhs, 0.0, 0.0, True)

    def add_leq_inequality_constraint(self, name: str, lhs, rhs=None) -> None:
        """Add ``lhs ≤ rhs`` elementwise (``rhs`` defaults to 0)."""
        lhs = self._as_sx(lhs, name, "lhs")
        rhs = self._as_sx(0.0 if rhs is None else rhs, name, "rhs")
        lhs, rhs = self._broadcast(lhs, rhs, name)
        lx, rx = self._depends_on_x(lhs, name), self._depends_on_x(rhs, name)
        if lx and not rx:
            self._add_constraint(name, lhs, -np.inf, rhs, False)
        elif rx and not lx:
            self._add_constraint(name, rhs, lhs, np.inf, False)
        else:
            self._add_constraint(name, lhs - rhs, -np.inf, 0.0, False)

    def add_geq_inequality_constraint(self, name: str, lhs, rhs=None) -> None:
        """Add ``lhs ≥ rhs`` elementwise (``rhs`` defaults to 0)."""
        self.add_leq_inequality_constraint(name, 0.0 if rhs is None else rhs, lhs)

    def add_bound_inequality_constraint(self, name: str, lhs, mid, rhs) -> None:
        """Add ``lhs ≤ mid ≤ rhs`` elementwise."""
        lhs = self._as_sx(lhs, name, "lower bound")
        mid = self._as_sx(mid, name, "mid")
        rhs = self._as_sx(rhs, name, "upper bound")
        lhs, mid = self._broadcast(lhs, mid, name)
        mid, rhs = self._broadcast(mid, rhs, name)
        if self._depends_on_x(lhs, name) or self._depends_on_x(rhs, name):
            self._add_constraint(name, cs.vertcat(cs.vec(mid - lhs), cs.vec(rhs - mid)), 0.0, np.inf, False)
        else:
            self._add_constraint(name, mid, lhs, rhs, False)

    # ---------------------------------------------------------- common constraints

    def integrate_model_states(self, name: str, time_deriv: int, dt=None) -> None:
        """Explicit Euler: ``x_{k+1} = x_k + dt_k · ẋ_k`` between orders ``time_deriv − 1`` and ``time_deriv``.

        ``dt`` (seconds) is a number, a vector of ``T − 1`` steps, or symbolic;
        with ``optimize_time`` and no ``dt`` the optimised steps are used.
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
        elif dt.numel() >= steps and 1 in dt.shape:
            dt_row = cs.vec(dt)[:steps].T
        else:
            raise ShapeError(f"integrate_model_states: dt must be a scalar or have {steps} entries, got {dt.shape}")
        rhs = x[:, :-1] + cs.repmat(dt_row, x.shape[0], 1) * xd[:, :steps]
        self.add_equality_constraint(f"integrate_{model.state_name(time_deriv - 1)}_{time_deriv}", x[:, 1:], rhs)

    def enforce_model_limits(self, name: str, time_deriv: int = 0, lo=None, up=None, safe_frac: float = 1.0) -> None:
        """Keep the states of order ``time_deriv`` within limits (the model's, unless ``lo``/``up`` given).

        ``safe_frac`` in (0, 1] shrinks each finite range about its middle to that fraction.
        """
        model = self._model_and_check(name, time_deriv)
        if lo is None or up is None:
            mlo, mup = model.get_limits(time_deriv)
            lo = mlo if lo is None else lo
            up = mup if up is None else up
        X = self.get_model_states(name, time_deriv)
        label = f"{model.state_name(time_deriv)}_limits"
        if isinstance(lo, cs.SX) or isinstance(up, cs.SX):  # parameter-dependent limits
            if safe_frac != 1.0:
                raise ValueError("safe_frac needs numeric limits")
            n = X.shape[1]
            self.add_bound_inequality_constraint(label, cs.repmat(cs.vec(lo), 1, n) if cs.vec(lo).numel() > 1 else lo,
                                                 X, cs.repmat(cs.vec(up), 1, n) if cs.vec(up).numel() > 1 else up)
            return
        rows = X.shape[0]
        lo = _column(lo, rows, f"enforce_model_limits({name!r}) lower limit")
        up = _column(up, rows, f"enforce_model_limits({name!r}) upper limit")
        if not 0 < safe_frac <= 1:
            raise ValueError(f"safe_frac must be in (0, 1], got {safe_frac}")
        if safe_frac != 1.0:
            finite = np.isfinite(lo) & np.isfinite(up)
            mid, half = 0.5 * (lo + up), 0.5 * (up - lo) * safe_frac
            lo = np.where(finite, mid - half, lo)
            up = np.where(finite, mid + half, up)
        n = X.shape[1]
        self.add_bound_inequality_constraint(
            label, np.tile(lo[:, None], (1, n)), X, np.tile(up[:, None], (1, n)))

    def initial_configuration(self, name: str, init=None, time_deriv: int = 0) -> None:
        """Fix the first state of order ``time_deriv`` to ``init`` (default zeros)."""
        self.fix_configuration(name, init, time_deriv, 0, label=f"{self.get_model(name).get_name()}_initial_"
                               f"{'d' * time_deriv}configuration")

    def fix_configuration(self, name: str, config=None, time_deriv: int = 0, t: int = 0, label: Optional[str] = None) -> None:
        """Fix the state of order ``time_deriv`` at time index ``t`` to ``config`` (default zeros)."""
        x = self.get_model_state(name, t, time_deriv)
        config = cs.DM.zeros(x.shape) if config is None else self._as_sx(config, name, "config")
        if config.numel() != x.numel():
            raise ShapeError(f"fix_configuration({name!r}): config has shape {config.shape}, expected {x.shape}")
        label = label or f"{name}_fix_{'d' * time_deriv}configuration_{t}"
        self.add_equality_constraint(label, x, cs.vec(config))

    def sphere_collision_avoidance_constraints(self, name: str, obstacle_names: Sequence[str],
                                               link_names: Optional[Sequence[str]] = None,
                                               base_link: Optional[str] = None) -> None:
        """Keep spheres on robot links out of spherical obstacles at every time step.

        Adds parameters ``"<link>_radii"``, ``"<obstacle>_position"`` (3×1,
        metres in ``base_link``'s frame, root by default) and ``"<obstacle>_radii"``
        where not already present, and ``‖p_link − p_obs‖² ≥ (r_link + r_obs)²``.
        """
        robot = self.get_model(name)
        if not isinstance(robot, RobotModel):
            raise TypeError(f"sphere_collision_avoidance_constraints needs a robot; {name!r} is a task model")
        link_names = list(link_names) if link_names is not None else robot.link_names
        Q = self.get_robot_states_and_parameters(name)
        n = Q.shape[1]
        g = []
        for link in link_names:
            if base_link is None:
                pos = robot.get_global_link_position_function(link, n=n)
            else:
                pos = robot.get_link_position_function(link, base_link, n=n)
            P = pos(Q)
            r_link = self._parameter_or_new(f"{link}_radii", 1)
            for obs in obstacle_names:
                p_obs = self._parameter_or_new(f"{obs}_position", 3)
                r_obs = self._parameter_or_new(f"{obs}_radii", 1)
                d2 = cs.sum1((P - cs.repmat(p_obs, 1, n)) ** 2)
                g.append(cs.vec(d2 - (r_link + r_obs) ** 2))
        label = f"{name}_sphere_collision_avoidance"
        k = 1
        while label in self._constraints:
            k += 1
            label = f"{name}_sphere_collision_avoidance_{k}"
        self.add_geq_inequality_constraint(label, cs.vertcat(*g))

    def _parameter_or_new(self, label: str, m: int) -> cs.SX:
        if label in self._parameters:
            return self._parameters[label]
        return self.add_parameter(label, m)

    # ---------------------------------------------------------------------- build

    def build(self):
        """Transcribe into a problem of the right type (see :mod:`optas.optimization`)."""
        constraints = list(self._constraints.values())
        cls = problem_type(
            is_quadratic=self.is_cost_quadratic(),
            has_constraints=bool(constraints),
            all_linear=all(c.is_linear for c in constraints),
            has_discrete=self._decision_variables.has_discrete_variables(),
        )
        return cls(self._decision_variables, self._parameters, self._cost_terms, constraints,
                   list(self._models), self.is_cost_quadratic())


def _column(value, rows: int, what: str) -> np.ndarray:
    a = np.asarray(cs.DM(value).full() if isinstance(value, (cs.DM,)) else value, dtype=float).flatten()
    if a.size == 1:
        a = np.full(rows, float(a[0]))
    if a.size != rows:
        raise ShapeError(f"{what}: expected a scalar or {rows} values, got {a.size}")
    return a
