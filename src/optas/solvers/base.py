"""The solver base class: seeds and parameters by label, results by label, one meaning of solved.

A backend subclasses :class:`Solver` and implements :meth:`Solver.setup`
(returns ``self``) and :meth:`Solver._solve` (returns the stacked ``x`` as a
NumPy vector and leaves a :class:`~optas.solvers.status.BackendReport` in
``self._report``; a backend written for the published package may instead
leave a dict with ``success`` in ``self._stats``). :meth:`Solver.solve` does
the rest for every backend alike:

1. bounds that cannot hold together at these parameters (a fixed value
   outside its limits beyond ``feasibility_tol``, see :mod:`optas.bounds`) fail
   the solve as infeasible before the backend is called, naming the entry;
2. the backend solves; an exception it raises fails this solve only;
3. the returned point is measured against every bound and row (scaled by
   ``max(1, |value|)``): *solved* means the backend converged **and** that
   violation is within ``feasibility_tol``;
4. the :class:`~optas.solvers.status.SolveStatus` describes this solve only;
   with ``error_on_fail`` a failure raises :class:`~optas.exceptions.SolveError`
   (:class:`~optas.exceptions.InfeasibleError` for conflicting bounds).

Label lookup, shape checks, the result dict, interpolation and constraint
reports work through index slices precomputed once at construction.
"""

from __future__ import annotations

import abc
import ctypes
import functools
import math
import time
import warnings
from typing import Callable, Dict, List, Mapping, Optional, Tuple, cast

import casadi as cs
import numpy as np

from ..exceptions import (
    InfeasibleError,
    MeasurementBrokeRowError,
    NonFiniteValueError,
    ProblemTypeError,
    ShapeError,
    SolveError,
    unknown_name,
)
from ..layout import Slot
from ..optimization import ConstraintCheck, Optimization, Violation
from ..selected_rows import MAX_ROUNDS
from ._dm import DMView, dense_head, dense_values, native_dm_copy
from ._numeric import BufferedFunction
from .batch_hook import batch_runner
from .spec import SolverSpec
from .status import LAST_ITERATE, REST, SEED, SOLUTION, BackendReport, SolveStatus, failure_category, rest_solved_words

#: conflicts named in a status text (the rest are counted; all are in ``status.conflicts``)
_CONFLICTS_SHOWN = 3


def _to_array(value, key: str) -> np.ndarray:
    if isinstance(value, cs.DM):
        fast = dense_values(value)  # DM.full() through SWIG costs several µs per value
        return fast if fast is not None else cast(np.ndarray, value.full())
    if isinstance(value, (cs.SX, cs.MX)):
        raise TypeError(f"{key!r}: expected numbers, got a symbolic {type(value).__name__}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{key!r}: expected an array of numbers, got {type(value).__name__}") from None


class Solver(abc.ABC):
    """Base class of every solver interface.

    Args:
        optimization: the problem from :meth:`OptimizationBuilder.build`.
        error_on_fail: raise :class:`~optas.exceptions.SolveError` (a ``RuntimeError``, carrying the
            :class:`~optas.solvers.status.SolveStatus`) when a solve fails.
        feasibility_tol: largest bound or constraint violation of a solved answer, each row's
            divided by ``max(1, |row value|)``; also how far a fixed value may lie outside its limits.
    """

    #: problem classes this backend accepts (``None``: all of them)
    accepted_problem_types: Optional[tuple] = None

    def __init_subclass__(cls, **kwargs):
        """Make every backend's ``setup`` record its arguments, so that :meth:`spec` can rebuild the
        solver elsewhere (a batch worker) without pickling the live backend."""
        super().__init_subclass__(**kwargs)
        setup = cls.__dict__.get("setup")
        if setup is None or getattr(setup, "_records_its_call", False):
            return

        @functools.wraps(setup)
        def recorded(self, *args, **kw):
            outermost = not getattr(self, "_in_setup", False)
            if outermost:  # a subclass's setup calling super().setup is one call, the outer one
                self._setup_call = (args, dict(kw))
                self._in_setup = True
            try:
                return setup(self, *args, **kw)
            finally:
                if outermost:
                    self._in_setup = False

        recorded._records_its_call = True  # type: ignore[attr-defined]  # a function attribute
        cls.setup = recorded  # type: ignore[method-assign]  # the subclass's own setup, wrapped

    def __init__(self, optimization: Optimization, error_on_fail: bool = False, feasibility_tol: float = 1e-6):
        self.opt = optimization
        self.error_on_fail = bool(error_on_fail)
        if not feasibility_tol > 0:
            raise ValueError(f"feasibility_tol must be positive, got {feasibility_tol!r}")
        self.feasibility_tol = float(feasibility_tol)
        self._check_problem_type()
        nx, np_ = optimization.nx, optimization.np
        self._x0: np.ndarray = np.zeros(nx)
        self._p: np.ndarray = np.zeros(np_)
        self._x0_address, self._p_address = int(self._x0.ctypes.data), int(self._p.ctypes.data)
        # made (compiled, or loaded from the cache) now, not at a control loop's first DM input
        self._dm_copy = native_dm_copy()
        self.layout = optimization.layout
        # concat(x, p) of the last solve; the result DMs are read straight out of it
        self._xp: np.ndarray = np.zeros(nx + np_)
        self._result_views = [(label, DMView(cs.Sparsity.dense(*idx.shape), self._xp, idx.ravel(order="F")))
                              for label, idx in self.layout.outputs]
        self._x_opt: Optional[np.ndarray] = None
        self._stats: dict = {}
        self._report: Optional[BackendReport] = None
        self._status: Optional[SolveStatus] = None
        self._warned_unused: set = set()
        self._warned_non_finite: set = set()
        #: why the current parameters cannot be solved ("'goal' entry [1,0] is nan; ..."), or None
        self._non_finite_parameters: Optional[str] = None
        self._conflict_check = self._make_conflict_check()
        self._violation_check: Optional[BufferedFunction] = None
        # rows no decision can change, left out of the problem and checked at each answer (optas.bounds)
        self._fixed_rows_check = (BufferedFunction(optimization.fixed_rows_function(), inputs={1: self._p})
                                  if optimization.fixed_rows.size else None)
        self._is_setup = False
        # rows over slots filled at solve time (optas.selected_rows): this solver's state for each, and
        # the reset_parameters keys they take themselves (a point cloud by its obstacle's name)
        self._selected = [(rows, rows.new_state()) for rows in optimization.selected_rows]
        self._selected_inputs = {label: (rows, state) for rows, state in self._selected
                                 for label in rows.input_labels()}

    # -------------------------------------------------------------- problem type

    @classmethod
    def unsupported_reason(cls, opt: Optimization) -> Optional[str]:
        """Why this backend cannot take ``opt`` (``None`` when it can).

        The default compares the exact problem class with
        :attr:`accepted_problem_types` (exact, because the problem classes
        derive from one another: a ``QuadraticCostNonlinearConstraints`` *is a*
        ``QuadraticCostLinearConstraints`` in Python's eyes, but not for a QP solver).
        """
        accepted = cls.accepted_problem_types
        if accepted is None or type(opt) in accepted:
            return None
        return f"it takes {', '.join(c.__name__ for c in accepted)}"

    def _check_problem_type(self) -> None:
        reason = self.unsupported_reason(self.opt)
        if reason is None:
            return
        raise ProblemTypeError(
            f"{type(self).__name__} cannot solve this {type(self.opt).__name__} problem: {reason}. "
            f"For this problem use {_who_can_solve(self.opt)}"
        )

    # ------------------------------------------------------------------ labels

    def _write(self, target: np.ndarray, slot: Slot, key: str, value) -> None:
        """Write one label's value into its slot of ``target`` (checked for finite values by the caller)."""
        if type(value) is np.ndarray and value.dtype == np.float64:
            a = value
        elif isinstance(value, cs.DM) and slot.rows is None and self._write_dm(target, slot, value):
            return
        else:
            a = _to_array(value, key)
        m, n = slot.shape
        if slot.rows is not None and a.ndim == 2 and a.shape[0] == slot.full_rows and a.shape[1] == n:
            a = a[slot.rows, :]
        elif slot.rows is not None and a.ndim == 1 and a.size == slot.full_rows and n == 1:
            a = a[slot.rows]
        if a.shape == (m, n):
            flat = a.ravel(order="F")
        elif a.size == m * n and (a.ndim <= 1 or m == 1 or n == 1):
            flat = a.ravel()
        else:
            full = f" (or {slot.full_rows}×{n} with every joint)" if slot.rows is not None else ""
            raise ShapeError(f"{key!r}: expected shape {m}×{n}{full}, got {a.shape}")
        target[slot.start: slot.start + slot.size] = flat

    def _write_dm(self, target: np.ndarray, slot: Slot, value: cs.DM) -> bool:
        """Copy a dense ``DM`` of the slot's shape (or a vector of its size, for a vector slot) straight
        from its memory into ``target``: one native call (:func:`native_dm_copy`: a CPython extension
        function, 0.1 µs; a ctypes call, 1 µs; 1.5 µs through ctypes reads), against ~8 µs through a
        NumPy array. False (nothing written) when
        it is not such a ``DM``: the caller then converts it, and refuses a wrong shape in words."""
        if target is self._p:
            base = self._p_address
        elif target is self._x0:
            base = self._x0_address
        else:
            address_of = self._address_of(target)
            if address_of is None:
                return False
            base = address_of
        m, n = slot.shape
        if self._dm_copy is not None:
            return self._dm_copy(int(value.this), base + 8 * slot.start, m, n) == 0
        head = dense_head(value)
        if head is None:
            return False
        dm_m, dm_n, address = head
        if (dm_m != m or dm_n != n) and not (dm_m * dm_n == m * n and (dm_m == 1 or dm_n == 1)
                                             and (m == 1 or n == 1)):
            return False
        ctypes.memmove(base + 8 * slot.start, address, 8 * m * n)  # both column-major: one copy
        return True

    def _address_of(self, target: np.ndarray) -> Optional[int]:
        """The data address of a contiguous float64 ``target`` (``None`` for any other)."""
        if target.dtype != np.float64 or not target.flags.c_contiguous:
            return None
        return int(target.ctypes.data)

    def _check_non_finite(self, slot: Slot, key: str, flat: np.ndarray, parameters: bool,
                          refuse: bool = True) -> Optional[str]:
        """Refuse NaN/inf where the problem uses the value (raise, or with ``refuse=False`` return what is
        wrong in words); warn once per label where nothing uses it (``None``: the value is kept)."""
        bad = np.flatnonzero(~np.isfinite(flat))
        m = slot.shape[0]
        if parameters:
            used = self.opt.parameter_used()[slot.start + bad]
            if not used.any():
                if key not in self._warned_unused:
                    self._warned_unused.add(key)
                    k = int(bad[0])
                    warnings.warn(f"optas: parameter {key!r} entry [{k % m},{k // m}] is {flat[k]}; no expression "
                                  "of the problem uses it, so it is passed on unused", RuntimeWarning, stacklevel=4)
                return None
            bad = bad[used]
        k = int(bad[0])
        what = "parameter" if parameters else "seed"
        text = f"{key!r}: entry [{k % m},{k // m}] is {flat[k]}; a {what} the problem uses must be finite"
        if refuse:
            raise NonFiniteValueError(text)
        return text

    def reset_initial_seed(self, x0: Mapping[str, object]) -> None:
        """Set the initial guess by decision-variable label (model state names accepted); missing labels are zero."""
        self._x0[:] = 0.0
        self._write_dict(self._x0, x0, parameters=False)

    def reset_parameters(self, p: Mapping[str, object]) -> None:
        """Set the parameters by label; missing labels are zero (a point cloud's: the points its
        obstacle was made with).

        A NaN or inf in a parameter the problem uses is not an exception (the published package
        passes it on, and its scripts go on after the failed solve): it warns once per label, and
        the next :meth:`solve` fails without running, returns the seed and names the entry in
        :attr:`status`. With ``error_on_fail`` it raises
        :class:`~optas.exceptions.NonFiniteValueError` here, at the mistake.
        """
        self._p[:] = 0.0
        self._non_finite_parameters = None
        if self._selected_inputs:
            p = dict(p or {})
            for rows, state in self._selected:
                rows.reset_inputs(state)
            for label in [k for k in p if k in self._selected_inputs]:
                rows, state = self._selected_inputs[label]
                rows.set_input(state, label, p.pop(label))
        refused = self._write_dict(self._p, p, parameters=True, refuse=False)
        if refused:
            self._non_finite_parameters = "; ".join(refused)  # kept when raising: a caught error solves nothing
            if self.error_on_fail:
                raise NonFiniteValueError(self._non_finite_parameters)
            for text in refused:
                label = text.split(":")[0]
                if label not in self._warned_non_finite:  # once per label: a control loop is not flooded
                    self._warned_non_finite.add(label)
                    warnings.warn(f"optas: parameter {text}; solve() fails until it is reset", RuntimeWarning,
                                  stacklevel=2)

    def _write_dict(self, target: np.ndarray, values: Optional[Mapping[str, object]], parameters: bool,
                    refuse: bool = True) -> List[str]:
        """Write ``values`` (label → array) into the stacked ``target`` (x or p), checking every key.

        A non-finite value the problem uses raises; with ``refuse=False`` it is left zero and what is
        wrong is returned in words, one text per label (empty: all values written)."""
        refused: List[str] = []
        layout = self.layout
        written = []
        for key, value in (values or {}).items():
            slot = layout.p_slot(key) if parameters else layout.x_slot(key)
            if slot is None:
                if parameters:
                    if layout.x_slot(key) is not None:
                        raise KeyError(f"{key!r} is a decision variable; set its guess with reset_initial_seed")
                    raise unknown_name("parameter", key, layout.p)
                if layout.p_slot(key) is not None:
                    raise KeyError(f"{key!r} is a parameter; set it with reset_parameters")
                raise unknown_name("decision variable", key, list(layout.x) + list(layout.x_aliases))
            self._write(target, slot, key, value)
            written.append((key, slot))
        # One test of the whole buffer (reset_* zeroed it first): the sum is the cheap test; it can
        # overflow on finite entries, so the exact test confirms.
        if not math.isfinite(np.add.reduce(target)) and not np.isfinite(target).all():
            for key, slot in written:
                flat = target[slot.start: slot.start + slot.size]
                if not np.isfinite(flat).all():
                    bad = flat.copy()
                    flat[:] = 0.0  # as reset_* left it: a refused value is not kept
                    text = self._check_non_finite(slot, key, bad, parameters, refuse)
                    if text is None:
                        flat[:] = bad  # allowed (an unused parameter): kept
                    else:
                        refused.append(text)
        return refused

    # ------------------------------------------------------------------ results

    def solve(self) -> Dict[str, cs.DM]:
        """Solve from the current seed and parameters; return every variable and model state by label.

        After a failure the dict holds the backend's last iterate where it has one, else the seed
        (:attr:`status` says which, and what failed).
        """
        x = self._solve_once()
        nx = x.size
        self._xp[:nx] = x
        self._xp[nx:] = self._p
        # CasADi's DM constructor costs about as much as a small solve; DMView copies the values in directly.
        return {label: view() for label, view in self._result_views}

    def _solve_once(self) -> np.ndarray:
        """One solve with its verdict (:attr:`status`); the stacked ``x``, without the result dict."""
        if not self._is_setup:
            raise RuntimeError(f"{type(self).__name__}.solve() called before setup()")
        start = time.perf_counter()
        if self._status is not None:
            self._status.expire()
        self._report = None
        conflicts: list = []
        x: np.ndarray
        refused = self._non_finite_parameters
        conflict = self._conflict_check() if self._conflict_check is not None and refused is None else 0.0
        if refused is not None:  # nothing to solve: no backend ever sees the NaN
            x = self._x0.copy()
            report = BackendReport(False, None, {}, SEED, max_violation=math.inf,
                                   failure=f"non-finite parameter: {refused}; not solved")
        elif conflict > self.feasibility_tol:
            x = self._x0.copy()
            conflicts = self.opt.describe_bounds_conflicts(self._p, self.feasibility_tol)
            report = BackendReport(False, None, {}, SEED, failure=_conflict_text(conflicts, conflict))
        elif self._selected:
            x, report = self._solve_selected()
        else:
            x, report = self._solve_backend()
        violation = report.max_violation if report.max_violation is not None else self._violation(x)
        success = bool(report.converged) and violation <= self.feasibility_tol
        failure, text = None, report.status
        broken = self._measurement_breaks(x) if self._fixed_rows_check is not None and report.result != SEED else None
        if not success:
            failure, text = self._failure_words(report, violation, x)
            if broken is not None:
                text += f"; also broken by the measurement: {broken[0]}"
            self._forget_warm_start()
        elif broken is not None:  # the rest is solved: that answer is the plan, and the status says why not all
            success, failure, text = False, "broken by the measurement", rest_solved_words(broken[0])
            report = report._replace(result=REST)
        # a failure text starts with its category: "backend error: ...", "infeasible bounds: ..."
        self._status = SolveStatus(success, text, failure.split(":")[0] if failure else None, violation,
                                   time.perf_counter() - start, report.result, report.stats, report.iterations_key,
                                   conflicts, report.optimal, report.fallback)
        self._x_opt = x
        if self.error_on_fail and not success:
            message = f"{type(self).__name__} failed: {self._status.status}"
            if conflicts:
                raise InfeasibleError(message, self._status, self, conflicts=conflicts)
            if report.result == REST and broken is not None:
                raise MeasurementBrokeRowError(message, self._status, self, rows=broken[1])
            raise SolveError(message, self._status, self)
        return x

    def _measurement_breaks(self, x: np.ndarray) -> Optional[Tuple[str, List[Tuple[str, float]]]]:
        """``(words, [(row name, amount)])`` of the rows fixed by the measurement (``opt.fixed_rows``)
        that ``x`` and the current parameters break beyond the feasibility tolerance, or ``None``."""
        check = self._fixed_rows_check
        assert check is not None
        check.inputs[0][:] = x
        check._trigger()
        short, scaled = check.outputs
        bad = np.flatnonzero(scaled > self.feasibility_tol)
        if not bad.size:
            return None
        rows = [(self.opt.g_row_name(int(self.opt.fixed_rows[k])), float(short[k])) for k in bad.tolist()]
        words = ", ".join(f"{name} by {amount:.3g}" for name, amount in rows)
        return f"{words}; no decision can change {'it' if len(rows) == 1 else 'them'}", rows

    def _solve_backend(self) -> Tuple[np.ndarray, BackendReport]:
        """One call of the backend from ``self._x0`` at ``self._p``: its point and report."""
        try:
            x = np.asarray(self._solve(), dtype=float).ravel()  # a fresh array: no second copy
        except Exception as e:  # a backend that raises fails this solve, never the caller's loop
            failure = f"backend error: {type(e).__name__}: {e}"
            return self._x0.copy(), BackendReport(False, None, {}, SEED, failure=failure)
        return x, self._report if self._report is not None else self._published_report()

    def _solve_selected(self) -> Tuple[np.ndarray, BackendReport]:
        """Solve with rows over slots (:mod:`optas.selected_rows`): fill the slots at the seed, solve,
        check every term; while a term left out is broken, fill them again at the answer and solve
        again from it. The seed is the caller's again afterwards."""
        seed = self._x0.copy()
        x = seed
        try:
            for _ in range(1, MAX_ROUNDS + 1):
                for rows, state in self._selected:
                    rows.prepare(state, x, self._p)
                x, report = self._solve_backend()
                if not report.converged:
                    return x, report
                short = self._selected_shortfall(x)
                if short is None:
                    return x, report
                if not short.resolvable:
                    return x, report._replace(converged=False, result=LAST_ITERATE, failure=(
                        f"constraints violated: {short.words} (the answer holds every other row)"))
                self._x0[:] = x
            failure = (f"constraints violated: {short.words}, after {MAX_ROUNDS} solves with the terms nearest "
                       "each answer")
            return x, report._replace(converged=False, failure=failure, result=LAST_ITERATE)
        finally:
            self._x0[:] = seed

    def _selected_shortfall(self, x: np.ndarray):
        """The worst row over every term of the selected rows at ``x`` (``None``: all hold)."""
        worst = None
        for rows, state in self._selected:
            s = rows.check(state, x, self._p, self.feasibility_tol)
            # one that no solve can mend decides; else the worst
            if s is not None and (worst is None or (
                    worst.resolvable and (not s.resolvable or s.amount > worst.amount))):
                worst = s
        return worst

    def solve_batch(self, params, seeds=None, *, engine="auto", chunk_size: Optional[int] = None,
                    multistart: int = 0, progress: bool = False, seed: int = 0,
                    accept: Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]] = None):
        """Solve many problems of this kind: entry ``i`` is ``reset_parameters(params[i])``,
        ``reset_initial_seed(seeds[i])`` and :meth:`solve`, on every core or machine.

        Args:
            params: a sequence of N dicts (the keys of :meth:`reset_parameters`; missing labels are
                zero), or a dict of arrays with a leading batch axis N.
            seeds: the same for :meth:`reset_initial_seed`; ``None``: every entry starts from the
                current seed.
            engine: ``"serial"``, ``"threads"``, ``"processes"``, ``"ray"``, ``"dask"``, ``"auto"``
                (threads where the plugin is thread-safe, else processes), or an engine object of
                :mod:`optas.batch` (kept warm across calls).
            chunk_size: entries per task (default: about eight tasks per worker, at most 2048).
            multistart: rounds of re-solving failed entries from fresh seeds (deterministic per
                entry, round and ``seed``).
            progress: draw a progress bar (tqdm) on stderr.
            seed: base of the multi-start seeds.
            accept: ``(x, p) → bools``: a further test of solved entries, on the stacked answers and
                parameters of a chunk (``n×nx``, ``n×np``); an entry it rejects counts as failed (and
                is restarted). Workers call it, so it must pickle (a module-level function, or a
                ``functools.partial`` of one); within a process, one chunk at a time. E.g. "the end
                effector reached its target", where a cost-only IK may converge to a local minimum.

        Returns:
            :class:`optas.batch.BatchResult`: N result dicts in input order, with ``success``,
            ``status``, ``iterations``, ``max_violation``, ``stack(label)`` and ``stats``.
        """
        return batch_runner()(self, params, seeds, engine=engine, chunk_size=chunk_size, multistart=multistart,
                              progress=progress, seed=seed, accept=accept)

    def spec(self) -> SolverSpec:
        """A small, picklable description of this solver (the problem, the constructor's and
        ``setup``'s arguments) from which :meth:`optas.batch.SolverSpec.build` makes the same solver
        in another process; the live backend is never pickled."""
        if not self._is_setup or not hasattr(self, "_setup_call"):
            raise RuntimeError(f"{type(self).__name__}.spec() needs a solver that has been set up")
        args, kwargs = self._setup_call
        return SolverSpec(type(self), self.opt, {"error_on_fail": self.error_on_fail,
                                                 "feasibility_tol": self.feasibility_tol}, args, kwargs)

    @property
    def opt_type(self) -> type:
        """The problem's class (``QuadraticCostLinearConstraints``, ...), as in the published package."""
        return type(self.opt)

    @property
    def x0(self) -> cs.DM:
        """The stacked initial seed (nx×1 ``DM``); set it with :meth:`reset_initial_seed` (or assign a
        stacked vector)."""
        return cs.DM(self._x0)

    @x0.setter
    def x0(self, value) -> None:
        self._x0[:] = self._stacked(value, self.opt.nx, "x0")

    @property
    def p(self) -> cs.DM:
        """The stacked parameters (np×1 ``DM``); set them with :meth:`reset_parameters` (or assign a
        stacked vector)."""
        return cs.DM(self._p)

    @p.setter
    def p(self, value) -> None:
        self._p[:] = self._stacked(value, self.opt.np, "p")

    @staticmethod
    def _stacked(value, size: int, what: str) -> np.ndarray:
        a = _to_array(value, what).ravel()
        if a.size != size:
            raise ShapeError(f"{what}: expected a stacked vector of {size} entries, got {a.size}")
        return a

    @property
    def status(self) -> Optional[SolveStatus]:
        """The :class:`~optas.solvers.status.SolveStatus` of the last solve (``None`` before the first)."""
        return self._status

    def _make_conflict_check(self) -> Optional[Callable[[], float]]:
        """``() → float``: the bounds conflict at the current parameters (``None`` when it is always 0)."""
        opt = self.opt
        if opt.bounds_conflict_is_constant():
            value = float(cs.evalf(opt.bounds_conflict))
            return (lambda: value) if value > 0 else None
        check = BufferedFunction(opt.bounds_conflict_function(), inputs={0: self._p})
        out = check.outputs[0]

        def evaluate() -> float:
            check._trigger()
            return float(out[0])
        return evaluate

    def _finish_setup(self, measures_violation: bool = True) -> None:
        """End of every backend's ``setup()``: build what :meth:`solve` evaluates, so the loop builds nothing.

        Args:
            measures_violation: False for a backend whose reports carry ``max_violation``.
        """
        if measures_violation and self._violation_check is None:
            self._violation_check = BufferedFunction(self.opt.violation_function(), inputs={1: self._p})
        self._is_setup = True

    def _violation(self, x: np.ndarray) -> float:
        """The scaled bound/constraint violation at ``x`` and the current parameters."""
        if x.size != self.opt.nx:
            return math.inf
        if self._violation_check is None:  # a backend that did not call _finish_setup
            self._violation_check = BufferedFunction(self.opt.violation_function(), inputs={1: self._p})
        check = self._violation_check
        check.inputs[0][:] = x
        check._trigger()
        return float(check.outputs[0][0])

    def _published_report(self) -> BackendReport:
        """The report of a backend written for the published package: its ``self._stats`` dict."""
        stats = dict(self._stats or {})
        return BackendReport(bool(stats.get("success", False)), stats.get("return_status"), stats, SOLUTION,
                             self.iterations_key)

    def _failure_words(self, report: BackendReport, violation: float, x: np.ndarray) -> Tuple[str, str]:
        """``(failure, status text)`` of a failed solve, in words."""
        backend = report.status
        if backend is None and not callable(report.stats):
            backend = report.stats.get("return_status")
        if report.failure is not None:
            return report.failure, report.failure if backend is None else f"{report.failure} (backend: {backend})"
        if not report.converged:
            backend = backend if backend is not None else _read_status(report)
            text = f"{failure_category(backend)} (backend: {backend})"
            if report.result != SEED and violation > self.feasibility_tol and np.isfinite(violation):
                text += f"; worst at the returned point: {self._worst_row(x)}"  # which row, in words
            return failure_category(backend), text
        worst = self._worst_row(x)
        return ("constraints violated",
                f"constraints violated at the returned point: {worst} (scaled violation {violation:.3g}, "
                f"tolerance {self.feasibility_tol:g}); "
                f"backend: {backend if backend is not None else _read_status(report)}")

    def _worst_row(self, x: np.ndarray) -> str:
        """Name and values of the bound or row that ``x`` violates most (scaled), for messages."""
        opt = self.opt
        if not np.all(np.isfinite(x)):
            k = int(np.flatnonzero(~np.isfinite(x))[0])
            return f"{opt.x_entry_name(k)} is {x[k]}"
        lbx, ubx, lbg, ubg = (np.asarray(v).ravel() for v in opt.bounds_function()(self._p))
        g = np.asarray(opt.g_function()(x, self._p)).ravel() if opt.ng else np.zeros(0)
        if not np.all(np.isfinite(g)):
            k = int(np.flatnonzero(~np.isfinite(g))[0])
            return f"constraint {opt.g_row_name(k)} is {g[k]}"
        r, lo, up = np.concatenate([x, g]), np.concatenate([lbx, lbg]), np.concatenate([ubx, ubg])
        with np.errstate(invalid="ignore"):
            v = np.maximum(lo - r, r - up) / np.maximum(1.0, np.abs(r))
        k = int(np.nanargmax(v))
        name = opt.x_entry_name(k) if k < x.size else f"constraint {opt.g_row_name(k - x.size)}"
        return f"{name} = {r[k]:.10g} outside [{lo[k]:.10g}, {up[k]:.10g}]"

    def _forget_warm_start(self) -> None:  # noqa: B027  (an optional hook: most backends keep nothing)
        """Called after a failed solve: a backend drops warm-start data that came from it."""

    # ------------------------------------------------------------ the backend

    @abc.abstractmethod
    def setup(self, *args, **kwargs) -> "Solver":
        """Create the backend solver once; return ``self``."""

    @abc.abstractmethod
    def _solve(self) -> np.ndarray:
        """Solve with ``self._x0`` and ``self._p``; return the optimal stacked ``x`` as a new array
        (the caller keeps it: never an internal buffer that the next solve overwrites)."""

    #: key of the iteration count in the backend's statistics (backends name it differently)
    iterations_key: str = "iter_count"

    def stats(self) -> dict:
        """Statistics of the last solve only: the backend's own, with ``success`` (as :meth:`did_solve`),
        ``return_status`` (the backend's text on success, what failed otherwise), ``max_violation``,
        ``solve_time`` (s), ``result`` and ``failure`` (see :class:`~optas.solvers.status.SolveStatus`)."""
        return self._status.as_stats() if self._status is not None else {}

    def did_solve(self) -> bool:
        """True when the last solve converged and its answer holds every bound and constraint to
        ``feasibility_tol``."""
        return self._status is not None and self._status.success

    def number_of_iterations(self) -> int:
        """Iterations of the last solve (``-1`` when the backend does not report them)."""
        return self._status.iterations if self._status is not None else -1

    # ------------------------------------------------------------ evaluation

    def _vectors(self, x, p) -> Tuple[np.ndarray, np.ndarray]:
        def vec(value, size: int, parameters: bool) -> np.ndarray:
            if isinstance(value, dict):
                out = np.zeros(size)
                self._write_dict(out, value, parameters)
                return out
            kind = "parameter" if parameters else "decision variable"
            a = _to_array(value, kind).flatten()
            if a.size != size:
                raise ShapeError(f"expected a stacked {kind} vector of {size} entries, got {a.size}")
            return a

        return vec(x, self.opt.nx, False), vec(p if p is not None else self._p, self.opt.np, True)

    def evaluate_cost(self, x, p=None) -> cs.DM:
        """Cost at ``x`` (stacked vector or result dict) and ``p`` (vector or dict; current
        parameters by default), a 1×1 ``DM`` as the published package returns it."""
        xv, pv = self._vectors(x, p)
        return cs.DM(self.opt.f(xv, pv))

    def evaluate_cost_terms(self, x, p=None) -> "CostTerms":
        """Each cost term at ``x`` and ``p``: a list of 1×1 ``DM`` in the order the terms were added
        (as the published package returns it), also indexable by label (``terms["goal"]``)."""
        xv, pv = self._vectors(x, p)
        values = self.opt.cost_terms_function()(xv, pv)
        values = values if isinstance(values, (list, tuple)) else [values]
        return CostTerms(list(self.opt.cost_terms), [cs.DM(v) for v in values])

    def violated_constraints(self, x, p=None, tol: float = 1e-6) -> Tuple[List[ConstraintCheck], ...]:
        """Every constraint block checked at ``x`` and ``p``, as the published package reports them.

        Returns four lists — linear equalities, nonlinear equalities, linear inequalities,
        nonlinear inequalities — with one :class:`~optas.optimization.ConstraintCheck` per block
        (``label``, ``ctype``, ``diff``, ``pattern`` as published), each also holding the rows
        violated by more than ``tol`` with their amounts (``violations``; an equality is measured
        by ``|g − b|``) and ``violated``.
        """
        xv, pv = self._vectors(x, p)
        g, lb, ub = (np.asarray(v.full()).flatten() for v in self.opt.violations_function()(xv, pv))
        rows: Dict[str, List[Violation]] = {}
        i = 0
        for c in self.opt.constraints:
            found = rows.setdefault(c.label, [])
            for row in range(c.size):
                value, lo, up = g[i], lb[i], ub[i]
                amount = abs(value - lo) if c.is_equality else max(lo - value, value - up, 0.0)
                if amount > tol:
                    found.append(Violation(c.label, row, value, lo, up, amount, c.is_equality))
                i += 1
        diffs = self.opt.published_constraints_function()(xv, pv)
        diffs = diffs if isinstance(diffs, (list, tuple)) else [diffs]
        kinds = ("lin_eq", "eq", "lin_ineq", "ineq")
        containers = (self.opt.lin_eq_constraints, self.opt.eq_constraints, self.opt.lin_ineq_constraints,
                      self.opt.ineq_constraints)
        groups: Tuple[List[ConstraintCheck], ...] = ([], [], [], [])
        k = 0
        for group, ctype, container in zip(groups, kinds, containers):
            for label in container:
                diff = cs.DM(diffs[k])
                group.append(ConstraintCheck(label, ctype, diff, diff >= 0.0, rows.get(label, [])))
                k += 1
        return groups

    @staticmethod
    def interpolate(traj, T: float, **interp_args) -> Callable:
        """Interpolate the columns of ``traj`` (m×N) over ``[0, T]`` seconds; extra arguments go to
        ``scipy.interpolate.interp1d``."""
        from scipy.interpolate import interp1d

        a = _to_array(traj, "traj")
        if a.ndim == 1:
            a = a[None, :]
        t = np.linspace(0.0, float(T), a.shape[1])
        return cast(Callable, interp1d(t, a, axis=1, **interp_args))


def qp_unsupported_reason(opt: Optimization) -> Optional[str]:
    """Why ``opt`` is not a continuous QP (quadratic cost, linear constraints), or ``None`` when it is."""
    reasons = []
    if opt.has_discrete_variables:
        labels = [k for k in opt.decision_variables if opt.decision_variables.variable_is_discrete(k)]
        reasons.append(f"it has integer decision variables ({', '.join(map(repr, labels))}) and this solver is "
                       "continuous")
    if not opt.is_cost_quadratic():
        reasons.append("its cost is not quadratic in the decision variables")
    if not opt.is_constraints_linear():
        labels = [c.label for c in opt.nonlinear_rows]
        reasons.append(f"it has nonlinear constraints ({', '.join(map(repr, labels))}), which this solver cannot "
                       "take (they are never dropped)")
    return "; ".join(reasons) if reasons else None


def _who_can_solve(opt: Optimization) -> str:
    if opt.has_discrete_variables:
        linear = opt.is_constraints_linear() and opt.is_cost_quadratic()
        return ("CasADiSolver with 'bonmin' (or 'knitro' where installed)"
                + ("; for a mixed-integer QP/LP also a CasADi mixed-integer QP plugin "
                   "('gurobi'/'cplex' where installed; 'highs'/'cbc' when the cost is linear)" if linear else ""))
    if qp_unsupported_reason(opt) is None:
        return ("OSQPSolver, CVXOPTSolver, CasADiSolver with a QP plugin (qpoases, osqp, qrqp, proxqp, highs, daqp, "
                "piqp) or any NLP plugin, or ScipyMinimizeSolver")
    return ("CasADiSolver with an NLP plugin (ipopt, sqpmethod, blocksqp, fatrop, uno, ...) or ScipyMinimizeSolver "
            "(SLSQP, trust-constr, COBYLA or COBYQA when it has constraints)")


def _read_status(report: BackendReport) -> str:
    stats = report.stats() if callable(report.stats) else report.stats
    return str(stats.get("return_status", stats.get("status", stats.get("message", "unknown status"))))


def _conflict_text(conflicts: list, amount: float) -> str:
    if not conflicts:  # the measure and the description disagree only through round-off
        return f"infeasible bounds (scaled conflict {amount:.3g})"
    shown = "; ".join(str(c) for c in conflicts[:_CONFLICTS_SHOWN])
    more = len(conflicts) - _CONFLICTS_SHOWN
    return f"infeasible bounds: {shown}" + (f" (and {more} more)" if more > 0 else "")


class CostTerms(list):
    """Cost terms: a list of 1×1 ``DM`` in the order they were added, also indexable by label."""

    def __init__(self, labels: List[str], values: List[cs.DM]):
        super().__init__(values)
        self.labels = list(labels)

    def __getitem__(self, key):
        if isinstance(key, str):
            if key not in self.labels:
                raise unknown_name("cost term", key, self.labels)
            return list.__getitem__(self, self.labels.index(key))
        return list.__getitem__(self, key)

    def as_dict(self) -> Dict[str, float]:
        """``{label: value}`` as floats."""
        return {label: float(v) for label, v in zip(self.labels, self)}

