"""Real-time iterations: ``setup(..., real_time_iterations=k)`` takes k SQP steps per solve.

A real-time iteration is an answer when its steps ran and the point holds its constraints; the
status says that it did not converge. Checked against the analytic optimum (cycles of one step
from the previous answer converge to it), against a converged SQP solve, and on steps that fail.
"""

from __future__ import annotations

import numpy as np
import pytest

import optas

#: the closest point of the unit circle's outside to (2, 0.5) ... (a disc of radius 1 kept out of)
TARGET = np.array([0.6, 0.3])


def circle_problem():
    """min ‖x − TARGET‖² s.t. ‖x‖² ≥ 1: TARGET is inside the disc, so the optimum is TARGET/‖TARGET‖."""
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 2)
    t = b.add_parameter("t", 2)
    b.add_cost_term("dist", optas.sumsqr(x - t))
    b.add_geq_inequality_constraint("outside", optas.sumsqr(x), 1.0)
    return b.build()


def equality_problem():
    """min x₀ + x₁ on the unit circle: optimum −(1, 1)/√2."""
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("sum", x[0] + x[1])
    b.add_equality_constraint("circle", optas.sumsqr(x), 1.0)
    return b.build()


SETUPS = {
    "interpreted": dict(),
    "fast": dict(fast=True),
    "compiled": dict(fast=True, compile=True),
}


def real_time(opt: optas.Optimization, how: str, steps: int = 1) -> optas.CasADiSolver:
    """``opt`` under one-step SQP over qrqp: on the fast path (``"fast"``), or as one generated C loop
    (``"loop"``: CasADi generates sqpmethod's whole loop over qrqp, optas.solvers.whole_loop)."""
    solver = optas.CasADiSolver(opt).setup("sqpmethod", {"qpsol": "qrqp"}, real_time_iterations=steps, fast=True,
                                           compile=how == "loop")
    assert (solver._fast.loop is not None) == (how == "loop")
    return solver


HOWS = ("fast", "loop")


@pytest.mark.parametrize("how", sorted(SETUPS))
def test_one_step_per_solve_converges_over_cycles_to_the_analytic_optimum(how):
    solver = optas.CasADiSolver(circle_problem()).setup("sqpmethod", real_time_iterations=1, **SETUPS[how])
    x = np.array([1.0, 1.0])
    for _ in range(40):
        solver.reset_initial_seed({"x": x})
        solver.reset_parameters({"t": TARGET})
        x = np.asarray(solver.solve()["x"]).ravel()
        assert solver.did_solve(), solver.status
        assert solver.status.max_violation <= solver.feasibility_tol
    np.testing.assert_allclose(x, TARGET / np.linalg.norm(TARGET), atol=1e-8)


@pytest.mark.parametrize("how", HOWS)
def test_a_step_short_of_convergence_says_so_and_counts_one_iteration(how):
    solver = real_time(circle_problem(), how)
    solver.reset_initial_seed({"x": [1.0, 1.0]})  # outside the disc: the step is feasible, not optimal
    solver.reset_parameters({"t": TARGET})
    x = np.asarray(solver.solve()["x"]).ravel()
    assert solver.did_solve()
    assert "real-time iteration" in solver.status.status and "not converged" in solver.status.status
    assert solver.number_of_iterations() == 1
    assert not solver.stats()["converged"]
    # one step is not the optimum: a converged SQP solve from the same seed is elsewhere
    ref = optas.CasADiSolver(circle_problem()).setup("sqpmethod")
    ref.reset_initial_seed({"x": [1.0, 1.0]})
    ref.reset_parameters({"t": TARGET})
    x_ref = np.asarray(ref.solve()["x"]).ravel()
    assert ref.did_solve() and ref.stats()["converged"]
    assert np.linalg.norm(x - x_ref) > 1e-3


@pytest.mark.parametrize("how", HOWS)
def test_a_step_that_leaves_a_nonlinear_constraint_broken_is_not_solved(how):
    solver = real_time(equality_problem(), how)
    solver.reset_initial_seed({"x": [2.0, 0.5]})  # far from the circle: the linearised step misses it
    x = np.asarray(solver.solve()["x"]).ravel()
    assert abs(x @ x - 1.0) > 1e-3  # the step's own answer breaks the circle ...
    assert not solver.did_solve()  # ... so it is no solution
    assert solver.status.failure == "constraints violated"
    assert "circle" in solver.status.status


@pytest.mark.parametrize("how", HOWS)
def test_converging_within_the_steps_is_a_converged_solve(how):
    solver = real_time(circle_problem(), how, steps=50)
    solver.reset_initial_seed({"x": [1.0, 1.0]})
    solver.reset_parameters({"t": TARGET})
    x = np.asarray(solver.solve()["x"]).ravel()
    assert solver.did_solve() and solver.stats()["converged"]
    assert "real-time" not in solver.status.status
    np.testing.assert_allclose(x, TARGET / np.linalg.norm(TARGET), atol=1e-8)


@pytest.mark.parametrize("how", HOWS)
def test_a_step_that_cannot_be_evaluated_fails_in_the_plugins_words(how):
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("c", optas.sqrt(x[0]) + optas.sumsqr(x))  # NaN for x₀ < 0
    b.add_leq_inequality_constraint("row", x[0] + x[1], 1.0)
    solver = real_time(b.build(), how)
    solver.reset_initial_seed({"x": [-1.0, 0.0]})
    solver.solve()
    assert not solver.did_solve()
    assert "real-time" not in solver.status.status
    assert solver.status.failure != "constraints violated"


@pytest.mark.parametrize("how", HOWS)
def test_an_infeasible_linearisation_is_no_solution(how):
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("c", optas.sumsqr(x))
    b.add_leq_inequality_constraint("impossible", optas.sumsqr(x) + 1.0, 0.0)  # ‖x‖² ≤ −1: nothing holds it
    solver = real_time(b.build(), how)
    solver.reset_initial_seed({"x": [0.0, 0.0]})  # zero gradient: the linearised row 1 ≤ 0 is infeasible
    solver.solve()
    assert not solver.did_solve()
    assert "impossible" in solver.status.status


def test_the_generated_loops_steps_are_the_interpreted_plugins():
    # one SQP step per solve from the last answer: the same iterates, to the compiler's rounding
    loop, chain = real_time(circle_problem(), "loop"), real_time(circle_problem(), "fast")
    x = np.array([1.0, 1.0])
    for _ in range(12):
        answers = []
        for solver in (loop, chain):
            solver.reset_initial_seed({"x": x})
            solver.reset_parameters({"t": TARGET})
            answers.append(np.asarray(solver.solve()["x"]).ravel())
            assert solver.did_solve(), solver.status
        np.testing.assert_allclose(answers[0], answers[1], rtol=0, atol=1e-12)
        x = answers[1]
    assert "compiled solver loop" in loop.status.status


@pytest.mark.parametrize("name", ["ipopt", "qrqp"])
def test_real_time_iterations_need_an_sqp_plugin(name):
    opt = circle_problem() if name == "ipopt" else _qp()
    with pytest.raises(ValueError, match="sqpmethod"):
        optas.CasADiSolver(opt).setup(name, real_time_iterations=1)


def test_auto_on_a_qp_refuses_real_time_iterations_and_says_why():
    with pytest.raises(ValueError, match="QP"):
        optas.CasADiSolver(_qp()).setup("auto", real_time_iterations=1)


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_a_bad_step_count_is_refused(bad):
    with pytest.raises((ValueError, TypeError), match="real_time_iterations"):
        optas.CasADiSolver(circle_problem()).setup("sqpmethod", real_time_iterations=bad)


def test_a_conflicting_max_iter_is_refused():
    with pytest.raises(ValueError, match="max_iter"):
        optas.CasADiSolver(circle_problem()).setup("sqpmethod", {"max_iter": 5}, real_time_iterations=1)


def test_auto_with_real_time_iterations_says_so():
    solver = optas.CasADiSolver(circle_problem()).setup("auto", real_time_iterations=1)
    assert "real-time iterations: 1 SQP step per solve" in repr(solver)
    assert solver.real_time_iterations == 1


def _qp():
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("c", optas.sumsqr(x - 1.0))
    b.add_leq_inequality_constraint("row", x[0] + x[1], 1.0)
    return b.build()


def solve_from_one_one(solver: optas.CasADiSolver, t: np.ndarray) -> np.ndarray:
    """``solver``'s answer from the seed (1, 1) at target ``t``: what each batch entry must equal."""
    solver.reset_initial_seed({"x": [1.0, 1.0]})
    solver.reset_parameters({"t": t})
    return np.asarray(solver.solve()["x"]).ravel()


def test_a_batch_of_real_time_iterations_gives_each_entrys_solve():
    solver = optas.CasADiSolver(circle_problem()).setup("sqpmethod", real_time_iterations=1, fast=True)
    targets = [np.array([0.6, 0.3]), np.array([-0.2, 0.5]), np.array([2.0, 0.0])]  # the last needs no step
    batch = solver.solve_batch([{"t": t} for t in targets], [{"x": [1.0, 1.0]}] * 3, engine="serial")
    for i, t in enumerate(targets):
        x = solve_from_one_one(solver, t)
        assert batch.success[i] == solver.did_solve()
        # not bitwise: qpOASES (sqpmethod's default QP) warm-starts from its previous solve, solve() alike
        np.testing.assert_allclose(np.asarray(batch[i]["x"]).ravel(), x, rtol=0, atol=1e-12)
    assert batch.success.all()


def test_a_batch_of_generated_real_time_steps_is_answered_by_the_map_as_each_entrys_solve():
    # the map's answers need no second solve alone: a step that ran is a real-time answer there too
    solver = real_time(circle_problem(), "loop")
    targets = [np.array([0.6, 0.3]), np.array([-0.2, 0.5]), np.array([2.0, 0.0]), np.array([0.1, -0.9])]
    batch = solver.solve_batch([{"t": t} for t in targets], [{"x": [1.0, 1.0]}] * len(targets), engine="serial")
    for i, t in enumerate(targets):
        x = solve_from_one_one(solver, t)
        assert batch.success[i] == solver.did_solve()
        np.testing.assert_allclose(np.asarray(batch[i]["x"]).ravel(), x, rtol=0, atol=1e-12)
        words = "real-time iteration" if "real-time" in solver.status.status else "KKT and bounds checked"
        assert words in batch.status[i] and "serial map" in batch.status[i], batch.status[i]
    assert "KKT and bounds checked" in batch.status[2]  # (2, 0) is outside the disc: one step reaches it
    assert sum("real-time iteration" in s for s in batch.status) >= 2
