"""‖e‖² = 0 with e linear is stated as e = 0 (OptimizationBuilder.add_equality_constraint).

References: the feasible set of ``Σ eᵢ² = 0`` is ``e = 0`` (so a solution must
put every ``eᵢ`` at zero: checked on the solutions), and the published
mixed-integer point-mass planner, written as published, which the published
package's bonmin run fails on (MINLP_ERROR) and which must solve here.
"""

from __future__ import annotations

import casadi as cs
import numpy as np
import pytest

import optas

RNG = np.random.default_rng(3)
BONMIN_QUIET = {"bonmin.print_level": 0, "print_time": 0, "bonmin.bb_log_level": 0, "bonmin.nlp_log_level": 0}


def _bounds(opt, p):
    lbx, ubx, lbg, ubg = opt.bounds_function()(p)
    return [np.asarray(v, dtype=float).ravel() for v in (lbx, ubx, lbg, ubg)]


def _point_mass(T=4, time_derivs=(0, 1)):
    pm = optas.TaskModel("pm", 2, time_derivs=list(time_derivs))
    b = optas.OptimizationBuilder(T, tasks=pm)
    return b, b.get_model_states("pm"), b.add_parameter("goal", 2)


@pytest.mark.parametrize("form", ["lhs", "rhs_zero", "lhs_zero", "weighted", "halved", "negated", "dot"])
def test_squared_norm_of_linear_is_zero_becomes_linear(form):
    b, X, goal = _point_mass()
    e = goal - X[:, -1]
    lhs, rhs = {"lhs": (optas.sumsqr(e), None), "rhs_zero": (optas.sumsqr(e), 0.0),
                "lhs_zero": (0.0, optas.sumsqr(e)), "weighted": (3.0 * optas.sumsqr(e), None),
                "halved": (optas.sumsqr(e) / 2.0, None), "negated": (-optas.sumsqr(e), 0),
                "dot": (cs.dot(e, e), cs.DM(0.0))}[form]
    b.add_equality_constraint("goal", lhs, rhs)
    b.initial_configuration("pm", [0.0, 0.0])
    b.integrate_model_states("pm", time_deriv=1, dt=0.5)
    b.add_cost_term("effort", optas.sumsqr(b.get_model_states("pm", time_deriv=1)))
    opt = b.build()
    assert type(opt).__name__ == "QuadraticCostLinearConstraints"  # a QP, as if written X[:, -1] == goal
    gv = RNG.normal(size=2)
    lbx, ubx, _, _ = _bounds(opt, gv)
    last = [opt.nx - 2 * 3 - 2, opt.nx - 2 * 3 - 1]  # pm/y is 2×T, stacked first: its last column
    np.testing.assert_allclose(lbx[last], gv, atol=1e-15)
    np.testing.assert_allclose(ubx[last], gv, atol=1e-15)
    solver = optas.CasADiSolver(opt).setup("qrqp", {"print_iter": False, "print_header": False})
    solver.reset_parameters({"goal": gv})
    sol = solver.solve()
    assert solver.did_solve()
    np.testing.assert_allclose(np.asarray(sol["pm/y"])[:, -1], gv, atol=1e-9)
    # least effort from 0 to the goal in 3 Euler steps of 0.5 s: one constant velocity
    np.testing.assert_allclose(np.asarray(sol["pm/dy"]), np.outer(gv / 1.5, np.ones(3)), atol=1e-9)


def test_rows_that_are_not_single_variables_stay_general_rows():
    b, X, goal = _point_mass(time_derivs=[0])
    b.add_equality_constraint("sum", optas.sumsqr(X[0, 1] + X[1, 1] - goal[0]) + optas.sumsqr(X[0, 2] - X[1, 2]))
    b.add_cost_term("c", optas.sumsqr(X - 1.0))
    opt = b.build()
    assert opt.is_constraints_linear() and opt.ng == 2
    solver = optas.CasADiSolver(opt).setup("qrqp", {"print_iter": False, "print_header": False})
    solver.reset_parameters({"goal": [0.5, 0.0]})
    Y = np.asarray(solver.solve()["pm/y"])
    assert solver.did_solve()
    # min Σ(y − 1)² with y01 + y11 = 0.5 and y02 = y12: the closest points, analytically
    np.testing.assert_allclose(Y[:, 1], [0.25, 0.25], atol=1e-9)
    np.testing.assert_allclose(Y[:, 2], [1.0, 1.0], atol=1e-9)


@pytest.mark.parametrize("form", ["sphere", "difference", "nonlinear_terms", "mixed_signs"])
def test_other_sums_of_squares_stay_nonlinear(form):
    b, X, goal = _point_mass()
    x = X[:, 1]
    lhs, rhs = {"sphere": (optas.sumsqr(x), 1.0),  # ‖x‖² = 1 is a circle, not x = 0
                "difference": (optas.sumsqr(x) - optas.sumsqr(X[:, 2]), None),
                "nonlinear_terms": (optas.sumsqr(optas.sin(x)), None),
                "mixed_signs": (x[0] ** 2 - 2.0 * x[1] ** 2, None)}[form]
    b.add_equality_constraint("c", lhs, rhs)
    opt = b.build()
    assert not opt.is_constraints_linear() and opt.ng == 1


def test_reduce_constraint_of_a_linear_block_is_the_block():
    b, X, goal = _point_mass()
    b.add_equality_constraint("reduced", X[:, -1], goal, reduce_constraint=True)
    b.add_equality_constraint("reduced_general", X[0, 1] + X[1, 1], goal[0], reduce_constraint=True)
    b.add_equality_constraint("reduced_nonlinear", optas.sin(X[:, 2]), goal, reduce_constraint=True)
    opt = b.build()
    lin = {c.label: c for c in opt.constraints}
    assert lin["reduced"].is_linear and lin["reduced"].bound_indexes is not None  # x_T == goal, as bounds
    assert lin["reduced_general"].is_linear and lin["reduced_general"].size == 1
    assert not lin["reduced_nonlinear"].is_linear and lin["reduced_nonlinear"].size == 1  # one ‖·‖² row, as before


# ------------------------------------------------------------- mixed integer


def published_mixed_integer_planner(goal_form: str, T: int = 15, dt: float = 0.1):
    """The published package's mixed-integer point-mass planner, stated as it states it.

    A point mass (position and velocity limits) goes from ``init`` to
    ``goal`` around a disc, its acceleration an integer control in
    {-1, 0, 1} × 10 m/s², starting and ending at rest. ``goal_form``:
    ``"sumsqr"`` (published: ``sumsqr(goal − x_T) == 0``) or ``"equal"``
    (``x_T == goal``).
    """
    pm = optas.TaskModel("point_mass", 2, time_derivs=[0, 1], dlim={0: [-1.5, 1.5], 1: [-5.0, 5.0]})
    control = optas.TaskModel("control", 2, time_derivs=[0], dlim={0: [-1, 1]}, is_discrete=True)
    b = optas.OptimizationBuilder(T, tasks=[pm, control], derivs_align=True)
    init, goal = b.add_parameter("init", 2), b.add_parameter("goal", 2)
    b.enforce_model_limits("point_mass", time_deriv=0)
    b.enforce_model_limits("point_mass", time_deriv=1)
    b.enforce_model_limits("control", time_deriv=0)
    b.integrate_model_states("point_mass", time_deriv=1, dt=dt)
    for t in range(T - 1):
        b.add_equality_constraint(f"velocity_{t}", b.get_model_state("point_mass", t + 1, time_deriv=1),
                                  b.get_model_state("point_mass", t, time_deriv=1)
                                  + dt * 10.0 * b.get_model_state("control", t))
    b.fix_configuration("point_mass", config=init)
    b.fix_configuration("point_mass", time_deriv=1)
    b.fix_configuration("control")
    b.add_equality_constraint("final_velocity", b.get_model_state("point_mass", -1, time_deriv=1))
    X = b.get_model_states("point_mass")
    for i in range(T):
        b.add_geq_inequality_constraint(f"obstacle_{i}", optas.sumsqr([0.0, 0.0] - X[:, i]), 0.3 ** 2)
    if goal_form == "sumsqr":
        b.add_equality_constraint("final_state", optas.sumsqr(goal - X[:, -1]))
    else:
        b.add_equality_constraint("final_state", X[:, -1], goal)
    b.add_cost_term("minimize_velocity", 1e-6 / T * optas.sumsqr(b.get_model_states("point_mass", time_deriv=1)))
    return b.build()


def test_published_mixed_integer_goal_is_the_equal_form():
    published, equal = published_mixed_integer_planner("sumsqr"), published_mixed_integer_planner("equal")
    assert (published.nx, published.ng) == (equal.nx, equal.ng)
    p = np.array([-1.0, -1.0, 1.0, 1.0])
    for a, b in zip(_bounds(published, p), _bounds(equal, p)):
        np.testing.assert_array_equal(a, b)


def test_published_mixed_integer_planner_solves_with_bonmin():
    T, dt = 15, 0.1
    opt = published_mixed_integer_planner("sumsqr", T, dt)
    assert type(opt).__name__ == "MixedIntegerNonlinearCostNonlinearConstrained"
    solver = optas.CasADiSolver(opt).setup("bonmin", BONMIN_QUIET)
    solver.reset_parameters({"init": [-1, -1], "goal": [1, 1]})
    sol = solver.solve()
    assert solver.did_solve()
    X, dX, U = (np.asarray(sol[k]) for k in ("point_mass/y", "point_mass/dy", "control/y"))
    np.testing.assert_allclose(X[:, 0], [-1, -1], atol=1e-8)
    np.testing.assert_allclose(X[:, -1], [1, 1], atol=1e-6)  # the goal the published run never reaches
    np.testing.assert_allclose(dX[:, [0, -1]], 0.0, atol=1e-6)
    np.testing.assert_allclose(U, np.round(U), atol=1e-6)  # integer controls
    assert set(np.round(U).ravel()) <= {-1.0, 0.0, 1.0}
    np.testing.assert_allclose(X[:, 1:], X[:, :-1] + dt * dX[:, :-1], atol=1e-6)  # Euler
    np.testing.assert_allclose(dX[:, 1:], dX[:, :-1] + dt * 10.0 * U[:, :-1], atol=1e-6)
    assert np.linalg.norm(X, axis=0).min() >= 0.3 - 1e-6  # clear of the disc
    assert np.abs(X).max() <= 1.5 + 1e-6 and np.abs(dX).max() <= 5.0 + 1e-6


def test_our_mixed_integer_planner_with_the_goal_as_a_squared_norm(tmp_path, monkeypatch):
    # optas.examples.mixed_integer states its goal with fix_configuration; the same plan with
    # the goal written the published way, sumsqr(goal − y_T) == 0, must solve to the same answer.
    from optas.examples import mixed_integer

    original = optas.OptimizationBuilder.fix_configuration

    def goal_as_squared_norm(self, name, config=None, time_deriv=0, t=0):
        if t == -1:
            self.add_equality_constraint("goal_sumsqr", optas.sumsqr(cs.DM(config) - self.get_model_state(name, -1)))
            return
        original(self, name, config, time_deriv, t)

    baseline = mixed_integer.run(quick=True, out=str(tmp_path / "a"))
    monkeypatch.setattr(optas.OptimizationBuilder, "fix_configuration", goal_as_squared_norm)
    m = mixed_integer.run(quick=True, out=str(tmp_path / "b"))
    assert m["solved"] and m["problem_type"].startswith("MixedInteger")
    assert m["final_error_m"] < 1e-6 and m["max_penetration_m"] < 1e-6 and m["integrality_gap"] < 1e-6
    assert abs(m["final_error_m"] - baseline["final_error_m"]) < 1e-6
