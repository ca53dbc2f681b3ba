"""The builder states ``e² ≤ c`` (e linear in x, c ≥ 0 constant) as the linear ``|e| ≤ √c``."""

import casadi as cs
import numpy as np
import pytest

import optas
from optas.optimization import QuadraticCostLinearConstraints, QuadraticCostNonlinearConstraints


def _problem(square: bool, c: float = 0.25):
    builder = optas.OptimizationBuilder(T=1, tasks=[optas.TaskModel("m", 2)])
    y = builder.get_model_state("m", 0)
    target = builder.add_parameter("target", 2)
    builder.add_cost_term("dist", optas.sumsqr(y - target))
    e = y[0] + 2 * y[1] - 1.0
    if square:
        builder.add_leq_inequality_constraint("band", optas.sumsqr(e), c)
    else:
        builder.add_bound_inequality_constraint("band", -np.sqrt(c), e, np.sqrt(c))
    return builder.build()


def test_square_of_linear_becomes_linear_band():
    opt = _problem(square=True)
    assert type(opt) is QuadraticCostLinearConstraints
    (c,) = opt.constraints
    assert c.is_linear and not c.is_equality
    np.testing.assert_allclose(np.array(cs.DM(c.lb)).ravel(), [-0.5])
    np.testing.assert_allclose(np.array(cs.DM(c.ub)).ravel(), [0.5])


@pytest.mark.parametrize("target", [[3.0, 2.0], [0.2, 0.1], [-2.0, 0.5]])
def test_same_optimum_as_projection_onto_the_band(target):
    # Analytic optimum: project the target onto the band |a·y − 1| ≤ 0.5, a = (1, 2).
    a = np.array([1.0, 2.0])
    t = np.array(target)
    s = a @ t - 1.0
    expected = t - a * (np.sign(s) * max(abs(s) - 0.5, 0.0)) / (a @ a)
    solver = optas.CasADiSolver(_problem(square=True)).setup("qpoases", {"printLevel": "none"})
    solver.reset_parameters({"target": target})
    np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), expected, atol=1e-8)


def test_nonlinear_squares_are_left_alone():
    builder = optas.OptimizationBuilder(T=1, tasks=[optas.TaskModel("m", 2)])
    y = builder.get_model_state("m", 0)
    builder.add_cost_term("c", optas.sumsqr(y))
    builder.add_leq_inequality_constraint("circle", optas.sumsqr(y[0] * y[1]), 1.0)  # e = y0·y1 is not linear
    builder.add_leq_inequality_constraint("negative", optas.sumsqr(y[0]), -1.0)  # infeasible as written: kept
    opt = builder.build()
    assert type(opt) is QuadraticCostNonlinearConstraints
    assert [c.is_linear for c in opt.constraints] == [False, False]
