"""Solving collision problems: elastic equalities, auto's choice, slots refilled, batches and pickles."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import optas
from optas.collision import Sphere, robot_geometry
from optas.examples import collision_scene as scene
from optas.solvers.elastic import elastic_problem, slack_count


@pytest.fixture(scope="module")
def lwr():
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    return robot, robot_geometry(robot)


def exact_self_min(geometry, q):
    """The smallest distance (m) over every ball pair of every checked pair of links: the exact minimum
    the check after a solve holds (the rows themselves are smooth minima, a little below it)."""
    C = np.asarray(geometry.ball_centers(q)).T
    r = geometry.ball_radii()
    links = np.array(geometry.ball_links())
    best = np.inf
    for a, b in geometry.self_pairs():
        ia, ib = np.flatnonzero(links == a), np.flatnonzero(links == b)
        d = np.linalg.norm(C[ia][:, None] - C[ib][None], axis=-1) - r[ia][:, None] - r[ib][None]
        best = min(best, d.min())
    return best


def _ik(robot, obstacles=None, self_collision=True):
    return scene.ik_problem(robot, scene.obstacles() if obstacles is None else obstacles,
                            self_collision=self_collision)[0]


def _solve_all(solver, targets, name="kuka_lwr"):
    out = []
    for target in targets:
        solver.reset_initial_seed({f"{name}/q": scene.HOME})
        solver.reset_parameters({"target": target})
        q = np.asarray(solver.solve()[f"{name}/q"]).ravel()
        out.append((solver.did_solve(), q, solver.status.status))
    return out


def test_elastic_problem_adds_one_slack_pair_per_nonlinear_equality_row(lwr):
    robot, _ = lwr
    opt = _ik(robot)
    assert slack_count(opt) == 3
    e = elastic_problem(opt)
    assert e.nx == opt.nx + 6 and e.np == opt.np
    assert e.ng == opt.ng  # the reach rows relaxed in place; the slacks' signs are bounds
    with pytest.raises(ValueError, match="no nonlinear equality rows"):
        optas.CasADiSolver(_plain_problem(robot)).setup("sqpmethod", elastic=True)


def _plain_problem(robot):
    b = optas.OptimizationBuilder(T=1, robots=[robot])
    q = b.get_model_state(robot.get_name(), 0)
    b.add_cost_term("c", optas.sumsqr(q - 0.1))
    b.add_leq_inequality_constraint("sin", optas.sin(q[0]), 0.5)
    return b.build()


def test_elastic_sqp_solves_far_targets_plain_sqp_cannot(lwr):
    """From home, SQP's first QP has no step that holds a far target's linearisation: it stops.
    Elastic equalities solve those targets, and the answers hold the reach exactly (checked as stated)."""
    robot, geometry = lwr
    opt = _ik(robot)
    targets, _ = scene.reachable_targets(robot, geometry, 12, seed=2026)
    options = {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect", "max_iter": 100}
    plain = _solve_all(optas.CasADiSolver(opt).setup("sqpmethod", options, fast=True), targets)
    elastic_solver = optas.CasADiSolver(opt).setup("sqpmethod", options, fast=True, elastic=True)
    elastic = _solve_all(elastic_solver, targets)
    fk = robot.get_global_link_position_function("end_effector_ball")
    assert sum(ok for ok, _, _ in elastic) >= sum(ok for ok, _, _ in plain) + 3
    for (ok, q, _), target in zip(elastic, targets):
        if ok:
            np.testing.assert_allclose(np.asarray(fk(q)).ravel(), target, atol=1e-6)
    assert "elastic equalities" in repr(elastic_solver)


def test_auto_picks_elastic_sqp_with_a_rescue_for_collision_ik(lwr):
    robot, geometry = lwr
    opt = _ik(robot)
    solver = optas.CasADiSolver(opt).setup("auto")
    assert solver.picked.plugin == "sqpmethod" and solver.picked.elastic and solver.picked.rescue == "ipopt"
    targets, _ = scene.reachable_targets(robot, geometry, 10, seed=11)
    results = _solve_all(solver, targets)
    assert sum(ok for ok, _, _ in results) == len(targets), [s for ok, _, s in results if not ok]
    d = geometry.distance_function(scene.obstacles())
    for _, q, _ in results:
        assert np.asarray(d(q)).min() >= scene.MARGIN - 1e-6
        assert exact_self_min(geometry, q) >= scene.MARGIN - 1e-6


def test_auto_gives_a_collision_plan_to_ipopt(lwr):
    robot, _ = lwr
    rob = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"), time_derivs=[0, 1])
    b = optas.OptimizationBuilder(T=4, robots=[rob])
    b.integrate_model_states(rob.get_name(), time_deriv=1, dt=0.1)
    b.add_cost_term("v", optas.sumsqr(b.get_model_states(rob.get_name(), time_deriv=1)))
    b.add_collision_avoidance(rob.get_name(), [Sphere("s", [0.5, 0, 0.5], 0.1)])
    picked = optas.CasADiSolver(b.build()).setup("auto").picked
    assert picked.plugin == "ipopt" and "collision" in picked.reason


def test_slots_are_refilled_where_the_answer_moved(lwr):
    """Self-collision rows keep two ball pairs per row, chosen at the seed. A target that folds the arm
    brings other pairs closest; the check after the solve finds them and the solve runs again, so the
    answer holds every ball pair (the exact minimum over all of them)."""
    robot, geometry = lwr
    opt = _ik(robot, obstacles=[])
    solver = optas.CasADiSolver(opt).setup("ipopt")
    rows = opt.selected_rows
    assert any(type(r).__name__ == "SelfPairSelection" for r in rows)
    calls = []
    original = solver._solve_backend

    def counting():
        calls.append(1)
        return original()
    solver._solve_backend = counting
    targets, _ = scene.reachable_targets(robot, geometry, 15, seed=5)
    solved = 0
    for target in targets:
        calls.clear()
        solver.reset_initial_seed({"kuka_lwr/q": scene.HOME})
        solver.reset_parameters({"target": target})
        q = np.asarray(solver.solve()["kuka_lwr/q"]).ravel()
        if solver.did_solve():
            solved += 1
            assert exact_self_min(geometry, q) >= scene.MARGIN - 1e-6
    assert solved >= 12


def test_a_broken_pair_left_out_is_named_when_no_round_mends_it(lwr, monkeypatch):
    """With one round only, an answer whose nearest pair was not in the slots fails by name."""
    robot, geometry = lwr
    import optas.solvers.base as base

    monkeypatch.setattr(base, "MAX_ROUNDS", 1)
    opt = _ik(robot, obstacles=[])
    solver = optas.CasADiSolver(opt).setup("ipopt")
    targets, _ = scene.reachable_targets(robot, geometry, 30, seed=5)
    for target in targets:
        solver.reset_initial_seed({"kuka_lwr/q": scene.HOME})
        solver.reset_parameters({"target": target})
        q = np.asarray(solver.solve()["kuka_lwr/q"]).ravel()
        if solver.did_solve():
            assert exact_self_min(geometry, q) >= scene.MARGIN - 1e-6  # never solved when a pair is broken
        elif "every ball pair checked" in solver.status.status:
            assert "after 1 solves" in solver.status.status
            return
    pytest.fail("no target needed a second round: the test no longer exercises the named failure")


def test_problem_with_slots_pickles_and_batches_like_a_loop(lwr):
    robot, geometry = lwr
    opt = _ik(robot)
    again = pickle.loads(pickle.dumps(opt))
    assert len(again.selected_rows) == len(opt.selected_rows) and again.np == opt.np
    solver = optas.CasADiSolver(opt).setup("ipopt")
    targets, _ = scene.reachable_targets(robot, geometry, 4, seed=8)
    loop = _solve_all(solver, targets)
    from optas.batch.native import thread_safety

    assert "slots" in thread_safety(solver)
    batch = solver.solve_batch([{"target": t} for t in targets], [{"kuka_lwr/q": scene.HOME}] * len(targets),
                               engine="serial")
    for (ok, q, _), entry, success in zip(loop, batch, batch.success):
        assert ok == success
        np.testing.assert_allclose(np.asarray(entry["kuka_lwr/q"]).ravel(), q, atol=1e-9)


def test_measured_state_mpc_keeps_clear_of_a_moving_ball(lwr):
    """A controller fed its measured state: the arm holds its pose while a ball drifts into it. Every
    cycle's plan keeps the arm clear from the first step the controller can change; step 0 is the
    measurement, whose rows no decision can change: a cycle whose measurement is within the margin
    (by the exact distance of the same balls) fails by name and still returns that plan, and every
    other cycle solves."""
    _, geometry = lwr
    rob = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"), time_derivs=[0, 1])
    name, T = rob.get_name(), 6
    b = optas.OptimizationBuilder(T=T, robots=[rob])
    qc, centre = b.add_parameter("qc", 7), b.add_parameter("centre", 3)
    b.initial_configuration(name, qc)
    b.integrate_model_states(name, time_deriv=1, dt=0.05)
    b.enforce_model_limits(name, time_deriv=0)
    b.enforce_model_limits(name, time_deriv=1)
    Q, dQ = b.get_model_states(name), b.get_model_states(name, time_deriv=1)
    b.add_cost_term("hold", optas.sumsqr(Q - optas.repmat(optas.DM(scene.HOME), 1, T)))
    b.add_cost_term("smooth", 1e-2 * optas.sumsqr(dQ))
    b.add_collision_avoidance(name, [Sphere("ball", centre, 0.06)], margin=0.01, self_collision=False,
                              geometry=robot_geometry(rob))
    solver = optas.CasADiSolver(b.build()).setup("auto")
    fk = rob.get_global_link_position_function("end_effector_ball")
    tip = np.asarray(fk(scene.HOME)).ravel()
    d = robot_geometry(rob).distance_function([Sphere("ball", optas.SX.sym("c", 3), 0.06)])
    q, plan, broken = scene.HOME.copy(), None, 0
    for k in range(25):
        c = tip + np.array([0.0, 0.25 - 0.012 * k, 0.0])  # from the side, through the home tip
        solver.reset_initial_seed({f"{name}/q": np.tile(q[:, None], (1, T)) if plan is None else plan})
        solver.reset_parameters({"qc": q, "centre": c})
        plan = np.asarray(solver.solve()[f"{name}/q"])
        measured = float(np.asarray(d(q, c)).min())
        if measured < 0.01 - 1e-6:
            broken += 1
            assert not solver.did_solve() and solver.status.failure == "broken by the measurement", (k, solver.status)
            assert solver.status.result == "solution of the rest" and "ball[0]" in solver.status.status
        else:
            assert solver.did_solve(), (k, solver.status)
        for t in range(1, T):
            assert float(np.asarray(d(plan[:, t], c)).min()) >= 0.01 - 1e-6
        q = plan[:, 1]  # the next measurement: where the controller went
    assert 0 < broken < 25  # both kinds of cycle were met
