"""optas.visualize with optas.collision: shapes and fitted balls in plans, in the off-screen VTK
render, in the browser view and in ``optas view``; the clearance plot against distances computed here.

Renders are checked by their pixels' hue (translucent shapes over a white background keep their
hue, only their saturation drops), and against the same plan without the shapes.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import casadi as cs
import numpy as np
import pytest

import optas
import optas.collision as oc
import optas.visualize as viz
from optas.visualize.plan import BALL_RGBA, SHAPE_RGBA

HOME = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])


@pytest.fixture(autouse=True)
def no_display(monkeypatch):
    # As on CI: no X server, so the VTK view must render off screen.
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.fixture(scope="module")
def robot():
    return optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))


@pytest.fixture(scope="module")
def geometry(robot):
    return oc.robot_geometry(robot)


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(0)
    c, s = np.cos(0.5), np.sin(0.5)
    return [
        oc.Box("table", [0.55, 0.0, -0.05], [0.35, 0.6, 0.05], [[c, -s, 0], [s, c, 0], [0, 0, 1]]),
        oc.Capsule("bar", [0.5, 0.45, 0.1], [0.5, 0.45, 0.8], 0.05),
        oc.Plane("floor", [0, 0, 2], -0.1),  # normalised to (0, 0, 1)
        oc.Points("cloud", rng.normal([0.2, -0.5, 0.4], 0.05, (3000, 3)), 0.01),
    ]


@pytest.fixture(scope="module")
def Q():
    return np.column_stack([HOME, HOME + [0.4, 0.2, 0, 0.2, 0, 0, 0]])


def hue_pixels(img: np.ndarray, rgb, tol_deg: float = 10.0, min_saturation: float = 0.1) -> int:
    """Pixels whose hue is within ``tol_deg`` of ``rgb``'s (and not grey)."""
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(np.asarray(img, dtype=float) / 255.0)
    target = rgb_to_hsv(np.asarray(rgb, dtype=float))[0]
    d = np.abs(hsv[..., 0] - target)
    d = 360.0 * np.minimum(d, 1.0 - d)
    return int(((d < tol_deg) & (hsv[..., 1] > min_saturation)).sum())


def read_png(path: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


# ------------------------------------------------------------------ plans


def test_plan_shapes_balls_and_file_round_trip(robot, geometry, scene, Q, tmp_path):
    plan = viz.make_plan(robot, Q, obstacles=scene + [([0.3, 0.3, 0.9], 0.05)], geometry=geometry)
    assert [s["kind"] for s in plan.shapes] == ["box", "capsule", "plane", "points"]
    assert [s["name"] for s in plan.shapes] == ["table", "bar", "floor", "cloud"]
    np.testing.assert_allclose(plan.obstacles, [[0.3, 0.3, 0.9, 0.05]])  # a plain sphere stays a sphere
    np.testing.assert_allclose(plan.shapes[2]["normal"], [0, 0, 1])
    json.dumps(plan.shapes)  # plain dicts of numbers
    assert list(plan.balls) == geometry.links
    for link, b in geometry.shapes.items():
        np.testing.assert_allclose(plan.balls[link], np.column_stack([b.centers, b.radii]))
    # An optas.collision Sphere goes to the shapes only (named, drawn once).
    p2 = viz.make_plan(robot, Q, obstacles=[oc.Sphere("ball", [0.4, 0, 0.5], 0.1)])
    assert p2.obstacles.shape == (0, 4) and p2.shapes == [
        {"kind": "sphere", "name": "ball", "position": [0.4, 0.0, 0.5], "radius": 0.1}]

    for ext in ("npz", "json"):
        f = viz.save_plan(str(tmp_path / f"plan.{ext}"), robot, Q, obstacles=scene, geometry=geometry)
        back = viz.load_plan(f)
        assert [(s["kind"], s["name"]) for s in back.shapes] == [(s["kind"], s["name"]) for s in plan.shapes]
        for a, b in zip(back.shapes, plan.shapes):
            assert set(a) == set(b)
            for key in set(a) - {"kind", "name"}:
                np.testing.assert_allclose(np.asarray(a[key]), np.asarray(b[key]), err_msg=f"{ext} {a['name']} {key}")
        assert list(back.balls) == list(plan.balls)
        for link in plan.balls:
            np.testing.assert_allclose(back.balls[link], plan.balls[link])
        np.testing.assert_allclose(back.Q, Q)

    # Files written before shapes and balls existed still load, with none.
    old_npz = tmp_path / "old.npz"
    np.savez(old_npz, format=np.array("optas-plan-1"), joint_names=np.array(robot.actuated_joint_names),
             t=np.array([0.0, 1.0]), Q=Q, obstacles=np.array([[0.5, 0, 0.5, 0.1]]), path_names=np.array([], dtype=str))
    old_json = tmp_path / "old.json"
    old_json.write_text(json.dumps({"format": "optas-plan-1", "joint_names": robot.actuated_joint_names,
                                    "t": [0, 1], "Q": Q.tolist(), "obstacles": [[0.5, 0, 0.5, 0.1]], "paths": {}}))
    for f in (old_npz, old_json):
        old = viz.load_plan(str(f))
        assert old.shapes == [] and old.balls == {} and old.obstacles.shape == (1, 4)


def test_plan_errors_name_the_problem(robot, Q):
    p = cs.SX.sym("p", 3)
    box = oc.Box("moving", p, [0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match=r"'moving'.*depends on builder parameters.*evaluated"):
        viz.make_plan(robot, Q, obstacles=[box])
    # evaluated at numbers it is drawable
    plan = viz.make_plan(robot, Q, obstacles=[box.evaluated(lambda e: cs.Function("v", [p], [e])([0.5, 0.0, 0.3]))])
    np.testing.assert_allclose(plan.shapes[0]["position"], [0.5, 0.0, 0.3])
    with pytest.raises(ValueError, match="named 'a'"):
        viz.make_plan(robot, Q, obstacles=[oc.Sphere("a", [0, 0, 1], 0.1), oc.Sphere("a", [0, 0, 2], 0.1)])
    with pytest.raises(ValueError, match="half_extents must be ≥ 0"):
        viz.make_plan(robot, Q, obstacles=[{"kind": "box", "position": [0, 0, 0], "half_extents": [-1, 1, 1]}])
    with pytest.raises(ValueError, match="unknown kind 'cone'"):
        viz.make_plan(robot, Q, obstacles=[{"kind": "cone"}])
    with pytest.raises(optas.exceptions.UnknownNameError, match="no_link"):
        viz.make_plan(robot, Q, geometry={"no_link": [[0, 0, 0, 0.1]]})


def test_balls_follow_the_links_as_the_geometry_places_them(robot, geometry):
    from optas.visualize.plan import balls_in_world, normalize_balls
    from optas.visualize.urdf_visuals import link_poser

    q = np.deg2rad([30, 40, -20, -70, 10, 50, 80])
    balls = normalize_balls(geometry)
    W = balls_in_world(balls, link_poser(robot, list(balls))(q))
    np.testing.assert_allclose(W[:, :3].T, np.asarray(geometry.ball_centers(q)), atol=1e-12)
    np.testing.assert_allclose(W[:, 3], geometry.ball_radii())


# ------------------------------------------------------------------ VTK


def test_render_draws_shapes_and_balls(robot, geometry, scene, Q, tmp_path):
    size = (640, 480)
    images = {}
    for name, plan in [("all", viz.make_plan(robot, Q, obstacles=scene, geometry=geometry)),
                       ("no_balls", viz.make_plan(robot, Q, obstacles=scene)),
                       ("bare", viz.make_plan(robot, Q))]:
        images[name] = read_png(viz.render_plan(robot, plan, str(tmp_path / f"{name}.png"), window_size=size))
    img = images["all"]
    assert img.shape == (480, 640, 3)
    for kind, least in (("box", 5000), ("capsule", 500), ("plane", 500), ("points", 1000)):
        assert hue_pixels(img, SHAPE_RGBA[kind][:3]) > least, f"the {kind} is missing"
        assert hue_pixels(images["bare"], SHAPE_RGBA[kind][:3]) == 0, f"{kind}'s colour without the shape"
    assert hue_pixels(img, BALL_RGBA[:3], 5, 0.2) > 100, "the fitted balls are missing"
    assert hue_pixels(images["no_balls"], BALL_RGBA[:3], 5, 0.2) < 10
    changed = np.abs(img.astype(int) - images["bare"].astype(int)).sum(axis=2) > 40
    assert changed.mean() > 0.05, "the shapes did not change the image"
    # geometry= on render_plan fills the balls of a plan that has none
    again = read_png(viz.render_plan(robot, viz.make_plan(robot, Q, obstacles=scene), str(tmp_path / "g.png"),
                                     window_size=size, geometry=geometry))
    assert hue_pixels(again, BALL_RGBA[:3], 5, 0.2) > 100


def test_camera_frames_the_shapes(robot, Q):
    from optas.visualize.show import _scene_bounds

    far = viz.make_plan(robot, Q, obstacles=[oc.Box("far", [3.0, 0, 0.5], [0.2, 0.2, 0.2]),
                                             oc.Capsule("high", [0, 0, 2.0], [0, 0.5, 2.5], 0.1),
                                             oc.Points("low", [[-2.0, -2.0, 0.0]], 0.05),
                                             oc.Plane("wall", [1, 0, 0], 10.0)])
    lo, hi = _scene_bounds(robot, Q, far.obstacles, far.paths, far.shapes)
    assert hi[0] >= 3.2 - 1e-9 and hi[2] >= 2.6 - 1e-9 and lo[0] <= -2.05 + 1e-9 and lo[1] <= -2.05 + 1e-9
    assert hi[0] < 5.0  # the plane (unbounded) does not stretch the view


def test_big_point_cloud_renders_fast(tmp_path):
    cloud = oc.Points("scan", np.random.default_rng(1).uniform([-0.5, -0.5, 0], [0.5, 0.5, 1.0], (50_000, 3)), 0.005)
    t0 = time.perf_counter()
    vis = optas.Visualizer(window_size=(320, 240), background_color=(1, 1, 1), camera_position=(2.0, 1.5, 1.3),
                           camera_focal_point=(0, 0, 0.5))
    actors = vis.obstacle(cloud)
    img = read_png(vis.save(str(tmp_path / "cloud.png")))
    assert time.perf_counter() - t0 < 10.0
    assert len(actors) == 1  # too many points for balls: one actor of vertices
    assert hue_pixels(img, SHAPE_RGBA["points"][:3]) > 2000


# ------------------------------------------------------------------ browser and CLI


def test_browser_view_draws_shapes_and_attaches_balls(robot, geometry, scene, Q):
    plan = viz.make_plan(robot, Q, [0.0, 2.0], obstacles=scene + [oc.Sphere("ball", [0.3, 0.3, 0.9], 0.05)],
                         geometry=geometry)
    view = viz.ViewServer(robot, plan, port=0, autoplay=False)
    try:
        assert len(view._shape_handles) == 5
        assert len(view._ball_handles) == geometry.num_balls
        names = [h.name for h in view._ball_handles]
        assert all(any(n.startswith(f"/robot/{link}/ball_") for link in geometry.links) for n in names)
        link = "lwr_arm_7_link"  # its balls move with its frame
        view.set_time(0.0)
        p0 = np.array(view._frames[link].position)
        view.set_time(2.0)
        p1 = np.array(view._frames[link].position)
        assert np.linalg.norm(p1 - p0) > 0.05
        T = robot.get_global_link_transform(link, Q[:, 1])
        np.testing.assert_allclose(p1, np.asarray(T)[:3, 3].ravel(), atol=1e-6)
    finally:
        view.stop()


def test_browser_page_shows_the_cloud(robot, geometry, scene, Q, tmp_path):
    from test_visualize_browser import _without_notice, screenshot

    plan_file = viz.save_plan(str(tmp_path / "plan.npz"), robot, Q, [0.0, 2.0], obstacles=scene, geometry=geometry)
    view = viz.serve(optas.robots.path("kuka_lwr"), plan=plan_file, port=0, block=False, autoplay=False)
    try:
        # The page fades materials in: on a loaded machine look again with a longer budget.
        for budget in (6000, 12000, 20000):
            img = _without_notice(screenshot(view.url, tmp_path / f"view_{budget}.png", budget_ms=budget))
            if (hue_pixels(img, SHAPE_RGBA["points"][:3], 12, 0.15) > 200
                    and hue_pixels(img, SHAPE_RGBA["box"][:3], 12, 0.08) > 200):
                break
    finally:
        view.stop()
    assert hue_pixels(img, SHAPE_RGBA["points"][:3], 12, 0.15) > 200, "the point cloud is not on the page"
    assert hue_pixels(img, SHAPE_RGBA["box"][:3], 12, 0.08) > 200, "the box is not on the page"


def test_show_plan_and_cli_view_of_a_collision_plan(robot, geometry, scene, Q, tmp_path):
    from optas.cli import main

    png = viz.show_plan(robot, Q, obstacles=scene, geometry=geometry, png=str(tmp_path / "plan.png"),
                        save=str(tmp_path / "plan.npz"))
    assert hue_pixels(read_png(png), SHAPE_RGBA["capsule"][:3]) > 200
    saved = viz.load_plan(str(tmp_path / "plan.npz"))
    assert len(saved.shapes) == 4 and list(saved.balls) == geometry.links
    out = tmp_path / "cli.png"
    urdf = optas.robots.path("kuka_lwr")
    assert main(["view", urdf, "--plan", str(tmp_path / "plan.npz"), "--png", str(out), "--no-browser"]) == 0
    img = read_png(str(out))
    assert hue_pixels(img, SHAPE_RGBA["points"][:3]) > 500 and hue_pixels(img, BALL_RGBA[:3], 5, 0.2) > 50


# ------------------------------------------------------------------ clearance


def _world_balls(robot, geometry, q):
    """Ball centres (N×3) and radii, from the links' transforms here (not geometry.ball_centers)."""
    centers, radii = [], []
    for link, b in geometry.shapes.items():
        T = np.asarray(robot.get_global_link_transform(link, q))
        centers.append(b.centers @ T[:3, :3].T + T[:3, 3])
        radii.append(b.radii)
    return np.vstack(centers), np.concatenate(radii)


def test_clearance_curves_match_distances_computed_here(robot, geometry, tmp_path):
    exact = oc.robot_geometry(robot, smoothing=0.0)  # the plain minimum over balls
    rng = np.random.default_rng(3)
    lo = np.asarray(robot.lower_actuated_joint_limits.full()).ravel()
    hi = np.asarray(robot.upper_actuated_joint_limits.full()).ravel()
    Q = rng.uniform(0.8 * lo, 0.8 * hi, (12, 7)).T
    c, R = np.array([0.45, 0.2, 0.5]), 0.08
    cloud = rng.uniform([0.2, -0.4, 0.1], [0.7, 0.4, 0.9], (400, 3))
    obstacles = [oc.Sphere("ball", c, R), oc.Points("cloud", cloud, 0.01)]

    curves = viz.clearance_curves(exact, Q, obstacles)
    assert list(curves) == ["ball", "cloud", "self"]
    ball, pts, own = [], [], []
    pairs = exact.self_pairs()
    for k in range(Q.shape[1]):
        C, r = _world_balls(robot, exact, Q[:, k])
        ball.append(np.min(np.linalg.norm(C - c, axis=1) - r - R))
        D = np.linalg.norm(C[:, None, :] - cloud[None, :, :], axis=2)
        pts.append(np.min(D - r[:, None]) - 0.01)
        links = exact.ball_links()
        d = []
        for a, b in pairs:
            ia = [i for i, n in enumerate(links) if n == a]
            ib = [i for i, n in enumerate(links) if n == b]
            d.append(np.min(np.linalg.norm(C[ia, None] - C[None, ib], axis=2) - r[ia, None] - r[None, ib]))
        own.append(min(d))
    np.testing.assert_allclose(curves["ball"], ball, atol=1e-5)  # safe_norm is at most 1 µm below ‖·‖
    np.testing.assert_allclose(curves["cloud"], pts, atol=1e-9)
    np.testing.assert_allclose(curves["self"], own, atol=1e-5)

    # With the default smoothing the curves are the solver's rows: below the exact minimum by at most
    # smoothing·log(balls on a link).
    smooth = viz.clearance_curves(geometry, Q, obstacles)
    slack = geometry.smoothing * np.log(max(len(b.radii) for b in geometry.shapes.values())) + 1e-5
    assert np.all(smooth["ball"] <= np.array(ball) + 1e-6) and np.all(smooth["ball"] >= np.array(ball) - slack)
    np.testing.assert_allclose(smooth["cloud"], pts, atol=1e-9)  # clouds are exact either way

    png = viz.clearance_plot(exact, Q, np.linspace(0, 1.1, 12), obstacles, margin=0.02,
                             png=str(tmp_path / "clearance.png"), title="LWR")
    img = read_png(png)
    assert img.shape[0] > 300 and img.shape[1] > 500 and (img.min(axis=2) < 128).mean() > 0.005
    # default x axis: steps; self-collision off; shape dicts as obstacles (a plan's shapes)
    plan = viz.make_plan(robot, Q, obstacles=obstacles)
    curves2 = viz.clearance_curves(exact, Q, plan.shapes, self_collision=False)
    assert list(curves2) == ["ball", "cloud"]
    np.testing.assert_allclose(curves2["ball"], curves["ball"])
    assert viz.clearance_plot(exact, Q, obstacles=plan.shapes, png=str(tmp_path / "steps.png"),
                              self_collision=False).endswith("steps.png")


def test_clearance_errors(robot, geometry, tmp_path):
    Q = np.tile(HOME[:, None], (1, 3))
    with pytest.raises(ValueError, match="depends on builder parameters"):
        viz.clearance_curves(geometry, Q, [oc.Sphere("s", cs.SX.sym("p", 3), 0.1)])
    with pytest.raises(optas.exceptions.ShapeError, match="transpose"):
        viz.clearance_curves(geometry, Q.T, [])
    with pytest.raises(ValueError, match="t has 2 times"):
        viz.clearance_plot(geometry, Q, [0.0, 1.0], png=str(tmp_path / "c.png"))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        viz.clearance_plot(geometry, Q, png=str(tmp_path / "nope" / "c.png"))
    empty = viz.clearance_curves(geometry, Q, [oc.Points("none")], self_collision=False)
    assert np.all(np.isinf(empty["none"]))
    assert Path(viz.clearance_plot(geometry, Q, obstacles=[oc.Points("none")], margin=0.01,
                                   png=str(tmp_path / "e.png"))).is_file()
