"""optas.collision against coal's exact distances: obstacles, fitted robot geometry, self-collision pairs."""

from __future__ import annotations

import numpy as np
import pytest

import optas
import robot_paths
from coal_reference import CoalScene, transform
from optas.collision import (
    Box,
    Capsule,
    GeometryError,
    MeshFileNotFoundError,
    MissingGeometryError,
    Plane,
    Points,
    RobotGeometry,
    Sphere,
)

coal = pytest.importorskip("coal")  # installed with pin (a test dependency): fails loudly in CI if missing

ROBOTS = {
    "lwr": lambda: optas.robots.path("kuka_lwr"),  # primitives: spheres and cylinders
    "panda": robot_paths.PANDA,  # meshes (example-robot-data)
    "ur5": robot_paths.UR5,  # non-convex meshes
}


def _limits(robot):
    lo = np.asarray(robot.lower_actuated_joint_limits.full()).ravel()
    hi = np.asarray(robot.upper_actuated_joint_limits.full()).ravel()
    return np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def robot_case(request):
    path = ROBOTS[request.param]()
    robot = optas.RobotModel(urdf_filename=path)
    return request.param, robot, RobotGeometry(robot), CoalScene(path, robot.actuated_joint_names)


# ---------------------------------------------------------------- obstacles


def _coal_distance(shape, T, point):
    res = coal.DistanceResult()
    return coal.distance(shape, T, coal.Sphere(1e-9), transform(point), coal.DistanceRequest(), res) + 1e-9


def test_obstacle_distances_are_exact():
    """Signed point distances of every analytic obstacle equal coal's (outside), never above them."""
    rng = np.random.default_rng(1)
    R = optas.spatialmath.rpy2r([0.3, -0.5, 1.1]).full()
    cases = [
        (Sphere("s", [0.1, -0.2, 0.3], 0.15), coal.Sphere(0.15), transform([0.1, -0.2, 0.3])),
        (Box("b", [0.2, 0.1, -0.1], [0.1, 0.2, 0.05], R), coal.Box(0.2, 0.4, 0.1), transform([0.2, 0.1, -0.1], R)),
        # coal's capsule is along z, of total segment length lz
        (Capsule("c", [0.0, 0.0, -0.2], [0.0, 0.0, 0.2], 0.05), coal.Capsule(0.05, 0.4), transform([0, 0, 0])),
        (Plane("p", [0.0, 0.0, 2.0], 0.1), coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.1), transform([0, 0, 0])),
    ]
    P = rng.uniform(-0.8, 0.8, size=(200, 3))
    for obstacle, shape, T in cases:
        ours = np.asarray(obstacle.point_distance(optas.DM(P.T))).ravel()
        exact = np.array([_coal_distance(shape, T, p) for p in P])
        outside = exact > 1e-6
        assert outside.sum() > 50, obstacle
        np.testing.assert_allclose(ours[outside], exact[outside], atol=2e-6, err_msg=repr(obstacle))
        assert np.all(ours <= np.maximum(exact, 0) + 2e-6), obstacle  # inside: negative, coal says 0


def test_point_cloud_distance_is_the_nearest_point():
    pts = np.random.default_rng(2).uniform(-1, 1, size=(50, 3))
    cloud = Points("cloud", pts, radius=0.01)
    P = np.random.default_rng(3).uniform(-1, 1, size=(4, 3))
    ours = np.asarray(cloud.point_distance(optas.DM(P.T))).ravel()
    brute = np.linalg.norm(P[:, None] - pts[None], axis=-1).min(axis=1) - 0.01
    np.testing.assert_allclose(ours, brute, atol=2e-6)


@pytest.mark.parametrize("make, words", [
    (lambda: Sphere("s", [0, 0, 0], -0.1), "radius must be ≥ 0"),
    (lambda: Box("b", [0, 0, 0], [0.1, -0.2, 0.1]), "half_extents must be ≥ 0"),
    (lambda: Capsule("c", [0, 0, 0], [0, 0, 1], -1), "radius must be ≥ 0"),
    (lambda: Sphere("s", [0, np.nan, 0], 0.1), "must be finite"),
    (lambda: Box("b", [0, 0, 0], [0.1, 0.1, 0.1], np.ones((3, 3))), "rotation matrix"),
    (lambda: Plane("p", [0, 0, 0], 0.0), "normal must not be zero"),
    (lambda: Points("p", [[0, 0, np.inf]]), "must be finite"),
    (lambda: Points("p", [[0, 0, 0]], radius=-1), "radius must be ≥ 0"),
])
def test_bad_obstacles_are_named_errors(make, words):
    with pytest.raises(GeometryError, match=words):
        make()


def test_obstacle_shapes_are_checked():
    with pytest.raises(optas.exceptions.ShapeError, match="position must have 3 entries"):
        Sphere("s", [0, 0], 0.1)


def test_duplicate_obstacle_names_are_refused():
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    geom = RobotGeometry(robot)
    with pytest.raises(GeometryError, match="'ball' is used twice"):
        geom.distance_pairs([Sphere("ball", [1, 0, 0], 0.1), Box("ball", [0, 1, 0], [0.1, 0.1, 0.1])])


# ---------------------------------------------------------------- the robot's geometry


def test_robot_geometry_is_conservative_and_tight(robot_case):
    """Link-to-obstacle distances: never more than 1 mm above coal's, within 15 mm below on average
    for pairs closer than 30 cm (the issue's targets), at random configurations and obstacles."""
    name, robot, geom, scene = robot_case
    lo, hi = _limits(robot)
    rng = np.random.default_rng(0)
    below, above = [], []
    q_sym = optas.SX.sym("q", robot.ndof)
    for _ in range(25):
        q = rng.uniform(lo, hi)
        scene.pose(q)
        for link in geom.links:
            if link not in scene.by_link:
                continue
            centre = scene.link_point(link) + rng.normal(size=3) * 0.12
            r = rng.uniform(0.02, 0.08)
            exact = scene.link_distance(link, coal.Sphere(r), transform(centre))
            ours = float(geom.distance_function([Sphere("s", centre, r)], links=[link])(q))
            if exact > 1e-4:
                above.append(ours - exact)
                if exact < 0.3:
                    below.append(exact - ours)
    assert len(below) > 100
    assert max(above) <= 1e-3, f"{name}: {max(above):.4g} m above the exact distance"
    assert np.mean(below) <= 0.015, f"{name}: {np.mean(below):.4g} m below on average"
    del q_sym


def test_self_distances_are_conservative(robot_case):
    name, robot, geom, scene = robot_case
    lo, hi = _limits(robot)
    rng = np.random.default_rng(5)
    f = geom.self_distance_function()
    pairs = geom.self_pairs()
    worst = -np.inf
    for _ in range(10):
        q = rng.uniform(lo, hi)
        scene.pose(q)
        ours = np.asarray(f(q)).ravel()
        for (a, b), d in zip(pairs, ours):
            if a in scene.by_link and b in scene.by_link:
                exact = scene.pair_distance(a, b)
                if exact > 1e-4:
                    worst = max(worst, d - exact)
    assert worst <= 1e-3, f"{name}: a self distance {worst:.4g} m above coal's"


def test_balls_hold_every_triangle_of_the_meshes():
    """Conservative by construction: every vertex of every panda collision mesh is inside a ball."""
    robot = optas.RobotModel(urdf_filename=robot_paths.PANDA())
    geom = RobotGeometry(robot)
    from optas.collision.link_geometry import _origin, collision_elements
    from optas.models.mesh_files import mesh_triangles, resolve_mesh_filename

    checked = 0
    for link in robot.get_urdf().links:
        for element in collision_elements(link):
            if not hasattr(element.geometry, "filename"):
                continue
            path, _ = resolve_mesh_filename(element.geometry.filename, str(robot.get_urdf_dirname()))
            V, _ = mesh_triangles(path)
            T = _origin(element)
            V = (V * np.asarray(element.geometry.scale or (1, 1, 1))) @ T[:3, :3].T + T[:3, 3]
            balls = geom.shapes[link.name]
            checked += 1
            d = np.linalg.norm(V[:, None] - balls.centers[None], axis=-1) - balls.radii[None]
            assert d.min(axis=1).max() <= 1e-9, link.name
    assert checked >= 9


def test_self_pairs_filter_adjacent_always_and_srdf():
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    geom = RobotGeometry(robot)
    disabled = geom.disabled_pairs
    assert disabled[("lwr_arm_0_link", "lwr_arm_1_link")] == "adjacent"
    # the paper's arm: the primitives of links 5 and 7 always overlap
    assert disabled[("lwr_arm_5_link", "lwr_arm_7_link")] in ("always", "adjacent")
    assert ("lwr_arm_5_link", "lwr_arm_7_link") not in geom.self_pairs()
    srdf = ('<robot name="kuka_lwr"><disable_collisions link1="lwr_arm_1_link" link2="lwr_arm_3_link" '
            'reason="Never"/></robot>')
    with_srdf = RobotGeometry(robot, srdf=srdf)
    assert with_srdf.disabled_pairs[("lwr_arm_1_link", "lwr_arm_3_link")] == "srdf"
    assert ("lwr_arm_1_link", "lwr_arm_3_link") in geom.self_pairs()
    with pytest.raises(optas.exceptions.UnknownNameError, match="lwr_arm_1_lnk"):
        RobotGeometry(robot, srdf=srdf.replace('link1="lwr_arm_1_link"', 'link1="lwr_arm_1_lnk"'))


def test_always_touching_pair_found_on_the_lwr():
    """Links 5 and 7 of the paper's LWR are not adjacent, and touch in every sampled configuration."""
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    assert RobotGeometry(robot).disabled_pairs[("lwr_arm_5_link", "lwr_arm_7_link")] == "always"


_URDF = """<robot name="r">
  <link name="base"><collision><geometry><mesh filename="{mesh}"/></geometry></collision></link>
  <link name="tip"/>
  <joint name="j" type="revolute"><parent link="base"/><child link="tip"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def test_missing_mesh_names_the_paths_tried(tmp_path):
    robot = optas.RobotModel(urdf_string=_URDF.format(mesh="package://no_such_pkg/meshes/base.stl"))
    with pytest.raises(MeshFileNotFoundError, match="no_such_pkg") as info:
        RobotGeometry(robot)
    assert info.value.link == "base" and info.value.tried


def test_link_without_geometry_is_an_error():
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    with pytest.raises(MissingGeometryError, match="'lwr_arm_6_link'"):
        RobotGeometry(robot).distance_pairs([Sphere("s", [1, 0, 0], 0.1)], links=["lwr_arm_6_link"])
