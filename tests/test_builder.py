"""OptimizationBuilder and the problem it builds: structure, standard form, QP/NLP data.

References are independent: NumPy recomputations of the stated formulas and
hand-derived matrices, never numbers the code printed about itself.
"""

from __future__ import annotations

import casadi as cs
import numpy as np
import pytest

import optas
from optas import optimization as O
from optas.exceptions import ShapeError
from robot_paths import kuka_lwr

RNG = np.random.default_rng(7)


def _f(fun, *args):
    out = fun(*args)
    return np.asarray(cs.DM(out).full()) if not isinstance(out, (list, tuple)) else [np.asarray(o.full()) for o in out]


def _constraint(opt, label):
    return next(c for c in opt.constraints if c.label == label)


def _eval(opt, expr, x, p):
    return np.asarray(cs.Function("e", [opt.x, opt.p], [expr])(x, p).full())


# ------------------------------------------------------------------ variables


def test_task_model_variables_and_parameters_shapes():
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1, 2])
    b = optas.OptimizationBuilder(5, tasks=pm)
    assert b.get_model_names() == ["pm"]
    assert b.get_model_states("pm").shape == (2, 5)
    assert b.get_model_states("pm", 1).shape == (2, 4)
    assert b.get_model_states("pm", time_deriv=2).shape == (2, 3)
    assert b.get_model_state("pm", -1, 1).shape == (2, 1)
    X = b.add_decision_variables("z", 3, 4)
    P = b.add_parameter("w", 2, 3)
    assert X.shape == (3, 4) and P.shape == (2, 3)
    b.add_cost_term("c", optas.sumsqr(X) + optas.sumsqr(b.get_model_states("pm")))
    opt = b.build()
    assert list(opt.decision_variables) == ["pm/y/x", "pm/dy/x", "pm/ddy/x", "z"]
    assert list(opt.parameters) == ["w"]
    assert (opt.nx, opt.np) == (10 + 8 + 6 + 12, 6)
    # column-major stacking in insertion order
    assert cs.is_equal(opt.x[10 + 8 + 6 + 1], X[1, 0])
    assert cs.is_equal(opt.x[0:2], b.get_model_state("pm", 0))


def test_derivs_align_gives_every_order_T_columns():
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1, 2])
    b = optas.OptimizationBuilder(3, tasks=[pm], derivs_align=True)
    for d in (0, 1, 2):
        assert b.get_model_states("pm", d).shape == (2, 3)
    with pytest.raises(ValueError, match="too small"):
        optas.OptimizationBuilder(2, tasks=[optas.TaskModel("pm", 2, time_derivs=[0, 1, 2])])
    optas.OptimizationBuilder(1, tasks=[optas.TaskModel("pm", 2, time_derivs=[0, 1, 2])], derivs_align=True)


@pytest.mark.parametrize("align", [False, True])
def test_robot_states_and_parameters_merge_parameter_joints(align):
    robot = optas.RobotModel(urdf_filename=kuka_lwr(), name="kuka", time_derivs=[0, 1],
                             param_joints=["lwr_arm_3_joint"])
    T = 4
    b = optas.OptimizationBuilder(T, robots=robot, derivs_align=align)
    n1 = T if align else T - 1
    assert b.get_model_states("kuka").shape == (6, T)
    assert b.get_model_parameters("kuka").shape == (1, T)
    assert b.get_model_parameters("kuka", 1).shape == (1, n1)
    assert b.get_model_parameter("kuka", 2).shape == (1, 1)
    for d, n in ((0, T), (1, n1)):
        full = b.get_robot_states_and_parameters("kuka", d)
        assert full.shape == (7, n)
        X, P = b.get_model_states("kuka", d), b.get_model_parameters("kuka", d)
        assert cs.is_equal(full[3, :], P[0, :])
        assert cs.is_equal(full[[0, 1, 2, 4, 5, 6], :], X)
    opt = b.build()
    assert set(opt.decision_variables) == {"kuka/q/x", "kuka/dq/x"}
    assert set(opt.parameters) == {"kuka/q/p", "kuka/dq/p"}


# -------------------------------------------------------------- problem types


def _typed(cost, constraint=None, discrete=False):
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2, is_discrete=False)
    p = b.add_parameter("p", 2)
    if discrete:
        b.add_decision_variables("k", 1, is_discrete=True)
    b.add_cost_term("cost", cost(x, p))
    if constraint is not None:
        constraint(b, x, p)
    return b.build()


QUAD = lambda x, p: cs.sin(p[0]) * optas.sumsqr(x - p) + x[0] * x[1] * cs.exp(p[1])  # noqa: E731 (quadratic in x)
NONQ = lambda x, p: cs.cos(x[0]) + x[1] ** 4  # noqa: E731
LIN = lambda b, x, p: b.add_leq_inequality_constraint("lin", cs.cos(p[0]) * x[0] + x[1], p[1] ** 2)  # noqa: E731
NLIN = lambda b, x, p: b.add_leq_inequality_constraint("nl", optas.sumsqr(x), 1)  # noqa: E731


@pytest.mark.parametrize("cost,constraint,discrete,cls", [
    (QUAD, None, False, O.QuadraticCostUnconstrained),
    (QUAD, LIN, False, O.QuadraticCostLinearConstraints),
    (QUAD, NLIN, False, O.QuadraticCostNonlinearConstraints),
    (NONQ, None, False, O.NonlinearCostUnconstrained),
    (NONQ, LIN, False, O.NonlinearCostLinearConstraints),
    (NONQ, NLIN, False, O.NonlinearCostNonlinearConstraints),
    (QUAD, LIN, True, O.MixedIntegerNonlinearCostNonlinearConstrained),
])
def test_problem_type_for_each_of_the_seven_cases(cost, constraint, discrete, cls):
    opt = _typed(cost, constraint, discrete)
    assert type(opt) is cls
    assert opt.is_cost_quadratic() == (cost is QUAD)
    if constraint is not None and not discrete:
        assert opt.is_constraints_linear() == (constraint is LIN)


def test_bounds_alone_are_linear_constraints_and_no_cost_is_quadratic():
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 3)
    b.add_bound_inequality_constraint("box", -1, x, 2)
    assert type(b.build()) is O.QuadraticCostLinearConstraints


# ------------------------------------------------------------- standard form


def test_quadratic_cost_matches_xPx_plus_qx():
    n, m = 4, 3
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", n)
    p = b.add_parameter("p", m)
    W = RNG.normal(size=(n, n))
    W = W @ W.T
    G = RNG.normal(size=(n, m))
    b.add_cost_term("quad", x.T @ cs.DM(W) @ x)
    b.add_cost_term("lin", cs.sin(p[0]) * cs.dot(cs.DM(G) @ p, x))
    b.add_cost_term("const", cs.cos(p[1]) + p[2] ** 2)
    b.add_cost_term("pquad", p[2] ** 2 * x[0] * x[1])
    opt = b.build()
    assert type(opt) is O.QuadraticCostUnconstrained
    for _ in range(3):
        xv, pv = RNG.normal(size=n), RNG.normal(size=m)
        P, q = _f(opt.P, pv), _f(opt.q, pv).ravel()
        # independent reference for P and q, derived by hand
        P_ref = W.copy()
        P_ref[0, 1] += 0.5 * pv[2] ** 2
        P_ref[1, 0] += 0.5 * pv[2] ** 2
        q_ref = np.sin(pv[0]) * G @ pv
        np.testing.assert_allclose(P, P_ref, atol=1e-12)
        np.testing.assert_allclose(q, q_ref, atol=1e-12)
        c = np.cos(pv[1]) + pv[2] ** 2
        np.testing.assert_allclose(xv @ P @ xv + q @ xv + c, float(opt.f(xv, pv)), rtol=1e-12)
    assert isinstance(opt.P(pv), cs.DM) and opt.P.sparsity_out(0).nnz() == n * n


def test_linear_constraints_as_A_x_plus_b_and_bounds_detected():
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 3)
    y = b.add_decision_variables("y", 2)
    p = b.add_parameter("p", 2)
    M = RNG.normal(size=(2, 3))
    b.add_leq_inequality_constraint("Mx", cs.DM(M) @ x + p[0] * y, cs.vertcat(1, p[1]))
    b.add_equality_constraint("sum", cs.sum1(x), cs.cos(p[0]))
    b.add_bound_inequality_constraint("ybox", p[0] - 1, y, 2.0)
    b.add_geq_inequality_constraint("x0", x[0], -3.0)
    b.add_cost_term("c", optas.sumsqr(x) + optas.sumsqr(y))
    opt = b.build()
    assert type(opt) is O.QuadraticCostLinearConstraints
    # bare-variable blocks become bounds; others are general linear rows, equalities once
    assert opt.ng == opt.nlin == 3
    np.testing.assert_array_equal(opt.is_equality_row, [False, False, True])
    np.testing.assert_array_equal(opt.bounded, [True, False, False, True, True])
    pv = RNG.normal(size=2)
    lbx, ubx, lbg, ubg = (v.ravel() for v in _f(opt.bounds_function(), pv))
    np.testing.assert_allclose(lbx, [-3, -np.inf, -np.inf, pv[0] - 1, pv[0] - 1])
    np.testing.assert_allclose(ubx, [np.inf, np.inf, np.inf, 2, 2])
    assert lbg[2] == ubg[2] == pytest.approx(np.cos(pv[0]))
    np.testing.assert_allclose(ubg[:2], [1, pv[1]])
    assert np.all(np.isneginf(lbg[:2]))
    A, bb = _f(opt.A, pv), _f(opt.b, pv).ravel()
    A_ref = np.zeros((3, 5))
    A_ref[:2, :3] = M
    A_ref[:2, 3:] = pv[0] * np.eye(2)
    A_ref[2, :3] = 1
    np.testing.assert_allclose(A, A_ref, atol=1e-12)
    np.testing.assert_allclose(bb, 0, atol=1e-12)
    xv = RNG.normal(size=5)
    np.testing.assert_allclose(A @ xv + bb, _f(opt.g_function(), xv, pv).ravel(), atol=1e-12)
    assert opt.A.sparsity_out(0).nnz() == 2 * 3 + 2 + 3  # sparse, no dense fill


def test_equalities_stay_equalities_in_every_form():
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 3)
    p = b.add_parameter("p", 3)
    b.add_equality_constraint("lin", x[0] + x[1], p[0])
    b.add_equality_constraint("nl", x[2] ** 2 + x[0], p[1:3])  # 2 rows against a 2-vector
    b.add_equality_constraint("red", optas.sin(x), p, reduce_constraint=True)  # nonlinear: one row ‖·‖² = 0
    b.add_equality_constraint("red_lin", x, p, reduce_constraint=True)  # linear: stays x == p (bounds)
    b.add_cost_term("c", optas.sumsqr(x))
    opt = b.build()
    assert opt.ng == 1 + 2 + 1
    assert opt.is_equality_row.all()
    pv = RNG.normal(size=3)
    lbx, ubx, lbg, ubg = _f(opt.bounds_function(), pv)
    # red_lin fixes x, so no decision can change a row (optas.bounds): they are left out of the NLP and
    # checked at the answer against their own bounds, lb = ub
    assert opt.measured_rows.all()
    assert np.all(lbg == -np.inf) and np.all(ubg == np.inf)
    short, _ = (np.asarray(v).ravel() for v in opt.fixed_rows_function()(pv, pv))
    np.testing.assert_allclose(short, np.abs([pv[1], pv[2] ** 2 + pv[0] - pv[1], pv[2] ** 2 + pv[0] - pv[2],
                                              np.sum((np.sin(pv) - pv) ** 2)]), rtol=1e-12)
    np.testing.assert_array_equal(lbx.ravel(), pv)
    np.testing.assert_array_equal(ubx.ravel(), pv)
    # the published containers: equalities as g − b = 0, one row each
    assert opt.lin_eq_constraints["lin"].numel() == 1 and opt.lin_eq_constraints["red_lin"].numel() == 3
    assert opt.eq_constraints["nl"].numel() == 2 and opt.eq_constraints["red"].numel() == 1
    assert not opt.lin_ineq_constraints and not opt.ineq_constraints
    xv = RNG.normal(size=3)
    np.testing.assert_allclose(_eval(opt, opt.eq_constraints["red"], xv, pv), np.sum((np.sin(xv) - pv) ** 2))
    np.testing.assert_allclose(_eval(opt, opt.lin_eq_constraints["red_lin"], xv, pv).ravel(), xv - pv)


def test_published_inequality_layout_is_geq_zero():
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    p = b.add_parameter("p")
    b.add_bound_inequality_constraint("two_sided", cs.DM([-1, -np.inf]), x[0] + x[1], cs.vertcat(p, 4))
    b.add_leq_inequality_constraint("nl", x[0] ** 2, p)
    opt = b.build()
    xv, pv = RNG.normal(size=2), np.array([0.3])
    s = xv.sum()
    # two_sided broadcasts to 2 rows: lower bounds (−1, −inf), upper (p, 4) → 3 finite sides
    np.testing.assert_allclose(_eval(opt, opt.lin_ineq_constraints["two_sided"], xv, pv).ravel(),
                               [s + 1, pv[0] - s, 4 - s])
    np.testing.assert_allclose(_eval(opt, opt.ineq_constraints["nl"], xv, pv).ravel(), [pv[0] - xv[0] ** 2])


def test_nlp_derivatives_are_sparse_and_correct():
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 5)
    p = b.add_parameter("p")
    b.add_cost_term("c", cs.sum1(cs.exp(x)) * p + x[0] * x[4])
    b.add_leq_inequality_constraint("chain", x[:-1] ** 2 + x[1:], p)
    b.add_equality_constraint("lin", x[0] - 2 * x[2], 0)
    opt = b.build()
    d = opt.nlp_derivatives()
    assert d.jac_g is opt.nlp_derivatives().jac_g  # built once
    xv, pv = RNG.normal(size=5), np.array([1.7])
    J = d.jac_g(xv, pv)
    assert J.nnz() < opt.ng * opt.nx
    # reference: rows in the order of g (linear rows first)
    J_ref = np.zeros((5, 5))
    J_ref[0, 0], J_ref[0, 2] = 1, -2
    for i in range(4):
        J_ref[1 + i, i] = 2 * xv[i]
        J_ref[1 + i, i + 1] = 1
    np.testing.assert_allclose(J.full(), J_ref, atol=1e-12)
    grad_ref = np.exp(xv) * pv[0]
    grad_ref[0] += xv[4]
    grad_ref[4] += xv[0]
    np.testing.assert_allclose(d.grad_f(xv, pv).full().ravel(), grad_ref, atol=1e-12)
    sigma, lam = 0.8, RNG.normal(size=opt.ng)
    H = d.hess_lag(xv, pv, sigma, lam)
    H_ref = np.diag(sigma * pv[0] * np.exp(xv))
    H_ref[0, 4] = H_ref[4, 0] = sigma
    H_ref[np.arange(4), np.arange(4)] += 2 * lam[1:]
    np.testing.assert_allclose(H.full(), H_ref, atol=1e-12)
    assert H.sparsity().is_symmetric() and H.nnz() < 25


# ----------------------------------------------------------- common constraints


@pytest.mark.parametrize("dt_kind", ["number", "vector", "parameter"])
def test_euler_integration_residuals(dt_kind):
    T = 5
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1])
    b = optas.OptimizationBuilder(T, tasks=pm)
    dt_v = {"number": np.full(T - 1, 0.1), "vector": np.linspace(0.1, 0.4, T - 1)}.get(dt_kind)
    dt = {"number": 0.1, "vector": dt_v, "parameter": None}[dt_kind]
    if dt_kind == "parameter":
        dt = b.add_parameter("dt", T - 1)
        dt_v = RNG.uniform(0.05, 0.5, size=T - 1)
    b.integrate_model_states("pm", 1, dt)
    opt = b.build()
    (c,) = opt.constraints
    assert c.is_equality and c.is_linear and c.size == 2 * (T - 1)
    Y, dY = RNG.normal(size=(2, T)), RNG.normal(size=(2, T - 1))
    xv = np.concatenate([Y.ravel(order="F"), dY.ravel(order="F")])
    pv = dt_v if dt_kind == "parameter" else np.zeros(0)
    res = _eval(opt, c.g - c.lb, xv, pv).reshape(2, T - 1, order="F")
    np.testing.assert_allclose(res, Y[:, 1:] - Y[:, :-1] - dt_v * dY, atol=1e-12)


def test_second_order_integration_uses_the_first_steps():
    T = 4
    pm = optas.TaskModel("pm", 1, time_derivs=[0, 1, 2])
    b = optas.OptimizationBuilder(T, tasks=pm)
    dt = np.array([0.1, 0.2, 0.3])
    b.integrate_model_states("pm", 2, dt)
    (c,) = b.build().constraints
    assert c.size == 2  # dy has T−1 = 3 columns: 2 steps use dt[0], dt[1]
    with pytest.raises(ShapeError, match="dt"):
        b.integrate_model_states("pm", 1, [0.1, 0.2])


def test_enforce_model_limits_safe_frac_shrinks_about_the_middle():
    pm = optas.TaskModel("pm", 3, dlim={0: ([-1.0, 0.0, -np.inf], [3.0, 2.0, 5.0])})
    b = optas.OptimizationBuilder(2, tasks=pm)
    b.enforce_model_limits("pm", safe_frac=0.5)
    lbx, ubx, _, _ = (v.ravel() for v in _f(b.build().bounds_function(), np.zeros(0)))
    np.testing.assert_allclose(lbx, np.tile([0.0, 0.5, -np.inf], 2))
    np.testing.assert_allclose(ubx, np.tile([2.0, 1.5, 5.0], 2))
    b2 = optas.OptimizationBuilder(2, tasks=optas.TaskModel("pm", 3, dlim={0: (-1, 1)}))
    lo = b2.add_parameter("lo", 3)
    b2.enforce_model_limits("pm", lo=lo, up=4.0, safe_frac=0.5)
    lv = np.array([0.0, 1.0, 2.0])
    lbx, ubx, _, _ = (v.ravel() for v in _f(b2.build().bounds_function(), lv))
    np.testing.assert_allclose(lbx, np.tile(lv + 0.25 * (4 - lv), 2))
    np.testing.assert_allclose(ubx, np.tile(4 - 0.25 * (4 - lv), 2))
    with pytest.raises(ValueError, match="safe_frac"):
        b2.enforce_model_limits("pm", safe_frac=1.5)


def test_robot_limits_initial_and_fixed_configuration():
    robot = optas.RobotModel(urdf_filename=kuka_lwr(), name="kuka", time_derivs=[0, 1],
                             param_joints=["lwr_arm_3_joint"])
    b = optas.OptimizationBuilder(3, robots=[robot])
    b.enforce_model_limits("kuka", 0)
    b.enforce_model_limits("kuka", 1, safe_frac=0.9)
    q0 = np.linspace(-0.3, 0.3, 7)
    b.initial_configuration("kuka", q0)  # full ndof vector: parameter joint dropped
    b.fix_configuration("kuka", [0.1] * 6, time_deriv=1, t=-1)
    opt = b.build()
    assert type(opt) is O.QuadraticCostLinearConstraints and opt.ng == 0
    lbx, ubx, _, _ = (v.ravel() for v in _f(opt.bounds_function(), np.zeros(opt.np)))
    lo = np.asarray(robot.lower_optimized_joint_limits).ravel()
    up = np.asarray(robot.upper_optimized_joint_limits).ravel()
    vel = np.asarray(robot.velocity_optimized_joint_limits).ravel()
    np.testing.assert_allclose(lbx[:6], np.maximum(lo, q0[[0, 1, 2, 4, 5, 6]]))
    np.testing.assert_allclose(ubx[:6], np.minimum(up, q0[[0, 1, 2, 4, 5, 6]]))
    np.testing.assert_allclose(lbx[6:18], np.tile(lo, 2))
    np.testing.assert_allclose(ubx[18:24], np.tile(0.9 * vel, 1))
    np.testing.assert_allclose(lbx[24:30], 0.1)  # dq at t=-1 fixed (intersected with the velocity box)
    np.testing.assert_allclose(ubx[24:30], 0.1)


def test_sphere_collision_avoidance_rows():
    robot = optas.RobotModel(urdf_filename=kuka_lwr(), name="kuka")
    T = 3
    b = optas.OptimizationBuilder(T, robots=robot)
    links = ["lwr_arm_4_link", "end_effector_ball"]
    b.sphere_collision_avoidance_constraints("kuka", ["ball", "box"], link_names=links)
    opt = b.build()
    assert {"lwr_arm_4_link_radii", "end_effector_ball_radii", "ball_position", "ball_radii",
            "box_position", "box_radii"} <= set(opt.parameters)
    assert type(opt) is O.QuadraticCostNonlinearConstraints and opt.ng == len(links) * 2 * T
    Q = RNG.uniform(-1, 1, size=(7, T))
    params = {"lwr_arm_4_link_radii": 0.1, "end_effector_ball_radii": 0.05, "ball_position": [0.3, 0.1, 0.6],
              "ball_radii": 0.2, "box_position": [-0.2, 0.4, 0.3], "box_radii": 0.1}
    pv = np.asarray(opt.parameters.dict2vec(params).full()).ravel()
    g = _f(opt.g_function(), Q.ravel(order="F"), pv).ravel()
    lbg = _f(opt.bounds_function(), pv)[2].ravel()
    ref = []
    for link in links:
        pos = np.asarray(robot.get_global_link_position_function(link, n=T)(Q))
        for obs in ("ball", "box"):
            d2 = np.sum((pos - np.asarray(params[f"{obs}_position"])[:, None]) ** 2, axis=0)
            ref.append(d2 - (params[f"{link}_radii"] + params[f"{obs}_radii"]) ** 2)
    np.testing.assert_allclose(g - lbg, np.concatenate(ref), atol=1e-12)


def test_built_problem_is_unaffected_by_later_additions():
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    b.add_cost_term("c", optas.sumsqr(x))
    opt = b.build()
    b.add_decision_variables("later", 3)
    b.add_leq_inequality_constraint("later_c", x[0], 1)
    assert opt.nx == 2 and list(opt.decision_variables) == ["x"] and not opt.constraints
    assert b.build().nx == 5


def test_a_variable_bounded_twice_gets_the_tighter_bounds():
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 3)
    p = b.add_parameter("p")
    b.add_bound_inequality_constraint("wide", -2.0, x, 2.0)
    b.add_geq_inequality_constraint("sym", x[1:], p)  # parameter lower bound on x1, x2
    b.add_leq_inequality_constraint("num", x[[0, 0, 2]], cs.DM([1.0, 0.5, 3.0]))  # x0 twice
    opt = b.build()
    assert opt.ng == 0
    for pv in (-5.0, 1.0):
        lbx, ubx, _, _ = (v.ravel() for v in _f(opt.bounds_function(), [pv]))
        np.testing.assert_allclose(lbx, [-2.0, max(-2.0, pv), max(-2.0, pv)])
        np.testing.assert_allclose(ubx, [0.5, 2.0, 2.0])


def test_euler_integration_with_derivs_align():
    T = 4
    b = optas.OptimizationBuilder(T, tasks=optas.TaskModel("pm", 1, time_derivs=[0, 1]), derivs_align=True)
    b.integrate_model_states("pm", 1, 0.5)
    (c,) = b.build().constraints
    assert c.size == T - 1  # the last velocity column is not used by any step
    y, dy = RNG.normal(size=T), RNG.normal(size=T)
    res = np.asarray(cs.Function("r", [b.get_model_states("pm"), b.get_model_states("pm", 1)],
                                 [c.g - c.lb])(y, dy).full()).ravel()
    np.testing.assert_allclose(res, y[1:] - y[:-1] - 0.5 * dy[:-1], atol=1e-12)


def test_model_with_its_own_number_of_time_steps():
    # A control signal over the T − 1 intervals of a T-step plan.
    plan = optas.TaskModel("x", 2, time_derivs=[0])
    control = optas.TaskModel("u", 2, time_derivs=[0], T=4)
    builder = optas.OptimizationBuilder(T=5, tasks=[plan, control])
    assert builder.get_model_states("x").shape == (2, 5)
    assert builder.get_model_states("u").shape == (2, 4)
