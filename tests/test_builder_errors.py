"""Bad input to the OptimizationBuilder gets a clear error; two builders never share state."""

from __future__ import annotations

import casadi as cs
import numpy as np
import pytest

import optas
from optas import optimization as O
from optas.exceptions import ShapeError, UnknownNameError


def _builder(T=3):
    pm = optas.TaskModel("point_mass", 2, time_derivs=[0, 1])
    return optas.OptimizationBuilder(T, tasks=[pm])


def test_duplicate_labels_are_rejected_by_namespace():
    b = _builder()
    x = b.add_decision_variables("x", 2)
    with pytest.raises(KeyError, match="'x'"):
        b.add_decision_variables("x")
    with pytest.raises(KeyError, match="'x'"):
        b.add_parameter("x")
    with pytest.raises(KeyError, match="point_mass/y/x"):
        b.add_parameter("point_mass/y/x")
    b.add_cost_term("goal", optas.sumsqr(x))
    with pytest.raises(KeyError, match="'goal'"):
        b.add_cost_term("goal", x[0])
    b.add_leq_inequality_constraint("goal", x[0], 1)  # a cost term and a constraint may share a label
    with pytest.raises(KeyError, match="'goal'"):
        b.add_equality_constraint("goal", x[1], 1)
    with pytest.raises(ValueError, match="model names must be unique"):
        optas.OptimizationBuilder(2, tasks=[optas.TaskModel("a", 1), optas.TaskModel("a", 2)])


def test_non_scalar_cost_term_names_label_and_shape():
    b = _builder()
    with pytest.raises(ShapeError, match=r"'bad'.*\(2, 3\)"):
        b.add_cost_term("bad", b.get_model_states("point_mass"))


def test_shapes_that_do_not_broadcast():
    b = _builder()
    Y = b.get_model_states("point_mass")  # 2×3
    with pytest.raises(ShapeError, match=r"'c'.*\(2, 3\).*\(3, 2\)"):
        b.add_leq_inequality_constraint("c", Y, cs.DM.ones(3, 2))
    with pytest.raises(ShapeError, match=r"'e'.*\(2, 3\).*\(4, 1\)"):
        b.add_equality_constraint("e", Y, np.zeros((4, 1)))
    with pytest.raises(ShapeError, match="'bnd'"):
        b.add_bound_inequality_constraint("bnd", [0, 0, 0], Y[:, 0], 1)
    # what does broadcast: a column against every column, a scalar, a row against a column of one length
    b.add_leq_inequality_constraint("col", Y, cs.DM([1, 2]))
    b.add_equality_constraint("vec", Y[0, :], cs.DM([1, 2, 3]))
    opt = b.build()
    c = next(c for c in opt.constraints if c.label == "col")
    assert c.size == 6
    np.testing.assert_allclose(np.asarray(cs.evalf(c.ub)).ravel(), [1, 2, 1, 2, 1, 2])


def test_unknown_model_name_lists_the_closest():
    b = _builder()
    with pytest.raises(UnknownNameError, match="point_mas.*closest valid names: 'point_mass'"):
        b.get_model_states("point_mas")


def test_time_derivative_not_given_to_the_model():
    b = _builder()
    with pytest.raises(ValueError, match=r"no time derivative 2.*time_derivs=\[0, 1\]"):
        b.get_model_states("point_mass", time_deriv=2)
    with pytest.raises(ValueError, match="no time derivative 2"):
        b.integrate_model_states("point_mass", 2, 0.1)


def test_horizon_too_short_for_the_highest_derivative():
    with pytest.raises(ValueError, match=r"T=2 is too small.*'acc'.*derivative 2"):
        optas.OptimizationBuilder(2, tasks=optas.TaskModel("acc", 1, time_derivs=[0, 2]))
    with pytest.raises(ValueError, match="positive integer"):
        optas.OptimizationBuilder(0)


def test_time_index_out_of_range():
    b = _builder(T=3)
    assert cs.is_equal(b.get_model_state("point_mass", -3), b.get_model_state("point_mass", 0))
    with pytest.raises(IndexError, match=r"t=3.*'point_mass'.*3 columns"):
        b.get_model_state("point_mass", 3)
    with pytest.raises(IndexError, match=r"t=-3.*2 columns"):
        b.fix_configuration("point_mass", time_deriv=1, t=-3)


def test_expression_from_another_builder_is_rejected():
    a, b = _builder(), _builder()
    xa = a.add_decision_variables("x", 2)
    xb = b.add_decision_variables("x", 2)
    with pytest.raises(ValueError, match="'mixed'.*not a decision variable or parameter of this builder"):
        b.add_cost_term("mixed", optas.sumsqr(xa + xb))
    with pytest.raises(ValueError, match="'c'.*this builder"):
        b.add_leq_inequality_constraint("c", xb, a.add_parameter("pa", 2))
    with pytest.raises(ValueError, match="'free'"):
        b.add_equality_constraint("free", xb[0], cs.SX.sym("loose"))


def test_other_bad_inputs():
    b = _builder()
    x = b.add_decision_variables("x", 2)
    with pytest.raises(ValueError, match="does not depend on any decision variable"):
        b.add_leq_inequality_constraint("const", b.add_parameter("p"), 1)
    with pytest.raises(TypeError, match="MX"):
        b.add_cost_term("mx", cs.MX.sym("m"))
    with pytest.raises(ValueError, match="'bad_shape'.*positive integer"):
        b.add_decision_variables("bad_shape", 0)
    with pytest.raises(ValueError, match="optimize_time"):
        b.get_dt()
    with pytest.raises(ValueError, match="needs dt"):
        b.integrate_model_states("point_mass", 1)
    with pytest.raises(ShapeError, match="init"):
        b.initial_configuration("point_mass", [1, 2, 3])
    with pytest.raises(TypeError, match="task model"):
        b.sphere_collision_avoidance_constraints("point_mass", ["obs"])
    assert x.shape == (2, 1)


def test_two_builders_never_share_state():
    a, b = _builder(), _builder()
    a.add_decision_variables("k", 2, is_discrete=True)
    xb = b.add_decision_variables("k", 2)  # same label in another builder is fine
    a.add_cost_term("c", optas.sumsqr(a.get_model_states("point_mass")))
    b.add_cost_term("c", optas.sumsqr(xb))
    opt_a, opt_b = a.build(), b.build()
    assert type(opt_a) is O.MixedIntegerNonlinearCostNonlinearConstrained
    assert type(opt_b) is O.QuadraticCostUnconstrained
    assert not any(opt_b.discrete()) and sum(opt_a.discrete()) == 2
    assert opt_a.decision_variables is not opt_b.decision_variables
    c = optas.OptimizationBuilder(1)
    c.add_decision_variables("k")
    assert not c.build().has_discrete_variables
