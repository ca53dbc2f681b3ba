"""What one solve did: the status every backend fills and every solver reports.

A backend's ``_solve()`` leaves a :class:`BackendReport` (did the backend
converge, its own words, its statistics, what it returned); the solver base
then measures the returned point against the bounds and constraints and makes
the :class:`SolveStatus` that :meth:`Solver.status`, :meth:`Solver.stats`,
:meth:`Solver.did_solve` and :meth:`Solver.number_of_iterations` read. Solved
means: the backend converged **and** the point holds its constraints (a real-time
iteration that took all its steps counts as the backend's answer, not as converged:
:attr:`SolveStatus.converged` tells the two apart).
"""

from __future__ import annotations

from typing import Callable, Dict, Mapping, NamedTuple, Optional, Sequence, Tuple, Union

#: what ``solve()`` returned; REST: the solution of every row a decision can change, while a row
#: fixed by the measurement is broken (:meth:`Solver._measurement_breaks`)
SOLUTION, LAST_ITERATE, SEED, REST = "solution", "last iterate", "seed", "solution of the rest"

#: failure categories, from a backend's own status text (lower case, first match wins)
_CATEGORIES: Tuple[Tuple[Tuple[str, ...], str], ...] = (
    (("stopped without a status",), "backend error"),  # casadi_options.plugin_stats; before "max_iter"
    (("max_iter", "maximum_iterations", "maximum iterations", "max iter", "iteration limit", "maxiter",
      "max_iter_reached", "iterations exceeded", "maximum number of iterations"), "maximum iterations"),
    (("cputime", "walltime", "time limit", "time_limit", "timeout"), "time limit"),
    (("infeasib", "primal_infeasible", "dual infeasible", "unbounded"), "infeasible"),
    (("invalid_number", "nan", "non-finite", "not finite"), "numerical error"),
)


def failure_category(backend_status: str) -> str:
    """A word for what a backend's failure text means (``"maximum iterations"``, ``"infeasible"``, ...)."""
    text = str(backend_status).lower()
    for patterns, category in _CATEGORIES:
        if any(p in text for p in patterns):
            return category
    return "not converged"


def rest_solved_words(broken: str) -> str:
    """The status of a solve whose answer holds every row it can change while rows fixed by the
    measurement are broken (``broken``: the rows and amounts in words)."""
    return f"broken by the measurement: {broken}; the plan solves the rest"


def real_time_words(steps: int, how: str) -> str:
    """The status of a real-time iteration that took its ``steps`` SQP steps without converging;
    ``how``: what ran it, or the backend's own words."""
    return f"real-time iteration: {steps} SQP step{'s' if steps > 1 else ''}, not converged ({how})"


class Attempt(NamedTuple):
    """One plugin's go at a solve that fell back (:attr:`SolveStatus.fallback`).

    Attributes:
        plugin: the CasADi plugin.
        seconds: wall time it took, s (a fall-back plugin's first go includes setting it up).
        status: what it said: its status text when it solved, else what failed, in words.
        solved: its answer holds every bound and constraint (the solve's answer is then its).
        start: where it started: ``"seed"`` (the caller's) or ``"last iterate"`` (of the plugin before it).
    """

    plugin: str
    seconds: float
    status: str
    solved: bool
    start: str = "seed"


class BackendReport(NamedTuple):
    """What a backend's ``_solve()`` says about the solve it just ran.

    Attributes:
        converged: the backend reports success.
        status: its own status text (``"Solve_Succeeded"``), or what went wrong in words; ``None``
            to read ``return_status`` from ``stats`` when first asked.
        stats: its statistics: a dict, or a function that returns them (read on demand, so that a
            control loop pays nothing for statistics it never reads).
        result: what ``_solve()`` returned: :data:`SOLUTION` (or the last iterate of a failed
            solve, :data:`LAST_ITERATE`), or :data:`SEED` when the backend gave no point.
        iterations_key: key of the iteration count in ``stats``.
        max_violation: the scaled violation at the returned point when the backend measured it
            (the fast path does, natively); ``None`` lets the solver measure it.
        failure: what failed, in words starting with its category (``"backend error: ..."``), when
            ``converged`` is False and the backend knows better than its status text.
        optimal: the answer is the backend's converged optimum; False for a real-time iteration that
            took all its steps (``converged`` is then True: the answer counts when it holds its
            constraints, and the status says that it did not converge).
        fallback: every plugin's :class:`Attempt` when the first one's answer did not hold and others
            solved again (``setup(..., rescue=...)``); empty otherwise.
    """

    converged: bool
    status: Optional[str]
    stats: Union[Mapping, Callable[[], Mapping]]
    result: str = SOLUTION
    iterations_key: str = "iter_count"
    max_violation: Optional[float] = None
    failure: Optional[str] = None
    optimal: bool = True
    fallback: Tuple[Attempt, ...] = ()


class SolveStatus:
    """The outcome of one ``solve()``. Read it with :attr:`Solver.status`.

    Attributes:
        success: the backend converged (or, with real-time iterations, took all its steps) and the
            returned point holds every bound and constraint within the solver's ``feasibility_tol``
            (:attr:`max_violation`).
        status: on success the backend's status text; on failure what failed, in words
            (``"infeasible bounds: pm/dy/x[0,0] fixed at 1.2 by fix_configuration ...``,
            ``"maximum iterations (backend: Maximum_Iterations_Exceeded)"``, ``"backend error: ..."``).
        failure: the failure's category (``None`` on success): ``"infeasible bounds"``,
            ``"infeasible"``, ``"maximum iterations"``, ``"time limit"``, ``"numerical error"``,
            ``"constraints violated"``, ``"backend error"`` or ``"not converged"``.
        iterations: iterations the backend took (``-1`` when it does not say).
        max_violation: the largest bound or constraint violation at the returned point, each
            row's divided by ``max(1, |row value|)``; ``inf`` when the point holds NaN or inf.
        solve_time: wall time of ``solve()``, seconds.
        result: what ``solve()`` returned: ``"solution"``, ``"last iterate"`` (the backend's
            final point of a failed solve) or ``"seed"`` (the backend gave none).
        backend_stats: the backend's own statistics (a dict).
        conflicts: for ``"infeasible bounds"``, the :class:`~optas.bounds.BoundConflict` records.
        converged: solved, and the backend converged to an optimum (a real-time iteration that took
            all its steps is solved when it holds its constraints, but did not converge).
        fallback: when the first plugin's answer did not hold and its fall-back chain solved again
            (``setup(..., rescue=...)``, ``setup("auto")``): each plugin's :class:`Attempt`, in turn,
            the first plugin's first; empty when the first plugin's answer held (or no chain ran).

    The backend's statistics (and, on the control-loop fast path, the iteration count and
    the status text of a success) are read from the backend when first asked for, until the
    next solve replaces them; a status kept past the next solve keeps what was read by then.
    """

    __slots__ = ("success", "converged", "failure", "max_violation", "solve_time", "result", "conflicts", "fallback",
                 "_status", "_stats", "_source", "_iterations_key")

    def __init__(self, success: bool, status: Optional[str], failure: Optional[str], max_violation: float,
                 solve_time: float, result: str, stats: Union[Mapping, Callable[[], Mapping]],
                 iterations_key: str = "iter_count", conflicts: Sequence = (), optimal: bool = True,
                 fallback: Tuple[Attempt, ...] = ()):
        self.success = bool(success)
        self.converged = self.success and bool(optimal)
        self.failure = failure
        self.max_violation = float(max_violation)
        self.solve_time = float(solve_time)
        self.result = result
        self.conflicts = tuple(conflicts)
        self.fallback = tuple(fallback)
        self._status = status
        self._iterations_key = iterations_key
        self._stats: Optional[Dict]
        self._source: Optional[Callable[[], Mapping]]
        if callable(stats):
            self._stats, self._source = None, stats
        else:
            self._stats, self._source = dict(stats), None

    @property
    def backend_stats(self) -> Dict:
        """The backend's own statistics of this solve."""
        if self._stats is None:
            source, self._source = self._source, None
            self._stats = dict(source()) if source is not None else {}
        return self._stats

    @property
    def status(self) -> str:
        """The backend's status text on success; what failed, in words, otherwise."""
        if self._status is None:
            self._status = str(self.backend_stats.get("return_status", "solved" if self.success else "failed"))
        return self._status

    @property
    def iterations(self) -> int:
        """Iterations the backend took; ``-1`` when it does not report them."""
        it = self.backend_stats.get(self._iterations_key)
        try:
            return int(it) if it is not None and int(it) >= 0 else -1
        except (TypeError, ValueError):
            return -1

    def status_if_read(self, default: str = "solved") -> str:
        """:attr:`status` when it is known without reading the backend's statistics, else ``default``."""
        if self._status is None and self._stats is None:
            return default
        return self.status

    def iterations_if_read(self) -> int:
        """:attr:`iterations` when the backend's statistics are already at hand, else ``-1`` without
        reading them (on the fast path they are read on demand, at about 60 µs)."""
        return self.iterations if self._stats is not None else -1

    def expire(self) -> None:
        """Stop reading from the backend: its statistics are about to be overwritten by the next solve."""
        if self._stats is None:
            self._source = None
            self._stats = {}

    def as_stats(self) -> Dict:
        """The published ``stats()`` dict: the backend's statistics with ``success`` and ``return_status``
        (the backend's text on success, what failed otherwise), plus ``converged``, ``max_violation``,
        ``solve_time``, ``result``, ``failure`` and ``fallback`` (:attr:`fallback`)."""
        out = dict(self.backend_stats)
        out.update(success=self.success, converged=self.converged, return_status=self.status,
                   max_violation=self.max_violation, solve_time=self.solve_time, result=self.result,
                   failure=self.failure, fallback=self.fallback)
        return out

    def __repr__(self) -> str:
        it = self.backend_stats.get(self._iterations_key) if self._stats is not None else None
        return (f"SolveStatus(success={self.success}, status={self.status!r}, "
                f"iterations={it if it is not None else '?'}, "
                f"max_violation={self.max_violation:.3g}, solve_time={self.solve_time:.3g} s, result={self.result!r})")
