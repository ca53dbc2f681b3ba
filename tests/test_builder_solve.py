"""Problems built by the OptimizationBuilder, solved with CasADiSolver('ipopt'), against analytic optima."""

from __future__ import annotations

import casadi as cs
import numpy as np
import pytest

import optas
from optas import optimization as O
from robot_paths import kuka_lwr

QUIET = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}


def _solve(opt, params=None, seed=None, name="ipopt", options=QUIET):
    solver = optas.CasADiSolver(opt).setup(name, dict(options))
    if seed:
        solver.reset_initial_seed(seed)
    if params:
        solver.reset_parameters(params)
    sol = solver.solve()
    assert solver.did_solve(), solver.stats().get("return_status")
    return sol


def test_projection_onto_an_affine_set_qp():
    # min ‖x − a‖²  s.t.  Cx = d: x* = a − Cᵀ(CCᵀ)⁻¹(Ca − d)
    rng = np.random.default_rng(1)
    C, a, d = rng.normal(size=(2, 4)), rng.normal(size=4), rng.normal(size=2)
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 4)
    pa = b.add_parameter("a", 4)
    b.add_cost_term("dist", optas.sumsqr(x - pa))
    b.add_equality_constraint("affine", cs.DM(C) @ x, d)
    opt = b.build()
    assert type(opt) is O.QuadraticCostLinearConstraints
    ref = a - C.T @ np.linalg.solve(C @ C.T, C @ a - d)
    for plugin in ("ipopt", "qrqp"):
        opts = QUIET if plugin == "ipopt" else {"print_iter": False, "print_header": False}
        sol = _solve(opt, {"a": a}, name=plugin, options=opts)
        np.testing.assert_allclose(np.asarray(sol["x"]).ravel(), ref, atol=1e-6)


def test_point_mass_reaches_the_closest_point_outside_a_disc():
    # min ‖y − goal‖²  s.t.  ‖y − c‖ ≥ r, goal inside the disc: y* = c + r (goal − c)/‖goal − c‖
    pm = optas.TaskModel("point_mass", 2)
    b = optas.OptimizationBuilder(1, tasks=pm)
    y = b.get_model_state("point_mass", 0)
    goal, c = b.add_parameter("goal", 2), b.add_parameter("c", 2)
    b.add_cost_term("goal", optas.sumsqr(y - goal))
    b.add_geq_inequality_constraint("disc", optas.sumsqr(y - c), 0.5 ** 2)
    opt = b.build()
    assert type(opt) is O.QuadraticCostNonlinearConstraints
    g, cv = np.array([0.1, 0.2]), np.array([0.0, 0.0])
    sol = _solve(opt, {"goal": g, "c": cv}, seed={"point_mass/y": [0.1, 0.3]})
    np.testing.assert_allclose(np.asarray(sol["point_mass/y"]).ravel(), 0.5 * g / np.linalg.norm(g), atol=1e-6)


def test_euler_trajectory_with_limits_is_solved_exactly():
    # y from 0 with velocity dy bounded by 0.5 (safe_frac 0.5 of ±1) for T−1 steps of 0.1 s:
    # maximise the final position → every dy at the bound → y_T−1 = 0.5 · 0.1 · (T−1)
    T = 6
    pm = optas.TaskModel("pm", 1, time_derivs=[0, 1], dlim={1: (-1.0, 1.0)})
    b = optas.OptimizationBuilder(T, tasks=[pm])
    b.initial_configuration("pm")
    b.integrate_model_states("pm", 1, 0.1)
    b.enforce_model_limits("pm", 1, safe_frac=0.5)
    b.add_cost_term("far", -b.get_model_state("pm", -1)[0] + 1e-3 * optas.sumsqr(b.get_model_states("pm")))
    opt = b.build()
    sol = _solve(opt)
    # reference: y_k = 0.05 k, cost −y_T + 1e-3 Σ y² is decreasing in each dy on the box → bounds active
    np.testing.assert_allclose(np.asarray(sol["pm/dy"]).ravel(), 0.5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(sol["pm/y"]).ravel(), 0.05 * np.arange(T), atol=1e-6)


def test_minimum_time_single_integrator_with_free_steps():
    # y' = u, |u| ≤ U, from 0 to L: each Euler step moves at most U·dt_k, so Σ dt ≥ L/U (exact, any grid).
    L, U, T = 1.5, 0.5, 6
    pm = optas.TaskModel("point_mass", 1, time_derivs=[0, 1], dlim={1: (-U, U)})
    b = optas.OptimizationBuilder(T, tasks=pm, optimize_time=True)
    b.integrate_model_states("point_mass", 1)
    b.initial_configuration("point_mass")
    b.fix_configuration("point_mass", [L], t=-1)
    b.enforce_model_limits("point_mass", 1)
    b.add_cost_term("time", cs.sum1(b.get_dt()))
    sol = _solve(b.build(), seed={"dt": np.full(T - 1, 0.5), "point_mass/dy": np.full(T - 1, 0.1)})
    dts = np.asarray(sol["dt"]).ravel()
    assert np.all(dts > 0)
    np.testing.assert_allclose(dts.sum(), L / U, rtol=1e-6)


def test_minimum_time_double_integrator_matches_bang_bang():
    """From rest at 0 to rest at L with |u| ≤ U: t* = 2 √(L/U), accelerate then brake.

    The steps are optimised but kept uniform (dt_k = dt_0): with N = 2M equal
    steps explicit Euler reproduces the continuous optimum exactly (the
    position gained is h²·U·M² = L). With free, unequal steps explicit Euler
    can be gamed (its position lags while accelerating and leads while braking),
    and the discrete optimum undercuts the continuous one; that is the scheme,
    not the builder.
    """
    L, U, M = 1.0, 2.0, 5
    T = 2 * M + 2  # y: T columns, dy: T − 1, ddy: T − 2 = 2M controls
    pm = optas.TaskModel("point_mass", 1, time_derivs=[0, 1, 2], dlim={2: (-U, U)})
    b = optas.OptimizationBuilder(T, tasks=pm, optimize_time=True)
    dt = b.get_dt()
    assert dt.shape == (T - 1, 1)
    b.integrate_model_states("point_mass", 1)  # no dt: the optimised steps
    b.integrate_model_states("point_mass", 2)
    b.initial_configuration("point_mass")
    b.initial_configuration("point_mass", time_deriv=1)
    b.fix_configuration("point_mass", [L], t=-1)
    b.fix_configuration("point_mass", time_deriv=1, t=-1)
    b.enforce_model_limits("point_mass", 2)
    b.add_equality_constraint("uniform_steps", dt[1:], dt[0])
    b.add_cost_term("time", cs.sum1(dt))
    opt = b.build()
    assert type(opt) is O.QuadraticCostNonlinearConstraints  # linear cost, bilinear Euler rows
    sol = _solve(opt, seed={"dt": np.full(T - 1, 0.1), "point_mass/dy": np.full(T - 1, 0.5)})
    dts = np.asarray(sol["dt"]).ravel()
    arrival = dts[: T - 2].sum()  # the last step multiplies the final (zero) velocity
    np.testing.assert_allclose(arrival, 2 * np.sqrt(L / U), rtol=1e-6)
    u = np.asarray(sol["point_mass/ddy"]).ravel()
    np.testing.assert_allclose(u, np.r_[np.full(M, U), np.full(M, -U)], atol=1e-5)
    y, dy = np.asarray(sol["point_mass/y"]).ravel(), np.asarray(sol["point_mass/dy"]).ravel()
    np.testing.assert_allclose(y[1:], y[:-1] + dts * dy, atol=1e-7)  # the Euler steps hold in the answer


def test_two_kuka_arms_and_a_task_model_in_one_problem():
    # Two arms 1 m apart, facing each other, meet at a hand-over point h (a TaskModel variable):
    # min ‖p1 − h‖² + ‖p2 − h‖² + ‖h − target‖²·w, with h on the plane z = 0.6.
    ee = "end_effector_ball"
    left = optas.RobotModel(urdf_filename=kuka_lwr(), name="left")
    left.add_base_frame("world", xyz=[0.0, 0.0, 0.0])
    right = optas.RobotModel(urdf_filename=kuka_lwr(), name="right")
    right.add_base_frame("world", xyz=[1.0, 0.0, 0.0], rpy=[0.0, 0.0, np.pi])
    handover = optas.TaskModel("handover", 3)
    b = optas.OptimizationBuilder(1, robots=[left, right], tasks=[handover])
    assert b.get_model_names() == ["left", "right", "handover"]
    assert b.get_model_index("handover") == 2 and b.get_model("right") is right
    h = b.get_model_state("handover", 0)
    target = b.add_parameter("target", 3)
    for name, robot in (("left", left), ("right", right)):
        q = b.get_model_state(name, 0)
        b.add_cost_term(f"{name}_reach", optas.sumsqr(robot.get_global_link_position(ee, q) - h))
        b.enforce_model_limits(name)
    b.add_cost_term("near_target", 1e-2 * optas.sumsqr(h - target))
    b.add_equality_constraint("height", h[2], 0.6)
    opt = b.build()
    assert type(opt) is O.NonlinearCostLinearConstraints
    assert set(opt.decision_variables) == {"left/q/x", "right/q/x", "handover/y/x"}
    q0 = [0.0, 0.5, 0.0, -1.0, 0.0, 0.5, 0.0]
    sol = _solve(opt, {"target": [0.5, 0.2, 0.0]}, seed={"left/q": q0, "right/q": q0, "handover/y": [0.5, 0, 0.6]})
    hv = np.asarray(sol["handover/y"]).ravel()
    p1 = np.asarray(left.get_global_link_position(ee, sol["left/q"])).ravel()
    p2 = np.asarray(right.get_global_link_position(ee, sol["right/q"])).ravel()
    # both reach the point; with the arms this close, the nearest point on z = 0.6 to the target is reachable
    np.testing.assert_allclose(p1, hv, atol=1e-4)
    np.testing.assert_allclose(p2, hv, atol=1e-4)
    np.testing.assert_allclose(hv, [0.5, 0.2, 0.6], atol=1e-3)
    # the right arm's base frame really is at x = 1 m, rotated by π: its base-frame position maps back
    pr = np.asarray(right.get_link_position(ee, sol["right/q"], "lwr_arm_0_link")).ravel()
    np.testing.assert_allclose([1 - pr[0], -pr[1], pr[2]], p2, atol=1e-9)


def test_mixed_integer_problem_type_and_discrete_mask():
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("steps", 2, is_discrete=True))
    z = b.add_decision_variables("z", 1)
    k = b.get_model_state("steps", 0)
    b.add_cost_term("c", optas.sumsqr(k - cs.DM([0.4, 2.6])) + (z - 0.3) ** 2)
    opt = b.build()
    assert type(opt) is O.MixedIntegerNonlinearCostNonlinearConstrained
    assert opt.discrete() == [True, True, False]
    if not cs.has_nlpsol("bonmin"):
        pytest.skip("bonmin is not part of this CasADi build")
    sol = _solve(opt, name="bonmin", options={"bonmin.print_level": 0, "print_time": 0})
    np.testing.assert_allclose(np.asarray(sol["steps/y"]).ravel(), [0, 3], atol=1e-6)
    np.testing.assert_allclose(float(sol["z"]), 0.3, atol=1e-6)
