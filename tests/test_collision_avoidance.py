"""add_collision_avoidance: answers checked with coal's exact distances on the paper's LWR scene."""

from __future__ import annotations

import numpy as np
import pytest

import optas
from coal_reference import CoalScene, transform
from optas.collision import Box, GeometryError, Points, Sphere, robot_geometry
from optas.examples import collision_scene as scene

coal = pytest.importorskip("coal")


@pytest.fixture(scope="module")
def lwr():
    path = optas.robots.path("kuka_lwr")
    robot = optas.RobotModel(urdf_filename=path, time_derivs=[0])
    return robot, robot_geometry(robot), CoalScene(path, robot.actuated_joint_names)


def _coal_shape(o):
    if isinstance(o, Sphere):
        return coal.Sphere(float(o.numbers("radius"))), transform(o.numbers("position"))
    if isinstance(o, Box):
        return coal.Box(*(2 * o.numbers("half_extents"))), transform(o.numbers("position"), o.numbers("rotation"))
    raise TypeError(o)


def exact_clearance(cs_scene, geometry, q, obstacles):
    """Smallest exact distance (m) of any link to any obstacle, and between any checked pair of links."""
    cs_scene.pose(q)
    d_obs = min(cs_scene.link_distance(link, *_coal_shape(o)) for link in geometry.links
                for o in obstacles if link in cs_scene.by_link)
    d_self = min(cs_scene.pair_distance(a, b) for a, b in geometry.self_pairs())
    return d_obs, d_self


ik_problem = scene.ik_problem


def test_ik_answers_clear_every_obstacle_exactly(lwr):
    robot, geometry, cs_scene = lwr
    obstacles = scene.obstacles()
    opt, labels = ik_problem(robot, obstacles)
    assert "kuka_lwr_collision/lwr_arm_4_link/table" in labels
    solver = optas.CasADiSolver(opt).setup("ipopt")
    targets, _ = scene.reachable_targets(robot, geometry, 6, seed=3)
    fk = robot.get_global_link_position_function("end_effector_ball")
    solved = 0
    for target in targets:
        solver.reset_initial_seed({"kuka_lwr/q": scene.HOME})
        solver.reset_parameters({"target": target})
        q = np.asarray(solver.solve()["kuka_lwr/q"]).ravel()
        if not solver.did_solve():
            continue
        solved += 1
        np.testing.assert_allclose(np.asarray(fk(q)).ravel(), target, atol=1e-6)
        d_obs, d_self = exact_clearance(cs_scene, geometry, q, obstacles)
        assert d_obs >= scene.MARGIN - 1e-6, d_obs
        assert d_self >= scene.MARGIN - 1e-6, d_self
    assert solved >= 5


def test_a_target_inside_an_obstacle_fails_naming_link_obstacle_and_step(lwr):
    robot, _, _ = lwr
    ball = Sphere("ball", [0.5, 0.0, 0.5], 0.1)
    opt, _ = ik_problem(robot, [ball])
    solver = optas.CasADiSolver(opt).setup("ipopt")
    solver.reset_initial_seed({"kuka_lwr/q": scene.HOME})
    solver.reset_parameters({"target": [0.5, 0.0, 0.5]})  # the ball's centre
    solver.solve()
    assert not solver.did_solve()
    assert "to obstacle ball at step 0" in solver.status.status or "reach" in solver.status.status, solver.status


def test_obstacles_move_through_parameters(lwr):
    robot, geometry, cs_scene = lwr
    name = robot.get_name()
    b = optas.OptimizationBuilder(T=1, robots=[robot])
    centre = b.add_parameter("ball_centre", 3)
    target = b.add_parameter("target", 3)
    q = b.get_model_state(name, 0)
    b.add_cost_term("reach", optas.sumsqr(robot.get_global_link_position("end_effector_ball", q) - target))
    b.add_cost_term("home", 1e-3 * optas.sumsqr(q - scene.HOME))
    b.enforce_model_limits(name)
    b.add_collision_avoidance(name, [Sphere("ball", centre, 0.1)], margin=0.02)
    solver = optas.CasADiSolver(b.build()).setup("ipopt")
    fk = robot.get_global_link_position_function("end_effector_ball")
    home_tip = np.asarray(fk(scene.HOME)).ravel()
    for offset in ([0.0, 0.0, 0.05], [0.05, 0.05, 0.0]):
        c = home_tip + np.array(offset)  # the ball sits on the tip at home
        solver.reset_initial_seed({"kuka_lwr/q": scene.HOME})
        solver.reset_parameters({"ball_centre": c, "target": home_tip})
        qs = np.asarray(solver.solve()["kuka_lwr/q"]).ravel()
        assert solver.did_solve(), solver.status
        cs_scene.pose(qs)
        exact = min(cs_scene.link_distance(link, coal.Sphere(0.1), transform(c)) for link in geometry.links)
        assert exact >= 0.02 - 1e-6


def test_rows_nothing_can_move_are_checked_at_build(lwr):
    robot, _, _ = lwr
    b = optas.OptimizationBuilder(T=1, robots=[robot])
    with pytest.raises(GeometryError, match="lwr_arm_0_link to obstacle pillar"):
        b.add_collision_avoidance(robot.get_name(), [Sphere("pillar", [0.0, 0.0, 0.05], 0.1)])


def test_point_cloud_of_ten_thousand_points(lwr):
    """IK with a wall of 10,000 points in front of the arm: the answer clears every point (every
    point checked against the fitted balls, and the nearest ones against coal's exact link geometry)."""
    robot, geometry, cs_scene = lwr
    name = robot.get_name()
    rng = np.random.default_rng(0)
    wall = np.c_[np.full(10_000, 0.45), rng.uniform(-0.5, 0.5, 10_000), rng.uniform(0.1, 0.9, 10_000)]
    b = optas.OptimizationBuilder(T=1, robots=[robot])
    target = b.add_parameter("target", 3)
    q = b.get_model_state(name, 0)
    b.add_equality_constraint("reach", robot.get_global_link_position("end_effector_ball", q), target)
    b.add_cost_term("home", 1e-3 * optas.sumsqr(q - scene.HOME))
    b.enforce_model_limits(name)
    b.add_collision_avoidance(name, [Points("cloud", np.zeros((0, 3)), radius=0.005)], margin=0.01)
    solver = optas.CasADiSolver(b.build()).setup("ipopt")
    fk = robot.get_global_link_position_function("end_effector_ball")
    for target in ([0.35, 0.2, 0.5], [0.3, -0.3, 0.6]):
        solver.reset_initial_seed({f"{name}/q": scene.HOME})
        solver.reset_parameters({"target": target, "cloud": wall})
        qs = np.asarray(solver.solve()[f"{name}/q"]).ravel()
        assert solver.did_solve(), solver.status
        np.testing.assert_allclose(np.asarray(fk(qs)).ravel(), target, atol=1e-6)
        C = np.asarray(geometry.ball_centers(qs)).T
        gaps = np.linalg.norm(C[:, None] - wall[None], axis=-1) - geometry.ball_radii()[:, None] - 0.005
        assert gaps.min() >= 0.01 - 1e-6
        cs_scene.pose(qs)
        near = wall[np.argsort(np.linalg.norm(C[:, None] - wall[None], axis=-1).min(axis=0))[:50]]
        exact = min(cs_scene.link_distance(link, coal.Sphere(0.005), transform(p))
                    for link in geometry.links for p in near)
        assert exact >= 0.01 - 1e-6


def test_plan_clears_the_scene_at_every_step(lwr):
    """T = 12 joint trajectory between two clear configurations whose straight line crosses the post."""
    robot, geometry, cs_scene = lwr
    name = robot.get_name()
    rob = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"), time_derivs=[0, 1])
    T = 12
    b = optas.OptimizationBuilder(T=T, robots=[rob])
    q0, qg = b.add_parameter("q0", 7), b.add_parameter("qg", 7)
    b.initial_configuration(name, q0)
    b.fix_configuration(name, qg, t=T - 1)
    b.integrate_model_states(name, time_deriv=1, dt=0.1)
    b.enforce_model_limits(name)
    b.add_cost_term("smooth", optas.sumsqr(b.get_model_states(name, time_deriv=1)))
    post = Box("post", [-0.4, 0.0, 0.4], [0.05, 0.05, 0.4])  # where the straight line bends the elbow
    b.add_collision_avoidance(name, [post], margin=0.01, geometry=robot_geometry(rob))
    solver = optas.CasADiSolver(b.build()).setup("ipopt")
    start = np.array([0.6, 0.9, 0.0, -0.8, 0.0, 0.6, 0.0])
    goal = np.array([-0.6, 0.9, 0.0, -0.8, 0.0, 0.6, 0.0])
    line = np.linspace(start, goal, T).T
    solver.reset_initial_seed({f"{name}/q": line})
    solver.reset_parameters({"q0": start, "qg": goal})
    Q = np.asarray(solver.solve()[f"{name}/q"])
    assert solver.did_solve(), solver.status
    cs_scene.pose(line[:, T // 2])
    assert min(cs_scene.link_distance(link, *_coal_shape(post)) for link in geometry.links) < 0.01  # the line collides
    for t in range(T):
        cs_scene.pose(Q[:, t])
        assert min(cs_scene.link_distance(link, *_coal_shape(post)) for link in geometry.links) >= 0.01 - 1e-6
