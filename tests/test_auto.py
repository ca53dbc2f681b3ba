"""``CasADiSolver.setup("auto")`` picks by problem kind and size, says what it picked, and solves
to the same optimum as IPOPT (or the analytic one)."""

from __future__ import annotations

import numpy as np
import pytest

import optas
from optas.solvers.auto import RULES, choose, shape_of


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "cache"))


def chain(n: int, nonlinear: bool, discrete: bool = False):
    """min Σ (y_i − i/n)² (+ y_i⁴) s.t. y_i − y_{i+1} ≤ 0.1: the optimum is y_i = i/n for the QP."""
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", n, is_discrete=discrete))
    y = b.get_model_state("m", 0)
    target = np.arange(n) / n
    b.add_cost_term("c", optas.sumsqr(y - target) + (optas.sumsqr(y ** 2) if nonlinear else 0))
    b.add_leq_inequality_constraint("steps", y[:-1] - y[1:], 0.1)
    b.add_bound_inequality_constraint("box", -2.0, y, 2.0)
    return b.build()


@pytest.mark.parametrize("n,nonlinear,discrete,plugin", [
    (5, False, False, "daqp"), (500, False, False, "highs"), (5, True, False, "sqpmethod"),
    (200, True, False, "sqpmethod"), (700, True, False, "ipopt"), (3, True, True, "bonmin"),
])
def test_auto_picks_by_kind_and_size_and_solves_like_ipopt(n, nonlinear, discrete, plugin):
    opt = chain(n, nonlinear, discrete)
    solver = optas.CasADiSolver(opt).setup("auto")
    assert solver.picked.plugin == solver.solver_name == plugin
    assert f"auto: {solver.picked.reason}" in repr(solver)
    assert (solver._fast is not None) == solver.picked.fast
    y = solver.solve()["m/y"].full().ravel()
    assert solver.did_solve(), solver.status
    if discrete:
        np.testing.assert_array_equal(y, np.round(y))
        return
    ref = optas.CasADiSolver(opt).setup("ipopt", {"ipopt.tol": 1e-10})
    np.testing.assert_allclose(y, ref.solve()["m/y"].full().ravel(), atol=1e-5)
    if not nonlinear:
        np.testing.assert_allclose(y, np.arange(n) / n, atol=1e-6)


def point_mass_plan(T: int, quartic: bool, obstacle: bool = False) -> optas.Optimization:
    """A T-step point-mass plan from the origin towards (1, 0.5), speed ≤ 1; a y⁴ term makes the cost
    non-quadratic; the obstacle (‖y − (0.5, 0.2)‖² ≥ 0.15²) a nonlinear constraint."""
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={1: ([-1.0, -1.0], [1.0, 1.0])})
    b = optas.OptimizationBuilder(T=T, tasks=pm, derivs_align=True)
    b.initial_configuration("pm", [0.0, 0.0])
    b.integrate_model_states("pm", 1, dt=0.1)
    b.enforce_model_limits("pm", 1)
    Y = b.get_model_states("pm")
    quartic_term = 0.01 * optas.sumsqr(Y ** 2) if quartic else 0
    b.add_cost_term("goal", optas.sumsqr(Y - np.array([[1.0], [0.5]])) + quartic_term)
    if obstacle:
        b.add_geq_inequality_constraint("obstacle", optas.sum1((Y - np.array([[0.5], [0.2]])) ** 2), 0.15 ** 2)
    return b.build()


@pytest.mark.parametrize("T,quartic,obstacle,plugin,words", [
    (10, True, False, "sqpmethod", "eigen-reflect"), (10, False, True, "sqpmethod", "quadratic cost"),
    (200, True, False, "ipopt", "large NLP"),
])
def test_a_trajectory_goes_by_size_and_cost_and_solves_like_ipopt(T, quartic, obstacle, plugin, words):
    opt = point_mass_plan(T, quartic, obstacle)
    assert shape_of(opt).stages == T
    solver = optas.CasADiSolver(opt).setup("auto")
    assert solver.picked.plugin == plugin and words in solver.picked.reason, solver.picked
    y = solver.solve()["pm/y"].full()
    assert solver.did_solve(), solver.status
    ref = optas.CasADiSolver(opt).setup("ipopt", {"ipopt.tol": 1e-10})
    np.testing.assert_allclose(y, ref.solve()["pm/y"].full(), atol=1e-5)
    assert ref.did_solve()


def test_the_rules_are_read_in_order_and_every_problem_gets_one():
    shapes = [shape_of(chain(n, nl)) for n in (3, 60, 900) for nl in (False, True)]
    for s in shapes:
        firsts = [c for test, c in RULES if test(s)]
        assert firsts, s
    assert choose(chain(3, True)).options["qpsol"] == "daqp"
    assert choose(chain(60, True)).options["convexify_strategy"] == "eigen-reflect"


def test_auto_takes_the_users_options_over_its_own():
    solver = optas.CasADiSolver(chain(5, True)).setup("auto", {"max_iter": 7})
    assert solver._options["max_iter"] == 7 and solver._options["qpsol"] == "daqp"


def test_auto_without_a_compiler_runs_interpreted_and_says_so(monkeypatch):
    import optas.solvers.auto as auto

    monkeypatch.setattr(auto, "find_compiler", lambda: None)
    solver = optas.CasADiSolver(chain(5, False)).setup("auto")
    assert not solver.picked.compile and "no C compiler" in solver.picked.reason
    np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), np.arange(5) / 5, atol=1e-6)
