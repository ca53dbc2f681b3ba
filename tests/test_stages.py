"""The time-step layout of a trajectory problem, and fatrop solving it in step order.

fatrop's answers in step order are checked against IPOPT on the same problem (positions and
multipliers, which must come back in the problem's order with their signs); the layout against
the one written out by hand; each refusal names the entry that breaks the layout, and fatrop then
runs without one and still finds IPOPT's answer.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import optas
from optas.stages import NotStaged, stage_layout

T = 12
DT = 0.1
START, GOAL, OBSTACLE, RADIUS = np.zeros(2), np.array([2.0, 0.0]), np.array([1.0, 0.1]), 0.3


def point_mass(dynamics: str = "integrate", extra=None):
    """A 2-D point mass from START to GOAL past a disc: positions X (2×T), velocities V (2×(T−1))."""
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={1: ([-3.0, -3.0], [3.0, 3.0])})
    b = optas.OptimizationBuilder(T, tasks=pm)
    X, V = b.get_model_states("pm"), b.get_model_states("pm", 1)
    x0, goal, o = b.add_parameter("x0", 2), b.add_parameter("goal", 2), b.add_parameter("o", 2)
    b.add_equality_constraint("start", X[:, 0], x0)
    if dynamics == "integrate":
        b.integrate_model_states("pm", 1, dt=DT)
    elif dynamics == "swapped":  # the same rows with the other sign: coefficient −1 on x_{k+1}
        b.add_equality_constraint("dyn", X[:, :-1] + DT * V, X[:, 1:])
    elif dynamics == "scaled":
        b.add_equality_constraint("dyn", 2 * X[:, 1:], 2 * (X[:, :-1] + DT * V))
    elif dynamics == "parametric":  # a coefficient that is a parameter: no constant scale makes it +1
        c = b.add_parameter("c")
        b.add_equality_constraint("dyn", c * X[:, 1:], c * (X[:, :-1] + DT * V))
    b.enforce_model_limits("pm", 1)
    for t in range(T):
        b.add_geq_inequality_constraint(f"clear_{t}", optas.sumsqr(X[:, t] - o), RADIUS**2)
    b.add_cost_term("goal", 10 * optas.sumsqr(X[:, -1] - goal))
    b.add_cost_term("effort", 0.1 * optas.sumsqr(V))
    if extra is not None:
        extra(b, X, V)
    return b.build()


def solve(opt, name, **setup):
    solver = optas.CasADiSolver(opt).setup(name, warm_start_duals=True, **setup)
    below = np.vstack([np.linspace(0, 2, T), -0.4 * np.sin(np.linspace(0, np.pi, T))])
    solver.reset_initial_seed({"pm/y/x": below})
    solver.reset_parameters({"x0": START, "goal": GOAL, "o": OBSTACLE})
    out = solver.solve()
    assert solver.did_solve(), solver.status
    fast = setup.get("fast", False)
    lam_g = solver._fast_lam_g if fast else np.asarray(solver._lam_g).ravel()
    lam_x = solver._fast_lam_x if fast else np.asarray(solver._lam_x).ravel()
    return solver, np.asarray(out["pm/y"]), np.asarray(out["pm/dy"]), np.asarray(lam_g).ravel(), \
        np.asarray(lam_x).ravel()


def test_the_layout_is_the_one_written_out_by_hand():
    opt = point_mass()
    layout = stage_layout(opt)
    assert layout.nx == (2,) * T and layout.nu == (2,) * (T - 1) + (0,) and layout.ng == (1,) * T
    assert sorted(layout.x_order) == list(range(opt.nx)) and sorted(layout.g_order) == list(range(opt.ng))
    y, dy = opt.layout.x["pm/y/x"], opt.layout.x["pm/dy/x"]
    expected = []
    for k in range(T):
        expected += [y.start + 2 * k, y.start + 2 * k + 1]
        if k < T - 1:
            expected += [dy.start + 2 * k, dy.start + 2 * k + 1]
    assert layout.x_order.tolist() == expected
    names = [opt.g_row_name(int(r)) for r in layout.g_order]
    assert names[:3] == [names[0], names[1], "clear_0[0]"] and names[0].startswith("pm/y_integration")
    assert np.all(layout.g_scale == 1.0)


@pytest.mark.parametrize("fast", [False, True], ids=["interpreted", "fast"])
@pytest.mark.parametrize("dynamics", ["integrate", "swapped", "scaled"])
def test_fatrop_in_step_order_finds_ipopts_answer_and_multipliers(dynamics, fast):
    opt = point_mass(dynamics)
    scale = {"integrate": 1.0, "swapped": -1.0, "scaled": 0.5}[dynamics]
    assert np.all(stage_layout(opt).g_scale[:2] == scale)  # the dynamics rows come first
    _, X_ref, V_ref, lam_g_ref, lam_x_ref = solve(opt, "ipopt")
    solver, X, V, lam_g, lam_x = solve(opt, "fatrop", fast=fast)
    assert solver.stage_structure.startswith(f"{T} steps")
    assert "steps:" in repr(solver)
    assert np.min(np.linalg.norm(X - OBSTACLE[:, None], axis=0)) > RADIUS - 1e-6  # past the disc
    np.testing.assert_allclose(X, X_ref, atol=1e-6)
    np.testing.assert_allclose(V, V_ref, atol=1e-6)
    np.testing.assert_allclose(lam_g, lam_g_ref, atol=1e-5 * max(1.0, np.abs(lam_g_ref).max()))
    np.testing.assert_allclose(lam_x, lam_x_ref, atol=1e-5 * max(1.0, np.abs(lam_x_ref).max()))


def _couple_cost(b, X, V):
    b.add_cost_term("smooth", optas.sumsqr(X[:, 1:] - X[:, :-1]))


def _span_row(b, X, V):
    b.add_leq_inequality_constraint("span", X[0, 2] - X[0, 0], 5.0)


def _rate_limit(b, X, V):  # an inequality over two steps: a solver in step order would close it
    b.add_leq_inequality_constraint("rate", V[:, 1:] - V[:, :-1], 0.5)


def _shared_variable(b, X, V):
    s = b.add_decision_variables("slack", 1)
    b.add_cost_term("slack", optas.sumsqr(s))


@pytest.mark.parametrize("dynamics, extra, words", [
    ("integrate", _couple_cost, "the cost or a nonlinear row couples steps"),
    ("integrate", _span_row, "row span[0] couples steps 0 and 2"),
    ("integrate", _shared_variable, "decision variable 'slack' has 1 column"),
    ("integrate", _rate_limit, "row rate[0] couples steps 0 and 1 and is an inequality"),
    ("parametric", None, "row dyn[0]: its next state enters nonlinearly or with a parameter-dependent"),
], ids=["cost over two steps", "row over three steps", "shared variable", "rate limit", "parametric dynamics"])
def test_a_problem_without_a_step_layout_is_refused_in_words(dynamics, extra, words):
    opt = point_mass(dynamics, extra)
    with pytest.raises(NotStaged, match=re.escape(words)):
        opt.stage_layout()
    with pytest.raises(NotStaged, match=re.escape(words)):  # the refusal is kept with the problem, not recomputed
        opt.stage_layout()


def test_fatrop_without_a_layout_says_why_and_still_finds_ipopts_answer():
    opt = point_mass("integrate", _span_row)
    _, X_ref, _, _, _ = solve(opt, "ipopt")
    solver, X, _, _, _ = solve(opt, "fatrop")
    assert solver.stage_structure == "none (row span[0] couples steps 0 and 2)"
    np.testing.assert_allclose(X, X_ref, atol=1e-6)


def test_a_structure_given_by_the_caller_is_left_alone():
    solver = optas.CasADiSolver(point_mass()).setup("fatrop", {"structure_detection": "none"})
    assert solver.stage_structure == ""


def test_a_batch_in_step_order_gives_each_entrys_solve():
    opt = point_mass()
    solver = optas.CasADiSolver(opt).setup("fatrop")
    below = np.vstack([np.linspace(0, 2, T), -0.4 * np.sin(np.linspace(0, np.pi, T))])
    params = [{"x0": START, "goal": g, "o": OBSTACLE} for g in ([2.0, 0.0], [2.0, 0.2], [1.8, -0.1])]
    batch = solver.solve_batch(params, [{"pm/y/x": below}] * len(params), engine="serial")
    assert all(batch.success)
    for i, p in enumerate(params):  # the reference: the same solver, one entry at a time
        solver.reset_initial_seed({"pm/y/x": below})
        solver.reset_parameters(p)
        np.testing.assert_array_equal(np.asarray(batch[i]["pm/y"]), np.asarray(solver.solve()["pm/y"]))


@pytest.mark.parametrize("fast", [False, True])
def test_fatrop_says_why_it_stopped(fast):
    # fatrop's own return flag, not CasADi's "1" for every failure: an iteration limit is named as one
    opt = point_mass()
    solver = optas.CasADiSolver(opt).setup("fatrop", {"fatrop": {"max_iter": 2}}, fast=fast)
    below = np.vstack([np.linspace(0, 2, T), -0.4 * np.sin(np.linspace(0, np.pi, T))])
    solver.reset_initial_seed({"pm/y/x": below})
    solver.reset_parameters({"x0": START, "goal": GOAL, "o": OBSTACLE})
    solver.solve()
    assert not solver.did_solve()
    assert solver.status.status.startswith("maximum iterations"), solver.status
    assert "maximum iterations reached (fatrop return flag 1)" in solver.stats()["return_status"]
