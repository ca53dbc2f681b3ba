"""One battery of problems, every solver that can take each one, the known optimum.

References are analytic (KKT conditions worked by hand, noted beside each
problem), never numbers a solver printed. Every installed CasADi plugin of the
lists below is exercised; the lists themselves come from CasADi, so a plugin
that is missing here simply does not appear (the commercial ones).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict

import numpy as np
import pytest

import optas
from optas.exceptions import ProblemTypeError, SolverNotAvailableError
from optas.solvers.casadi_solver import available_plugins

# ----------------------------------------------------------------------------- problems


@dataclass
class Case:
    build: Callable[[], object]
    params: Dict[str, object]
    seed: Dict[str, object]
    x: np.ndarray  # the known optimum (stacked x)
    f: float  # the known optimal cost
    kind: str  # "qp" (quadratic cost, linear/no constraints), "lp", "nlp", "milp", "miqp"
    constrained: bool  # general constraint rows
    bounded: bool = False  # variable bounds
    convex: bool = True


def unconstrained_qp():
    # f = (x - c)ᵀ Q (x - c) + 3, Q ≻ 0  →  x* = c, f* = 3
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 3)
    c = b.add_parameter("c", 3)
    Q = optas.DM([[4, 1, 0], [1, 3, 0.5], [0, 0.5, 2]])
    b.add_cost_term("quad", (x - c).T @ Q @ (x - c))
    b.add_cost_term("const", optas.DM(3.0))
    return b.build()


def qp_eq_ineq():
    # min ‖x − c‖², c = (2, 1, 0), s.t. Σx = 1, x0 − x1 ≤ 0.2, x2 ≥ 0.1, −5 ≤ x0 + 2x1 ≤ 5, x0 ≤ 10.
    # Active: the equality, x0 − x1 ≤ 0.2 and x2 ≥ 0.1 → x* = (0.55, 0.35, 0.1); multipliers λ = 2.1,
    # μ = 0.8 ≥ 0, ν = 2.3 ≥ 0; f* = 1.45² + 0.65² + 0.1² = 2.535.
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 3)
    c = b.add_parameter("c", 3)
    b.add_cost_term("dist", optas.sumsqr(x - c))
    b.add_equality_constraint("sum", x[0] + x[1] + x[2], 1.0)
    b.add_leq_inequality_constraint("diff", x[0] - x[1], 0.2)
    b.add_bound_inequality_constraint("two_sided", -5.0, x[0] + 2 * x[1], 5.0)
    b.add_geq_inequality_constraint("x2_lo", x[2], 0.1)
    b.add_leq_inequality_constraint("x0_hi", x[0], 10.0)
    return b.build()


def lp():
    # min −x0 − 2x1 s.t. x0 + x1 ≤ 4, x0 + 3x1 ≤ 6, 0 ≤ x ≤ 10: vertex (3, 1), f* = −5
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("lin", -x[0] - 2 * x[1])
    b.add_leq_inequality_constraint("a", x[0] + x[1], 4.0)
    b.add_leq_inequality_constraint("b", x[0] + 3 * x[1], 6.0)
    b.add_bound_inequality_constraint("box", 0.0, x, 10.0)
    return b.build()


def rosenbrock():
    # (a − x)² + b (y − x²)², optimum (a, a²), f* = 0
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    a, bb = b.add_parameter("a"), b.add_parameter("b")
    b.add_cost_term("rosen", (a - x[0]) ** 2 + bb * (x[1] - x[0] ** 2) ** 2)
    return b.build()


def bounded_rosenbrock():
    # Rosenbrock (a=1, b=100) with x0 ≤ 0.5: y = x² and (1 − x)² decreasing → (0.5, 0.25), f* = 0.25
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("rosen", (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2)
    b.add_leq_inequality_constraint("x0_hi", x[0], 0.5)
    return b.build()


def booth():
    # (x + 2y − c0)² + (2x + y − c1)², c = (7, 5): optimum (1, 3), f* = 0
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    c = b.add_parameter("c", 2)
    b.add_cost_term("booth", (x[0] + 2 * x[1] - c[0]) ** 2 + (2 * x[0] + x[1] - c[1]) ** 2)
    return b.build()


def nlp_circle():
    # min ((x0 − 2)² + (x1 − 2)²)² s.t. x0² + x1² ≤ r², r² = 2: the projection (1, 1), f* = 4
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    r2 = b.add_parameter("r2")
    b.add_cost_term("dist4", ((x[0] - 2) ** 2 + (x[1] - 2) ** 2) ** 2)
    b.add_leq_inequality_constraint("disc", x[0] ** 2 + x[1] ** 2, r2)
    return b.build()


def nlp_sphere_eq():
    # min x0 + x1 s.t. x0² + x1² = 2 (a nonlinear equality): (−1, −1), f* = −2
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("lin", x[0] + x[1])
    b.add_equality_constraint("circle", x[0] ** 2 + x[1] ** 2, 2.0)
    return b.build()


def miqp():
    # integer x, min (x0 − 1.4)² + (x1 − 2.6)² s.t. x0 + x1 ≤ 3.5: (1, 2) with f* = 0.52
    # (neighbours: (1, 3) infeasible, (0, 3) 2.12, (2, 1) 2.92)
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2, is_discrete=True)
    b.add_cost_term("dist", (x[0] - 1.4) ** 2 + (x[1] - 2.6) ** 2)
    b.add_leq_inequality_constraint("sum", x[0] + x[1], 3.5)
    b.add_bound_inequality_constraint("box", -10, x, 10)
    return b.build()


def milp():
    # integer x, min −2x0 − 3x1 s.t. x0 + x1 ≤ 3.5, x0 + 3x1 ≤ 6.5, 0 ≤ x ≤ 10: (2, 1), f* = −7
    # (LP relaxation (2, 1.5) with −8.5, so branching is needed)
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2, is_discrete=True)
    b.add_cost_term("c", -2 * x[0] - 3 * x[1])
    b.add_leq_inequality_constraint("a", x[0] + x[1], 3.5)
    b.add_leq_inequality_constraint("b", x[0] + 3 * x[1], 6.5)
    b.add_bound_inequality_constraint("box", 0, x, 10)
    return b.build()


CASES = {
    "unconstrained_qp": Case(unconstrained_qp, {"c": [1.0, -2.0, 0.5]}, {}, np.array([1.0, -2.0, 0.5]), 3.0,
                             "qp", False),
    "qp_eq_ineq": Case(qp_eq_ineq, {"c": [2.0, 1.0, 0.0]}, {}, np.array([0.55, 0.35, 0.1]), 2.535, "qp", True,
                       bounded=True),
    "lp": Case(lp, {}, {"x": [1.0, 1.0]}, np.array([3.0, 1.0]), -5.0, "lp", True, bounded=True),
    "rosenbrock": Case(rosenbrock, {"a": 1.5, "b": 20.0}, {"x": [1.0, 1.0]}, np.array([1.5, 2.25]), 0.0, "nlp",
                       False, convex=False),
    "bounded_rosenbrock": Case(bounded_rosenbrock, {}, {"x": [0.0, 0.0]}, np.array([0.5, 0.25]), 0.25, "nlp",
                               False, bounded=True, convex=False),
    "booth": Case(booth, {"c": [7.0, 5.0]}, {}, np.array([1.0, 3.0]), 0.0, "qp", False),
    "nlp_circle": Case(nlp_circle, {"r2": 2.0}, {"x": [1.2, 0.9]}, np.array([1.0, 1.0]), 4.0, "nlp", True),
    "nlp_sphere_eq": Case(nlp_sphere_eq, {}, {"x": [-0.5, -1.5]}, np.array([-1.0, -1.0]), -2.0, "nlp", True,
                          convex=False),
    "miqp": Case(miqp, {}, {}, np.array([1.0, 2.0]), 0.52, "miqp", True, bounded=True),
    "milp": Case(milp, {}, {}, np.array([2.0, 1.0]), -7.0, "milp", True, bounded=True),
}

# ----------------------------------------------------------------------------- solvers

QUIET = {
    "ipopt": {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10},
    # exact-Hessian SQP on a linear cost starts with a zero Hessian (an unbounded QP): use BFGS
    "sqpmethod": {"hessian_approximation": "limited-memory", "print_header": False, "print_iteration": False,
                  "print_status": False, "print_time": False,
                  "qpsol_options": {"print_problem": False}},
    "bonmin": {"print_time": False, "bonmin.print_level": 0},
    "fatrop": {"fatrop.print_level": 0},
    "uno": {},
    "blocksqp": {"print_header": False, "print_iteration": False, "print_time": False},
    "qpoases": {"printLevel": "none"},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True}},
    "highs": {},
}

# NLP plugins run on every continuous problem; feasiblesqpmethod needs a feasible seed (not our battery's case),
# scpgen/qrsqp need a QP with a special structure: left out and named here rather than skipped.
NLP_BATTERY = [n for n in ("ipopt", "sqpmethod", "blocksqp", "fatrop", "bonmin", "uno", "sleqp", "alpaqa",
                           "knitro", "snopt", "worhp") if n in available_plugins()["nlp"]]
QP_BATTERY = [n for n in ("qpoases", "osqp", "qrqp", "proxqp", "highs", "daqp", "piqp", "ipqp", "hpipm", "gurobi",
                        "cplex")
              if n in available_plugins()["qp"]]
LP_BATTERY = [n for n in ("clp", "cbc") if n in available_plugins()["qp"]]
MILP_QP = [n for n in ("highs", "cbc", "gurobi", "cplex") if n in available_plugins()["qp"]]
MIQP_QP = [n for n in ("gurobi", "cplex") if n in available_plugins()["qp"]]
SCIPY_METHODS = ("Nelder-Mead", "Powell", "CG", "BFGS", "Newton-CG", "L-BFGS-B", "TNC", "COBYLA", "COBYQA",
                 "SLSQP", "trust-constr", "dogleg", "trust-ncg", "trust-exact", "trust-krylov")
SCIPY_CONSTRAINED = ("SLSQP", "trust-constr", "COBYLA", "COBYQA")
SCIPY_BOUNDED = ("Nelder-Mead", "L-BFGS-B", "TNC", "SLSQP", "Powell", "trust-constr", "COBYLA", "COBYQA")
DERIVATIVE_FREE = ("Nelder-Mead", "Powell", "COBYLA", "COBYQA")


@dataclass
class SolverSpec:
    make: Callable[[object], object]
    accepts: Callable[[Case], bool]
    tol: float = 1e-5


def _casadi(name: str):
    return lambda opt: optas.CasADiSolver(opt).setup(name, dict(QUIET.get(name, {})))


def _scipy(method: str):
    options = {"maxiter": 20000} if method in DERIVATIVE_FREE + ("trust-constr",) else {"maxiter": 2000}
    if method == "TNC":
        options = {"maxfun": 2000}
    if method in ("Nelder-Mead",):
        options.update(xatol=1e-10, fatol=1e-14)
    tol = 1e-10 if method not in ("COBYLA", "COBYQA") else 1e-9
    return lambda opt: optas.ScipyMinimizeSolver(opt).setup(method, tol=tol, options=options)


def _scipy_accepts(method: str) -> Callable[[Case], bool]:
    def accepts(case: Case) -> bool:
        if case.kind in ("milp", "miqp"):
            return False
        if case.constrained and method not in SCIPY_CONSTRAINED:
            return False
        if case.bounded and method not in SCIPY_BOUNDED:
            return False
        if method == "dogleg" and not case.convex:  # dogleg needs a positive-definite Hessian
            return False
        if method == "COBYLA" and not case.convex:  # a linear-model method; the nonconvex cases are beyond it
            return False
        return True
    return accepts


def _qp_like(case: Case) -> bool:
    return case.kind in ("qp", "lp")


SOLVERS: Dict[str, SolverSpec] = {}
for _n in NLP_BATTERY:
    if _n == "bonmin":
        accepts = lambda case: True  # noqa: E731
    elif _n == "sleqp":
        # sleqp takes 5-20 s of wall time in its LP layer when there are no constraint rows (2 iterations,
        # correct answer): run it on the constrained cases only, to keep this file fast
        accepts = lambda case: case.kind in ("qp", "lp", "nlp") and case.constrained  # noqa: E731
    else:
        accepts = lambda case: case.kind in ("qp", "lp", "nlp")  # noqa: E731
    SOLVERS[f"casadi-{_n}"] = SolverSpec(_casadi(_n), accepts, tol=1e-3 if _n == "alpaqa" else 1e-5)
for _n in QP_BATTERY:
    # proxqp reports every LP (zero Hessian) primal infeasible: a limitation of the plugin, so LPs go elsewhere
    SOLVERS[f"casadi-{_n}"] = SolverSpec(
        _casadi(_n), lambda case, _n=_n: (_qp_like(case) and not (_n == "proxqp" and case.kind == "lp"))
        or (case.kind == "milp" and _n in MILP_QP) or (case.kind == "miqp" and _n in MIQP_QP))
for _n in LP_BATTERY:
    SOLVERS[f"casadi-{_n}"] = SolverSpec(
        _casadi(_n), lambda case, _n=_n: case.kind == "lp" or (case.kind == "milp" and _n in MILP_QP))
SOLVERS["osqp"] = SolverSpec(lambda opt: optas.OSQPSolver(opt).setup(), _qp_like)
SOLVERS["cvxopt"] = SolverSpec(lambda opt: optas.CVXOPTSolver(opt).setup(), _qp_like)
for _m in SCIPY_METHODS:
    SOLVERS[f"scipy-{_m}"] = SolverSpec(_scipy(_m), _scipy_accepts(_m), tol=1e-3 if _m in DERIVATIVE_FREE else 1e-5)

PAIRS = [(c, s) for c in CASES for s in SOLVERS if SOLVERS[s].accepts(CASES[c])]


def _solve(case: Case, solver):
    solver.reset_initial_seed(case.seed)
    solver.reset_parameters(case.params)
    return solver.solve()


@pytest.mark.parametrize("case_name,solver_name", PAIRS, ids=[f"{c}-{s}" for c, s in PAIRS])
def test_battery_reaches_known_optimum(case_name: str, solver_name: str):
    case, spec = CASES[case_name], SOLVERS[solver_name]
    opt = case.build()
    solver = spec.make(opt)
    out = _solve(case, solver)
    assert solver.did_solve(), f"{solver_name} on {case_name}: {solver.stats().get('return_status')}"
    x = np.asarray(out["x"]).flatten()
    np.testing.assert_allclose(x, case.x, atol=spec.tol * 10, rtol=0)
    assert abs(solver.evaluate_cost(out) - case.f) < spec.tol * 10
    # the solution is feasible by the problem's own report
    checks = solver.violated_constraints(out, tol=1e-4 if spec.tol < 1e-4 else 1e-3)
    assert not any(c.violated for group in checks for c in group)


def test_battery_covers_every_installed_plugin():
    """The battery is not a subset picked to pass: each installed plugin of the issue's lists is in it."""
    wanted_nlp = {"ipopt", "sqpmethod", "blocksqp", "fatrop", "bonmin", "uno"}
    wanted_qp = {"qpoases", "osqp", "qrqp", "proxqp", "highs", "daqp", "piqp", "hpipm"}
    assert wanted_nlp <= set(NLP_BATTERY)
    assert wanted_qp <= set(QP_BATTERY)
    for case_name, case in CASES.items():
        takers = [s for s in SOLVERS if SOLVERS[s].accepts(case)]
        # a mixed-integer QP has only bonmin here (gurobi/cplex are commercial); its reference is analytic
        assert len(takers) >= (1 if case.kind == "miqp" and not MIQP_QP else 2), f"{case_name}: {takers}"
    assert {s for _, s in PAIRS} == set(SOLVERS)


@pytest.mark.parametrize("case_name", [c for c in CASES if CASES[c].kind in ("qp", "lp", "nlp")])
def test_solvers_agree_with_each_other(case_name: str):
    """Independent of the analytic optimum: IPOPT's answer and every gradient-based answer coincide."""
    case = CASES[case_name]
    opt = case.build()
    ref = np.asarray(_solve(case, _casadi("ipopt")(opt))["x"]).flatten()
    for name in ("casadi-sqpmethod", "scipy-SLSQP", "scipy-trust-constr", "osqp", "cvxopt", "casadi-qpoases"):
        spec = SOLVERS.get(name)
        if spec is None or not spec.accepts(case):
            continue
        x = np.asarray(_solve(case, spec.make(opt))["x"]).flatten()
        np.testing.assert_allclose(x, ref, atol=1e-4, err_msg=name)


# ----------------------------------------------------------------------------- problem-type errors


@pytest.mark.parametrize("cls", [optas.OSQPSolver, optas.CVXOPTSolver])
@pytest.mark.parametrize("case_name", ["nlp_circle", "rosenbrock", "miqp"])
def test_qp_solvers_refuse_other_problem_types(cls, case_name):
    opt = CASES[case_name].build()
    with pytest.raises(ProblemTypeError) as e:
        cls(opt)
    msg = str(e.value)
    assert type(opt).__name__ in msg and cls.__name__ in msg
    assert "CasADiSolver" in msg  # names who can
    if case_name == "nlp_circle":
        assert "'disc'" in msg  # never a silent drop: the nonlinear constraint is named


def test_qp_plugin_refuses_nlp_and_integer_qp():
    with pytest.raises(ProblemTypeError, match="ipopt"):
        optas.CasADiSolver(CASES["nlp_circle"].build()).setup("qpoases")
    with pytest.raises(ProblemTypeError, match="bonmin"):
        optas.CasADiSolver(CASES["miqp"].build()).setup("highs")  # HiGHS: integers only with a linear cost
    with pytest.raises(ProblemTypeError, match="bonmin"):
        optas.CasADiSolver(CASES["milp"].build()).setup("ipopt")
    with pytest.raises(ProblemTypeError, match="linear programs only"):
        optas.CasADiSolver(CASES["qp_eq_ineq"].build()).setup("clp")


def test_missing_plugin_is_a_clear_error():
    opt = CASES["rosenbrock"].build()
    for name in ("knitro", "snopt", "worhp"):
        if name in available_plugins()["nlp"]:
            continue
        with pytest.raises(SolverNotAvailableError, match=f"{name}.*not installed"):
            optas.CasADiSolver(opt).setup(name)
    with pytest.raises(SolverNotAvailableError, match="unknown CasADi solver 'no_such_solver'.*ipopt"):
        optas.CasADiSolver(opt).setup("no_such_solver")


@pytest.mark.parametrize("method", ["BFGS", "CG", "Nelder-Mead", "L-BFGS-B", "trust-exact"])
def test_scipy_method_without_constraints_refuses_constrained_problem(method):
    with pytest.raises(ProblemTypeError) as e:
        optas.ScipyMinimizeSolver(CASES["nlp_circle"].build()).setup(method)
    for m in ("SLSQP", "trust-constr", "COBYLA"):
        assert m in str(e.value)


@pytest.mark.parametrize("method", ["BFGS", "CG", "Newton-CG", "trust-ncg"])
def test_scipy_method_without_bounds_refuses_bounds(method):
    with pytest.raises(ProblemTypeError, match="L-BFGS-B"):
        optas.ScipyMinimizeSolver(CASES["bounded_rosenbrock"].build()).setup(method)


def test_scipy_unknown_method_and_integer_problem():
    with pytest.raises(ValueError, match="unknown scipy.optimize.minimize method 'bogus'"):
        optas.ScipyMinimizeSolver(CASES["rosenbrock"].build()).setup("bogus")
    with pytest.raises(ProblemTypeError, match="bonmin"):
        optas.ScipyMinimizeSolver(CASES["miqp"].build())


def test_scipy_method_names_are_case_insensitive():
    s = optas.ScipyMinimizeSolver(CASES["booth"].build()).setup("slsqp")
    s.reset_parameters({"c": [7, 5]})
    np.testing.assert_allclose(np.asarray(s.solve()["x"]).flatten(), [1, 3], atol=1e-5)


def test_silencing_a_plugin_banner_in_two_threads_at_once_leaves_stdout_working(capfd):
    """Solvers built in two threads at once (the Dask engine's workers of several threads) each
    silence the plugins' banners; both redirections are process-wide, so they take turns."""
    import sys
    import threading
    import time

    from optas.solvers.casadi_options import native_stdout_silenced

    before = sys.stdout

    def silence():
        for _ in range(20):
            with native_stdout_silenced():
                print("hidden")
                time.sleep(0.001)  # overlap the other thread's block

    threads = [threading.Thread(target=silence) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sys.stdout is before
    print("shown")
    out = capfd.readouterr().out
    assert "shown" in out and "hidden" not in out


# ----------------------------------------------------------------------------- fatrop's own options


def _plan(T: int = 60) -> optas.Optimization:
    """A point-mass plan of ``T`` steps in step order with a quartic cost (an NLP: fatrop's kind of problem)."""
    b = optas.OptimizationBuilder(T=T, tasks=optas.TaskModel("pm", 2, time_derivs=[0, 1]))
    b.integrate_model_states("pm", 1, dt=0.1)
    b.initial_configuration("pm", [0.0, 0.0])
    b.add_cost_term("goal", optas.sumsqr(b.get_model_states("pm")[:, -1] - np.array([1.0, 0.5])))
    b.add_cost_term("quartic", 1e-2 * optas.sum1(optas.sum2(b.get_model_states("pm") ** 4)))
    b.add_cost_term("effort", 1e-2 * optas.sumsqr(b.get_model_states("pm", 1)))
    return b.build()


@pytest.mark.parametrize("given", [{"fatrop": {"mu_linear_decrease_factr": 0.1}},
                                   {"fatrop.mu_linear_decrease_factr": 0.1}])
def test_an_option_fatrop_does_not_have_is_refused_at_setup_with_the_nearest_names(given):
    # CasADi hands fatrop its options at the first solve, which then fails; under "auto" IPOPT then
    # solved every cycle instead, the option never applied and the words lost ("unknown status")
    from optas.exceptions import UnknownOptionError

    for plugin in ("fatrop", "auto"):
        with pytest.raises(UnknownOptionError, match="fatrop has no option 'mu_linear_decrease_factr'.*"
                                                     "'mu_linear_decrease_factor'"):
            optas.CasADiSolver(_plan(200)).setup(plugin, given)  # auto: fatrop above 600 variables
    solver = optas.CasADiSolver(_plan()).setup("fatrop", {"fatrop": {"mu_linear_decrease_factor": 0.1}})
    solver.solve()
    assert solver.did_solve(), solver.status


def test_every_fatrop_option_optas_suggests_is_one_fatrop_has():
    import ctypes
    from pathlib import Path

    import casadi

    from optas.solvers.casadi_options import FATROP_OPTIONS

    lib = ctypes.CDLL(str(Path(casadi.__file__).parent / "libfatrop.so"))
    kind = lib.fatrop_ocp_c_option_type
    kind.argtypes, kind.restype = [ctypes.c_char_p], ctypes.c_int
    assert all(kind(name.encode()) >= 0 for name in FATROP_OPTIONS)
    assert kind(b"no_such_option") == -1


def test_a_rescue_after_a_backend_error_keeps_the_first_plugins_words():
    from optas.solvers.casadi_solver import _words
    from optas.solvers.status import SEED, BackendReport

    report = BackendReport(False, None, {}, SEED, failure="backend error: fatrop could not start")
    assert _words(report) == "backend error: fatrop could not start"


def test_hpipm_says_in_words_why_it_stopped():
    # CasADi reports HPIPM's status as its number (1): the words come from HPIPM's hpipm_status enum
    case = CASES["qp_eq_ineq"]
    solver = optas.CasADiSolver(case.build()).setup("hpipm", {"hpipm": {"iter_max": 1}})
    _solve(case, solver)
    assert not solver.did_solve()
    status = solver.status.status
    assert status.startswith("maximum iterations (backend: maximum iterations reached (1))"), solver.status
    # and which row the returned point breaks, in words
    assert "worst at the returned point: constraint sum[0]" in solver.status.status


def test_hpipm_with_optas_defaults_gives_the_multipliers_of_the_dynamics_rows():
    # HPIPM's "speed_abs" mode (optas's default) leaves them at zero unless asked: 0 instead of 0.875
    # and -0.25 on this QP; qrqp's active set gives the reference
    import casadi as cs

    from optas.solvers.casadi_options import plugin_options

    # steps x0 u0 | x1 u1 | x2 u2: x0 = 1 (bounds), x[k+1] = x[k] + u[k], x2 + u2 <= 0.5
    H = cs.sparsify(cs.DM.eye(6) * 2)
    g = cs.DM([0, 0, 0, 0, -2.0, 0])
    A = cs.sparsify(cs.DM([[1, 1, -1, 0, 0, 0], [0, 0, 1, 1, -1, 0], [0, 0, 0, 0, 1, 1]]))
    data = dict(h=H, g=g, a=A, lba=[0, 0, -10], uba=[0, 0, 0.5], lbx=[1, -10, -10, -10, -10, -10],
                ubx=[1, 10, 10, 10, 10, 10])
    stages = {"N": 3, "nx": [1, 1, 1, 0], "nu": [1, 1, 1, 0], "ng": [0, 0, 1, 0]}
    answers = {}
    for name, given in (("qrqp", {}), ("hpipm", stages)):
        qp = cs.conic("q", name, {"h": H.sparsity(), "a": A.sparsity()}, plugin_options(name, given))
        answers[name] = qp(**data)
    np.testing.assert_allclose(answers["qrqp"]["lam_a"].full().ravel(), [0.875, -0.25, 0.375], atol=1e-9)
    np.testing.assert_allclose(answers["hpipm"]["x"].full(), answers["qrqp"]["x"].full(), atol=1e-7)
    np.testing.assert_allclose(answers["hpipm"]["lam_a"].full(), answers["qrqp"]["lam_a"].full(), atol=1e-6)


@pytest.mark.parametrize("fast", [False, True])
def test_hpipm_solves_a_qp_without_stages_as_one_stage(fast):
    # CasADi's HPIPM interface finds no stages by itself: it answered NaN, and crashed the process on
    # a QP without rows
    for name in ("qp_eq_ineq", "unconstrained_qp"):
        case = CASES[name]
        solver = optas.CasADiSolver(case.build()).setup("hpipm", fast=fast, compile=fast)
        if fast:  # HPIPM's loop generated and compiled with the problem's QP data
            assert solver._fast.compiled == "solver loop and problem functions"
        x = np.asarray(_solve(case, solver)["x"]).ravel()
        assert solver.did_solve(), solver.status
        np.testing.assert_allclose(x, case.x, atol=1e-6)


@pytest.mark.parametrize("plugin,given", [
    ("hpipm", {"hpipm": {"iter_mx": 5}}),
    ("sqpmethod", {"qpsol": "hpipm", "qpsol_options": {"hpipm": {"iter_mx": 5}}}),
])
def test_an_option_hpipm_does_not_have_is_named_with_the_nearest_ones(plugin, given):
    # CasADi's own refusal says "Unknown option." and not which
    from optas.exceptions import UnknownOptionError

    with pytest.raises(UnknownOptionError, match="HPIPM has no option 'iter_mx'; nearest: 'iter_max'"):
        optas.CasADiSolver(CASES["qp_eq_ineq"].build()).setup(plugin, given)


def test_every_hpipm_option_optas_suggests_is_one_casadis_hpipm_takes():
    import casadi

    from optas.solvers.casadi_options import HPIPM_OPTIONS

    x = casadi.SX.sym("x", 2)
    qp = {"x": x, "f": casadi.sumsqr(x), "g": x[0] + x[1]}
    structure = {"N": 0, "nx": [2], "nu": [0], "ng": [1]}
    for name in HPIPM_OPTIONS:
        casadi.qpsol("q", "hpipm", qp, dict(structure, hpipm={name: "speed" if name == "mode" else 1}))
    with pytest.raises(RuntimeError, match="Unknown option"):
        casadi.qpsol("q", "hpipm", qp, dict(structure, hpipm={"no_such_option": 1}))
