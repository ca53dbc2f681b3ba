"""Solved means solved: every backend and path reports a failed cycle as failed, says what failed,
never reuses an earlier solve's status, prints nothing, and is usable on the next cycle.

References are analytic optima and independent NumPy checks of the returned points.
"""

from __future__ import annotations

import warnings

import casadi as cs
import numpy as np
import pytest

import optas
from optas.examples import measured_state_mpc
from optas.exceptions import InfeasibleError, NonFiniteValueError, SolveError

# ----------------------------------------------------------------------------- problems


def qp_switch():
    """min ‖y − 1‖² s.t. 1 ≤ y₀ + y₁ ≤ lim: optimum (1, 1) for lim ≥ 2, infeasible for lim < 1."""
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = b.get_model_state("m", 0)
    lim = b.add_parameter("lim")
    b.add_cost_term("c", optas.sumsqr(y - 1))
    b.add_leq_inequality_constraint("upper", y[0] + y[1], lim)
    b.add_geq_inequality_constraint("lower", y[0] + y[1], 1.0)
    return b.build()


def rosenbrock():
    """Rosenbrock in a disc of radius 2: optimum (a, a²) for a = 1; many iterations from (0, 0)."""
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = b.get_model_state("m", 0)
    a = b.add_parameter("a")
    b.add_cost_term("r", (a - y[0]) ** 2 + 100 * (y[1] - y[0] ** 2) ** 2)
    b.add_leq_inequality_constraint("disc", optas.sumsqr(y), 4.0)
    return b.build()


def sqrt_target():
    """min (y − √s)², |y| ≤ 5: optimum √s; s < 0 makes the cost NaN (a NaN in the middle of a loop)."""
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 1))
    y = b.get_model_state("m", 0)
    s = b.add_parameter("s")
    b.add_cost_term("c", (y[0] - optas.sqrt(s)) ** 2)
    b.add_bound_inequality_constraint("box", -5.0, y, 5.0)
    return b.build()


SQP = {"qpsol": "qrqp"}

#: every backend and path: name → maker(problem, options)
BACKENDS = {
    "casadi-ipopt": lambda o, opts=None: optas.CasADiSolver(o).setup("ipopt", opts),
    "casadi-sqpmethod": lambda o, opts=None: optas.CasADiSolver(o).setup("sqpmethod", {**SQP, **(opts or {})}),
    "casadi-qrqp": lambda o, opts=None: optas.CasADiSolver(o).setup("qrqp", opts),
    "casadi-qpoases": lambda o, opts=None: optas.CasADiSolver(o).setup("qpoases", opts),
    "casadi-osqp": lambda o, opts=None: optas.CasADiSolver(o).setup("osqp", opts),
    "fast-daqp": lambda o, opts=None: optas.CasADiSolver(o).setup("daqp", opts, fast=True),
    "fast-qrqp": lambda o, opts=None: optas.CasADiSolver(o).setup("qrqp", opts, fast=True),
    "fast-osqp": lambda o, opts=None: optas.CasADiSolver(o).setup("osqp", opts, fast=True),
    "compiled-qrqp": lambda o, opts=None: optas.CasADiSolver(o).setup("qrqp", opts, fast=True, compile=True),
    "compiled-daqp": lambda o, opts=None: optas.CasADiSolver(o).setup("daqp", opts, fast=True, compile=True),
    "fast-sqpmethod": lambda o, opts=None: optas.CasADiSolver(o).setup("sqpmethod", {**SQP, **(opts or {})},
                                                                        fast=True),
    "fast-ipopt": lambda o, opts=None: optas.CasADiSolver(o).setup("ipopt", opts, fast=True),
    "osqp": lambda o, opts=None: optas.OSQPSolver(o).setup(settings=opts),
    "cvxopt": lambda o, opts=None: optas.CVXOPTSolver(o).setup(opts),
    "slsqp": lambda o, opts=None: optas.ScipyMinimizeSolver(o).setup("SLSQP", options=opts),
}
NLP_BACKENDS = ["casadi-ipopt", "casadi-sqpmethod", "fast-sqpmethod", "fast-ipopt", "slsqp"]


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "cache"))


def y_of(solver) -> np.ndarray:
    return solver.solve()["m/y"].full().ravel()


def assert_failed_truthfully(solver, previous_status: str, category=None):
    st = solver.status
    assert not solver.did_solve() and not st.success and solver.stats()["success"] is False
    assert st.failure is not None and st.status and st.status != previous_status
    assert solver.stats()["return_status"] == st.status
    assert st.result in ("last iterate", "seed")
    if category is not None:
        assert st.failure == category, st.status


# ----------------------------------------------------------------------------- failure injection


@pytest.mark.parametrize("name", list(BACKENDS))
def test_an_infeasible_cycle_fails_truthfully_and_the_next_one_solves(name, capfd):
    solver = BACKENDS[name](qp_switch())
    solver.reset_parameters({"lim": 3.0})
    np.testing.assert_allclose(y_of(solver), [1.0, 1.0], atol=1e-6)  # analytic optimum, constraints inactive
    assert solver.did_solve(), solver.status
    solved_status = solver.status.status
    answer = y_of(solver)

    solver.reset_parameters({"lim": 0.0})  # y₀ + y₁ ≥ 1 and ≤ 0: no point satisfies both
    y = y_of(solver)
    assert_failed_truthfully(solver, solved_status)
    assert not np.array_equal(y, answer) or solver.status.result == "seed"
    g = y.sum()
    assert solver.status.max_violation >= min(1.0 - g, g - 0.0) / max(1.0, abs(g)) - 1e-12  # measured, not claimed

    solver.reset_parameters({"lim": 3.0})
    np.testing.assert_allclose(y_of(solver), [1.0, 1.0], atol=1e-6)
    assert solver.did_solve() and solver.status.failure is None
    printed = capfd.readouterr()
    assert printed.out == "", printed.out[:500]  # nothing printed, failures included
    assert "Input 0" not in printed.err  # no dump of the plugin's inputs


@pytest.mark.parametrize("name,options", [
    ("casadi-ipopt", {"ipopt.max_iter": 1}), ("fast-ipopt", {"ipopt.max_iter": 1}),
    ("casadi-sqpmethod", {"max_iter": 1}), ("fast-sqpmethod", {"max_iter": 1}), ("slsqp", {"maxiter": 1}),
])
def test_an_iteration_limit_is_reported_in_words(name, options):
    solver = BACKENDS[name](rosenbrock(), options)
    solver.reset_parameters({"a": 1.0})
    y_of(solver)
    assert_failed_truthfully(solver, "", "maximum iterations")
    assert solver.status.status.startswith("maximum iterations (backend: ")
    assert solver.status.result == "last iterate" and solver.number_of_iterations() == 1
    full = BACKENDS[name](rosenbrock())  # the same backend without the limit reaches (1, 1)
    full.reset_parameters({"a": 1.0})
    np.testing.assert_allclose(y_of(full), [1.0, 1.0], atol=1e-3)  # SLSQP stops at ~3e-4 by default
    assert full.did_solve() and full.number_of_iterations() > 1


@pytest.mark.parametrize("name,options", [("osqp", {"max_iter": 1}), ("casadi-osqp", {"osqp": {"max_iter": 1}}),
                                          ("cvxopt", {"maxiters": 1})])
def test_a_qp_iteration_limit_fails_the_solve(name, options):
    solver = BACKENDS[name](qp_switch(), options)
    solver.reset_parameters({"lim": 1.5})  # active: optimum (0.75, 0.75)
    y_of(solver)
    assert_failed_truthfully(solver, "")


@pytest.mark.parametrize("name", NLP_BACKENDS)
def test_a_nan_in_the_middle_of_a_loop_fails_that_cycle_only(name):
    solver = BACKENDS[name](sqrt_target())
    for s, ok in [(4.0, True), (-1.0, False), (9.0, True)]:
        solver.reset_parameters({"s": s})
        y = y_of(solver)
        if ok:
            assert solver.did_solve(), solver.status
            np.testing.assert_allclose(y, [np.sqrt(s)], atol=1e-5)
        else:
            assert_failed_truthfully(solver, "Solve_Succeeded")


@pytest.mark.parametrize("name", ["casadi-ipopt", "casadi-qrqp", "fast-daqp", "compiled-qrqp", "compiled-daqp", "osqp",
                                  "slsqp"])
def test_a_backend_that_raises_fails_the_cycle_and_the_solver_recovers(name, monkeypatch):
    solver = BACKENDS[name](qp_switch())
    solver.reset_parameters({"lim": 3.0})
    real = solver._solve

    def broken():
        raise RuntimeError("injected: the plugin's library crashed")
    monkeypatch.setattr(solver, "_solve", broken)
    solver.reset_initial_seed({"m/y": [0.25, 0.5]})
    y = y_of(solver)
    assert_failed_truthfully(solver, "", "backend error")
    assert "injected" in solver.status.status and solver.status.result == "seed"
    np.testing.assert_array_equal(y, [0.25, 0.5])  # the seed, said so
    monkeypatch.setattr(solver, "_solve", real)
    np.testing.assert_allclose(y_of(solver), [1.0, 1.0], atol=1e-6)
    assert solver.did_solve()


def test_a_failed_compiled_daqp_solve_is_named_by_the_plugin_and_recovers():
    # DAQP's whole solve is generated and linked against the DAQP library in CasADi's wheel
    solver, other = BACKENDS["compiled-daqp"](qp_switch()), BACKENDS["casadi-qrqp"](qp_switch())
    assert solver._fast.compiled == "solver loop and problem functions"
    for lim, feasible in ((1.5, True), (0.5, False), (3.0, True), (0.9, False)):
        for s in (solver, other):
            s.reset_parameters({"lim": lim})
        y, y_other = y_of(solver), y_of(other)
        assert solver.did_solve() == other.did_solve() == feasible, (lim, solver.status, other.status)
        if feasible:  # the reference: another QP solver
            np.testing.assert_allclose(y, y_other, atol=1e-7)
        else:
            assert "infeasible" in solver.status.status and "primal infeasible" in solver.status.status


def test_a_failed_compiled_qp_loop_never_returns_the_previous_answer():
    solver = BACKENDS["compiled-qrqp"](qp_switch())
    assert solver._fast.compiled == "solver loop and problem functions"
    solver.reset_parameters({"lim": 1.5})
    previous = y_of(solver)
    np.testing.assert_allclose(previous, [0.75, 0.75], atol=1e-9)  # analytic: on the plane y₀ + y₁ = 1.5
    solver.reset_parameters({"lim": 0.5})
    y = y_of(solver)
    assert not solver.did_solve()
    assert not np.allclose(y, previous)
    # the interpreted plugin was asked why: its own words and its last iterate
    assert "Failed to calculate search direction" in solver.status.status
    assert solver.status.result == "last iterate" and solver.number_of_iterations() > 0


def test_error_on_fail_raises_a_solve_error_carrying_the_status():
    solver = optas.CasADiSolver(qp_switch(), error_on_fail=True).setup("ipopt")
    solver.reset_parameters({"lim": 0.0})
    with pytest.raises(SolveError, match=r"infeasible \(backend: Infeasible_Problem_Detected\)") as info:
        solver.solve()
    assert isinstance(info.value, RuntimeError)  # the published contract: a RuntimeError
    assert info.value.status is solver.status and info.value.solver is solver
    solver.reset_parameters({"lim": 3.0})
    np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), [1.0, 1.0], atol=1e-6)


def test_the_plugin_option_error_on_fail_means_the_same():
    solver = optas.CasADiSolver(qp_switch()).setup("qrqp", {"error_on_fail": True})
    solver.reset_parameters({"lim": 0.0})
    with pytest.raises(SolveError, match="Failed to calculate search direction"):
        solver.solve()


# ----------------------------------------------------------------------------- conflicting bounds


def box_problem():
    """min ‖x‖² − x₀ with limits -1 ≤ x ≤ 1 and x₁ fixed by a parameter."""
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    x = b.get_model_state("m", 0)
    v = b.add_parameter("v")
    b.add_cost_term("c", optas.sumsqr(x) - x[0])
    b.add_bound_inequality_constraint("box", -1.0, x, 1.0)
    b.add_equality_constraint("fix", x[1], v)
    return b.build()


@pytest.mark.parametrize("name", list(BACKENDS))
def test_a_fixed_value_within_the_tolerance_of_its_limit_wins(name):
    solver = BACKENDS[name](box_problem())
    for v in (1.0 + 4.3e-9, -1.0 - 1e-6, 0.3):
        solver.reset_parameters({"v": v})
        x = solver.solve()["m/y"].full().ravel()
        assert solver.did_solve(), (v, solver.status)
        np.testing.assert_allclose(x, [0.5, v], atol=1e-6)  # analytic: x₀ = ½, x₁ the fixed value


@pytest.mark.parametrize("name", ["casadi-ipopt", "fast-daqp", "compiled-qrqp", "compiled-daqp", "osqp", "cvxopt",
                                  "slsqp"])
def test_a_fixed_value_beyond_its_limit_is_named_and_the_solver_recovers(name):
    solver = BACKENDS[name](box_problem())
    solver.reset_parameters({"v": 1.2})
    solver.reset_initial_seed({"m/y": [0.1, 0.2]})
    x = solver.solve()["m/y"].full().ravel()
    st = solver.status
    assert not solver.did_solve() and st.failure == "infeasible bounds" and st.result == "seed"
    assert st.status == ("infeasible bounds: m/y/x[1,0] fixed at 1.2 by constraint 'fix', limits [-1, 1] by "
                         "constraint 'box'")
    np.testing.assert_array_equal(x, [0.1, 0.2])
    (c,) = st.conflicts
    assert (c.entry, c.value, c.lower, c.upper) == ("m/y/x[1,0]", 1.2, -1.0, 1.0)
    solver.reset_parameters({"v": 0.5})
    np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), [0.5, 0.5], atol=1e-6)
    assert solver.did_solve()


def test_infeasible_bounds_raise_a_named_infeasibility_error():
    solver = optas.CasADiSolver(box_problem(), error_on_fail=True).setup("ipopt")
    solver.reset_parameters({"v": -3.0})
    with pytest.raises(InfeasibleError, match=r"m/y/x\[1,0\] fixed at -3 by constraint 'fix'") as info:
        solver.solve()
    (c,) = info.value.conflicts
    assert c.kind == "fixed outside limits" and c.sources == ("constraint 'fix'", "constraint 'box'")


def test_limits_that_cross_are_named_with_both_sources():
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 1))
    x = b.get_model_state("m", 0)
    b.add_cost_term("c", optas.sumsqr(x))
    b.add_leq_inequality_constraint("at_most", x, -1.0)
    b.add_geq_inequality_constraint("at_least", x, 1.0)
    solver = optas.CasADiSolver(b.build(), error_on_fail=True).setup("ipopt")
    with pytest.raises(InfeasibleError) as info:
        solver.solve()
    assert str(info.value) == ("CasADiSolver failed: infeasible bounds: m/y/x[0,0]: lower bound 1 by constraint "
                               "'at_least' above upper bound -1 by constraint 'at_most'")


def test_fix_configuration_outside_its_limits_names_the_builder_methods():
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={1: ([-1.0, -1.0], [1.0, 1.0])})
    b = optas.OptimizationBuilder(T=5, tasks=pm, derivs_align=True)
    v0 = b.add_parameter("v0", 2)
    b.fix_configuration("pm", v0, time_deriv=1)
    b.integrate_model_states("pm", 1, dt=0.1)
    b.enforce_model_limits("pm", 1)
    b.add_cost_term("c", optas.sumsqr(b.get_model_states("pm")))
    solver = optas.CasADiSolver(b.build()).setup("ipopt")
    solver.reset_parameters({"v0": [1.2, 0.0]})
    solver.solve()
    assert solver.status.status == ("infeasible bounds: pm/dy/x[0,0] fixed at 1.2 by fix_configuration "
                                    "('pm_fix_dconfiguration_0'), limits [-1, 1] by enforce_model_limits "
                                    "('pm/dy_limits')")


def test_row_bounds_that_cross_fail_before_the_backend_is_called():
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = b.get_model_state("m", 0)
    lo, hi = b.add_parameter("lo"), b.add_parameter("hi")
    b.add_cost_term("c", optas.sumsqr(y))
    b.add_bound_inequality_constraint("band", lo, y[0] + y[1], hi)
    solver = optas.CasADiSolver(b.build()).setup("qpoases")
    solver.reset_parameters({"lo": 1.0, "hi": 0.5})
    solver.solve()
    assert solver.status.status == ("infeasible bounds: band[0]: lower bound 1 by constraint 'band' above upper "
                                    "bound 0.5 by constraint 'band'")
    solver.reset_parameters({"lo": 1.0, "hi": 1.0 - 1e-9})  # crossed by round-off: treated as an equality
    np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), [0.5, 0.5], atol=1e-6)
    assert solver.did_solve()


# ----------------------------------------------------------------------------- the measured state


def test_a_measured_initial_state_outside_its_limits_is_the_first_node_and_the_plan_returns_within():
    pm = optas.TaskModel("pm", 1, time_derivs=[0, 1], dlim={0: ([-1.0], [1.0]), 1: ([-2.0], [2.0])})
    b = optas.OptimizationBuilder(T=6, tasks=pm, derivs_align=True)
    y0 = b.add_parameter("y0")
    b.initial_configuration("pm", y0)
    b.integrate_model_states("pm", 1, dt=0.1)
    b.enforce_model_limits("pm", 0)
    b.enforce_model_limits("pm", 1)
    Y = b.get_model_states("pm")
    b.add_cost_term("c", optas.sumsqr(Y - 0.9) + 1e-3 * optas.sumsqr(b.get_model_states("pm", 1)))
    solver = optas.CasADiSolver(b.build()).setup("ipopt")
    solver.reset_parameters({"y0": 1.15})  # overshoot: 0.15 beyond the limit
    plan = solver.solve()["pm/y"].full().ravel()
    assert solver.did_solve(), solver.status
    assert plan[0] == pytest.approx(1.15)  # the measurement, as measured
    assert np.all(plan[1:] <= 1.0 + 1e-6)  # back within the limits from the next step on
    assert plan[1] == pytest.approx(1.15 - 0.2, abs=1e-6)  # as fast as the velocity limit allows


def test_a_row_of_the_measured_state_alone_is_left_out_and_named_when_broken_and_later_ones_hold():
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={1: ([-1.0, -1.0], [1.0, 1.0])})
    b = optas.OptimizationBuilder(T=4, tasks=pm, derivs_align=True)
    y0 = b.add_parameter("y0", 2)
    b.initial_configuration("pm", y0)
    b.integrate_model_states("pm", 1, dt=0.1)
    b.enforce_model_limits("pm", 1)
    Y = b.get_model_states("pm")
    b.add_geq_inequality_constraint("avoid", optas.sum1(Y ** 2), 0.5 ** 2)  # stay out of a disc at 0
    b.add_cost_term("c", optas.sumsqr(Y - np.array([[0.3], [0.0]])))
    opt = b.build()
    # rows: 6 of the integration (linear, first), then "avoid" at t = 0, 1, 2, 3
    np.testing.assert_array_equal(opt.measured_rows, [False] * 6 + [True, False, False, False])
    solver = optas.CasADiSolver(opt).setup("ipopt")
    solver.reset_parameters({"y0": [0.45, 0.0]})  # the measurement drifted 5 cm into the disc
    plan = solver.solve()["pm/y"].full()
    assert not solver.did_solve()  # not solved: a row is broken, though by nothing the solver could change
    assert solver.status.status == ("broken by the measurement: avoid[0] by 0.0475; no decision can change it; "
                                    "the plan solves the rest")  # 0.5² − 0.45²
    assert solver.status.result == "solution of the rest"
    np.testing.assert_allclose(plan[:, 0], [0.45, 0.0])
    assert np.all(np.linalg.norm(plan[:, 1:], axis=0) >= 0.5 - 1e-6)  # out of the disc from t = 1 on


def test_closed_loop_mpc_with_measured_states_past_the_limits_never_fails():
    mpc = measured_state_mpc
    plans = []

    def check(k, plan_y, plan_dy, obs):  # independent check of every plan the controller applies
        assert np.all(np.abs(plan_dy[:, 1:]) <= mpc.VMAX + 1e-6)
        assert np.all(np.sum((plan_y - obs) ** 2, axis=0) >= mpc.RADIUS ** 2 - 1e-6)
        np.testing.assert_allclose(plan_y[:, 1:], plan_y[:, :-1] + mpc.DT * plan_dy[:, :-1], atol=1e-6)
        plans.append(np.max(np.abs(plan_dy[:, 0])))

    result = mpc.closed_loop(2000, seed=15, on_cycle=check)
    assert result.failed == []
    assert result.goals_reached == result.goals == 20  # every goal, each held for 100 cycles
    assert max(plans) > mpc.VMAX  # measured velocities past the limit were fed back
    assert np.max(np.abs(np.diff(result.path, axis=0))) > 0.099  # the velocity limit was met (0.1 m per step)


# ----------------------------------------------------------------------------- reporting


def test_stats_describe_the_last_solve_only():
    solver = optas.CasADiSolver(box_problem()).setup("ipopt")
    solver.reset_parameters({"v": 0.5})
    solver.solve()
    assert solver.stats()["return_status"] == "Solve_Succeeded" and "iter_count" in solver.stats()
    solver.reset_parameters({"v": 5.0})
    solver.solve()
    stats = solver.stats()
    assert stats["success"] is False and stats["return_status"].startswith("infeasible bounds")
    assert "iter_count" not in stats and solver.number_of_iterations() == -1  # nothing left of the last solve


def test_the_fast_path_reports_iterations_like_the_plain_path():
    opts = {"qpsol": "qrqp", "max_iter": 100}
    plain = optas.CasADiSolver(rosenbrock()).setup("sqpmethod", opts)
    fast = optas.CasADiSolver(rosenbrock()).setup("sqpmethod", opts, fast=True)
    for s in (plain, fast):
        s.reset_parameters({"a": 1.0})
        s.solve()
        assert s.did_solve()
    assert fast.number_of_iterations() == plain.number_of_iterations() > 5
    assert fast.stats()["return_status"] == plain.stats()["return_status"] == "Solve_Succeeded"


def test_osqp_through_casadi_holds_constraints_to_1e_6():
    opt = qp_switch()
    osqp = optas.CasADiSolver(opt).setup("osqp")
    ref = optas.CasADiSolver(opt).setup("qpoases")  # an exact active-set solver
    for lim in (1.0, 1.3, 1.7, 2.5):
        for s in (osqp, ref):
            s.reset_parameters({"lim": lim})
        y, y_ref = osqp.solve()["m/y"].full().ravel(), ref.solve()["m/y"].full().ravel()
        assert osqp.did_solve() and ref.did_solve()
        assert max(y.sum() - lim, 1.0 - y.sum(), 0.0) <= 1e-6
        np.testing.assert_allclose(y, y_ref, atol=1e-6)


@pytest.mark.parametrize("plugin,options", [
    ("qrqp", {}), ("qpoases", {}), ("daqp", {}),
    ("sqpmethod", {"qpsol": "daqp", "convexify_strategy": "regularize", "tol_du": 1e-5}),
    ("sqpmethod", {}),  # sqpmethod over its default qpOASES
])
def test_a_fast_loop_prints_nothing(plugin, options, capfd):
    solver = optas.CasADiSolver(qp_switch()).setup(plugin, options, fast=True)
    for k in range(100):
        solver.reset_parameters({"lim": 3.0 if k % 10 else 0.0})  # every tenth cycle infeasible
        solver.solve()
        assert solver.did_solve() == bool(k % 10)
    printed = capfd.readouterr()
    assert printed.out == "", printed.out[:300]


# ----------------------------------------------------------------------------- NaN and infinity


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_the_violation_of_a_row_that_is_not_finite_is_infinite(bad):
    # C's fmax drops a NaN operand; and CasADi simplifies s - s to 0, so a test built on it passed every NaN
    from optas.optimization import violation_measure

    r = cs.SX.sym("r", 3)
    measure = cs.Function("m", [r], [violation_measure(r, cs.DM([-1, -1, -1]), cs.DM([1, 1, 1]))])
    assert float(measure([0.5, bad, 0.0])) == np.inf
    assert float(measure([0.5, 3.0, 0.0])) == pytest.approx(2.0 / 3.0)  # (3 - 1) / max(1, |3|)


def nan_gradient_problem() -> optas.Optimization:
    """min √x₀ + ‖x‖², x₀ + x₁ ≤ 1: NaN cost and gradient for x₀ < 0."""
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("c", optas.sqrt(x[0]) + optas.sumsqr(x))
    b.add_leq_inequality_constraint("row", x[0] + x[1], 1.0)
    return b.build()


@pytest.mark.parametrize("steps", [0, 1])  # to convergence; one real-time step
def test_a_generated_loop_from_a_seed_where_the_gradient_is_nan_is_no_solution(steps):
    # the loop returned the seed; its KKT measures read the NaN stationarity as 0 (fmax drops NaN)
    words = []
    for compile in (True, False):  # the generated loop; the interpreted plugin
        solver = optas.CasADiSolver(nan_gradient_problem()).setup("sqpmethod", {"qpsol": "qrqp"}, fast=True,
                                                                  compile=compile, real_time_iterations=steps)
        assert (solver._fast.loop is not None) == compile
        solver.reset_initial_seed({"x": [-1.0, 0.0]})
        solver.solve()
        assert not solver.did_solve(), solver.status
        words.append(solver.status.status)
    assert words[0] == words[1]  # in the plugin's words


def test_a_non_finite_value_of_an_unused_parameter_warns_once_and_the_solve_goes_on():
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = b.get_model_state("m", 0)
    goal = b.add_parameter("goal", 2)
    b.add_parameter("release_time")  # stated by the script, used by nothing
    b.add_cost_term("c", optas.sumsqr(y - goal))
    solver = optas.CasADiSolver(b.build()).setup("ipopt")
    with pytest.warns(RuntimeWarning, match=r"'release_time' entry \[0,0\] is nan; no expression"):
        solver.reset_parameters({"goal": [1.0, 2.0], "release_time": np.nan})
    np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), [1.0, 2.0], atol=1e-8)
    assert solver.did_solve()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per label: the second time is quiet
        solver.reset_parameters({"goal": [1.0, 2.0], "release_time": np.nan})
    with pytest.warns(RuntimeWarning, match=r"'goal': entry \[1,0\] is inf; a parameter the problem uses"):
        solver.reset_parameters({"goal": [1.0, np.inf]})
    solver.solve()
    assert not solver.did_solve()


def nan_launch_problem(error_on_fail=False):
    """A throwing planner's release: the ball at speed ``v`` from height ``h`` lands at ``goal`` (the
    published package's users compute ``v`` as a square root, and a NaN where it does not exist)."""
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = b.get_model_state("m", 0)
    v = b.add_parameter("launch_speed")
    b.add_cost_term("c", optas.sumsqr(y - optas.vertcat(v, 2.0 * v)))
    b.add_bound_inequality_constraint("box", -10.0, y, 10.0)
    return optas.CasADiSolver(b.build(), error_on_fail=error_on_fail).setup("ipopt")


def test_a_nan_in_a_used_parameter_fails_the_solve_in_words_and_the_script_goes_on():
    solver = nan_launch_problem()
    solver.reset_initial_seed({"m/y": [0.5, -0.5]})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with np.errstate(invalid="ignore"):
            solver.reset_parameters({"launch_speed": np.sqrt(-1.0)})
        out = solver.solve()
        solver.reset_parameters({"launch_speed": np.nan})  # warned once per label, not every cycle
    assert [str(w.message) for w in caught] == [
        "optas: parameter 'launch_speed': entry [0,0] is nan; a parameter the problem uses must be finite; "
        "solve() fails until it is reset"]
    assert not solver.did_solve()
    assert solver.status.failure == "non-finite parameter"
    assert solver.status.result == "seed"
    assert "'launch_speed': entry [0,0] is nan" in solver.status.status
    np.testing.assert_array_equal(out["m/y"].full().ravel(), [0.5, -0.5])  # the seed, untouched
    assert solver.stats()["return_status"] == solver.status.status
    solver.reset_parameters({"launch_speed": 1.5})  # the next cycle solves, with nothing left over
    np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), [1.5, 3.0], atol=1e-7)
    assert solver.did_solve()


def test_a_nan_in_a_used_parameter_raises_at_the_mistake_with_error_on_fail():
    solver = nan_launch_problem(error_on_fail=True)
    with pytest.raises(NonFiniteValueError, match=r"'launch_speed': entry \[0,0\] is inf"):
        solver.reset_parameters({"launch_speed": np.inf})
    with pytest.raises(SolveError, match="non-finite parameter: 'launch_speed'"):
        solver.solve()  # caught and solved anyway: still not a solve


def test_a_batch_entry_with_a_nan_parameter_fails_as_its_solve_fails():
    solver = nan_launch_problem()
    speeds = np.array([1.0, np.nan, 2.0])
    result = solver.solve_batch({"launch_speed": speeds}, engine="serial")
    assert result.success.tolist() == [True, False, True]
    solver.reset_initial_seed({})
    with pytest.warns(RuntimeWarning):
        solver.reset_parameters({"launch_speed": np.nan})
    solver.solve()
    assert result.status[1] == solver.status.status
    np.testing.assert_allclose(result.stack("m/y")[[0, 2]], [[1.0, 2.0], [2.0, 4.0]], atol=1e-7)


def test_a_backend_written_for_the_published_package_is_judged_like_the_others():
    class Claims(optas.solver.Solver):
        """Reports success whatever it returns, as a published-style backend may."""

        def setup(self, answer):
            self.answer = np.asarray(answer, dtype=float)
            self._is_setup = True
            return self

        def _solve(self):
            self._stats = {"success": True, "return_status": "converged", "iter_count": 3}
            return self.answer.copy()

    opt = qp_switch()  # 1 ≤ y₀ + y₁ ≤ lim
    good = Claims(opt).setup([0.5, 0.5])
    good.reset_parameters({"lim": 3.0})
    good.solve()
    assert good.did_solve() and good.number_of_iterations() == 3 and good.stats()["return_status"] == "converged"
    bad = Claims(opt).setup([2.0, 2.0])  # y₀ + y₁ = 4 > 3
    bad.reset_parameters({"lim": 3.0})
    bad.solve()
    assert not bad.did_solve()
    assert bad.status.status.startswith("constraints violated at the returned point: constraint upper[0] = 4 "
                                        "outside [-inf, 3]")
    nan = Claims(opt).setup([np.nan, 0.5])  # a NaN answer measured a violation of 0 before 749e557
    nan.reset_parameters({"lim": 3.0})
    nan.solve()
    assert not nan.did_solve() and nan.status.max_violation == np.inf, nan.status


def saddle_cubic() -> optas.Optimization:
    """min ½‖x‖² + p·x₀x₁x₂ on [-2, 2]³: the Hessian is the identity at x = 0 (the optimum, for any p)
    and indefinite with off-diagonal entries elsewhere."""
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 3)
    p = b.add_parameter("p")
    b.add_cost_term("c", 0.5 * optas.sumsqr(x) + p * x[0] * x[1] * x[2])
    b.add_bound_inequality_constraint("box", -2.0, x, 2.0)
    return b.build()


@pytest.mark.parametrize("fast", [False, True])
def test_a_plugin_that_stops_without_a_status_never_reports_the_previous_one(fast):
    # With one Jacobi sweep allowed, sqpmethod's eigen-reflect convexification fails on the
    # non-diagonal Hessian, and sqpmethod stops without setting a status: CasADi's statistics then
    # keep the previous call's "Solve_Succeeded", or cannot be read at all.
    solver = optas.CasADiSolver(saddle_cubic()).setup(
        "sqpmethod", {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect", "max_iter_eig": 1}, fast=fast)
    solver.reset_parameters({"p": 1.0})
    solver.reset_initial_seed({"x": [0.0, 0.0, 0.0]})  # the optimum: solved at iteration 0
    solver.solve()
    assert solver.did_solve(), solver.status.status
    solver.reset_initial_seed({"x": [0.5, -0.4, 0.3]})
    solver.solve()
    assert not solver.did_solve()
    status = solver.status
    assert "Solve_Succeeded" not in status.status and "construction from null" not in status.status
    assert status.failure == "backend error", status.status
    assert status.status.startswith("backend error (backend: sqpmethod stopped without a status"), status.status
    assert "convexif" in status.status and "max_iter_eig" in status.status
    assert solver.stats()["return_status"] != "Solve_Succeeded" and not solver.stats()["success"]
    solver.reset_initial_seed({"x": [0.0, 0.0, 0.0]})  # and the next good cycle is solved again
    solver.solve()
    assert solver.did_solve()


def test_eigen_convexification_has_the_iterations_it_needs():
    # CasADi's default of 50 Jacobi iterations fails on a dense 3×3 block often enough to stop
    # arm MPC cycles (benchmarks/cases/arm_mpc.py: 20 of 100); optas's default does not.
    solver = optas.CasADiSolver(saddle_cubic()).setup(
        "sqpmethod", {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect"})
    assert solver._options["max_iter_eig"] >= 1000
    solver.reset_parameters({"p": 1.0})
    solver.reset_initial_seed({"x": [0.5, -0.4, 0.3]})
    solver.solve()
    assert solver.did_solve()
    assert solver.number_of_iterations() > 0
