"""One call to look at a plan: a PNG from the VTK view and, optionally, the browser view."""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence, Union

import numpy as np

from .plan import Plan, load_plan, make_plan, normalize_balls


def _scene_bounds(robot, Q: np.ndarray, obstacles: np.ndarray, paths, shapes=(), balls=None):
    """Corners (lo, hi) of a box (world frame, m) holding the robot over the plan and the scene
    (planes excepted: they are unbounded)."""
    from .plan import balls_in_world, shape_extent_points
    from .urdf_visuals import link_poser

    poser = link_poser(robot, robot.link_names)
    idx = np.unique(np.linspace(0, Q.shape[1] - 1, min(Q.shape[1], 8)).astype(int))
    pts = [T[:3, 3] for i in idx for T in poser(Q[:, i]).values()]
    pts += [o[:3] + s * o[3] for o in obstacles for s in (-1, 1)]
    pts += [p for P in paths.values() for p in P.T]
    pts += [p for sh in shapes for p in shape_extent_points(sh)]
    if balls:
        W = balls_in_world(balls, poser(Q[:, -1]))
        pts += [c + s * r for *c, r in W for s in (-1, 1)]
    xyz = np.array(pts, dtype=float).reshape(-1, 3)
    return xyz.min(axis=0), xyz.max(axis=0)


def _scene_camera(robot, Q: np.ndarray, obstacles: np.ndarray, paths, shapes=(), balls=None):
    """A camera (position, focal point) that frames the robot over the plan and the scene."""
    return _camera_for(*_scene_bounds(robot, Q, obstacles, paths, shapes, balls))


def _camera_for(lo: np.ndarray, hi: np.ndarray):
    """A camera (position, focal point) that frames the box from ``lo`` to ``hi`` (m)."""
    centre = 0.5 * (lo + hi)
    size = max(float(np.linalg.norm(hi - lo)), 0.4)
    return centre + size * np.array([1.3, 1.1, 0.8]), centre


def render_plan(robot, plan: Plan, png: str = "plan.png", window_size: Sequence[int] = (1280, 720),
                ghosts: int = 5, trace_link: Optional[str] = None, background_color=(1.0, 1.0, 1.0),
                geometry=None, plane_size: float = 2.0) -> str:
    """Render ``plan`` for ``robot`` to ``png``: faded robots along the plan, the final
    configuration solid, obstacles (spheres and the plan's shapes), target paths, a floor grid and,
    when the plan has them (or ``geometry``, a :class:`~optas.collision.RobotGeometry`, gives them),
    the robot's fitted collision balls at the final configuration. A plane is drawn as a square
    ``plane_size`` m wide under the scene's centre. Returns the path."""
    from .urdf_visuals import check_links
    from .vtk_view import Visualizer

    Q = plan.Q_for(robot)
    balls = normalize_balls(geometry) if geometry is not None else plan.balls
    if balls:
        check_links(robot, list(balls), "ball link (not a link of the robot)")
    lo, hi = _scene_bounds(robot, Q, plan.obstacles, plan.paths, plan.shapes, balls)
    position, focal = _camera_for(lo, hi)
    vis = Visualizer(window_size=window_size, background_color=background_color, camera_position=position,
                     camera_focal_point=focal, offscreen=True)
    vis.grid_floor(num_cells=4, stride=0.5, rgb=(0.55, 0.55, 0.55), linewidth=2.0, inner_rgb=(0.8, 0.8, 0.8))
    n = Q.shape[1]
    idx = np.unique(np.linspace(0, n - 1, max(2, min(ghosts, n))).astype(int)) if n > 1 else np.array([0])
    alphas = np.linspace(0.15, 0.45, len(idx))
    for i, a in zip(idx[:-1], alphas[:-1]):
        vis.robot(robot, Q[:, i], alpha=float(a))
    vis.robot(robot, Q[:, idx[-1]], alpha=1.0)
    _skeleton(vis, robot, Q[:, idx[-1]])
    for x, y, z, r in plan.obstacles:
        vis.sphere(float(r), [x, y, z], rgb=(0.9, 0.15, 0.15), alpha=0.5, theta_resolution=32, phi_resolution=32)
    for shape in plan.shapes:
        vis.obstacle(shape, center=0.5 * (lo + hi), plane_size=plane_size)
    if balls:
        vis.collision_balls(robot, Q[:, idx[-1]], balls)
    colours = [(0.1, 0.75, 0.25), (0.15, 0.45, 1.0), (1.0, 0.65, 0.0)]
    for k, P in enumerate(plan.paths.values()):
        vis.polyline(P, colours[k % len(colours)], 1.0, 4.0)
    if trace_link is not None:
        from .urdf_visuals import check_links, link_poser

        check_links(robot, [trace_link], "trace_link link")
        poser = link_poser(robot, [trace_link])
        vis.polyline(np.column_stack([poser(Q[:, i])[trace_link][:3, 3] for i in range(n)]), (0.9, 0.7, 0.0), 1.0, 3.0)
    return vis.save(png)


def _skeleton(vis, robot, q) -> None:
    """Draw a stick figure (joint origins joined along the tree) through the links that have
    no visual geometry (e.g. a description shipped without its meshes), so the arm still shows."""
    from .urdf_visuals import link_poser

    urdf = robot.get_urdf()
    bare = {link.name for link in urdf.links
            if not getattr(link, "visuals", None) and getattr(link, "visual", None) is None}
    missing = {link.name for link in urdf.links for v in (getattr(link, "visuals", None) or [])
               if getattr(getattr(v, "geometry", None), "filename", None) and not _mesh_found(robot, v)}
    without = bare | missing
    if not without:
        return
    poses = link_poser(robot, robot.link_names)(q)
    for j in urdf.joints:
        if j.child in without or j.parent in without:
            a, b = poses[j.parent][:3, 3], poses[j.child][:3, 3]
            if np.linalg.norm(b - a) > 1e-6:
                vis.polyline(np.column_stack([a, b]), (0.35, 0.35, 0.4), 1.0, 6.0)
            vis.sphere(0.02, b.tolist(), rgb=(0.2, 0.2, 0.25), alpha=1.0)


def _mesh_found(robot, visual) -> bool:
    from .urdf_visuals import resolve_mesh_filename

    try:
        return resolve_mesh_filename(visual.geometry.filename, robot.get_urdf_dirname())[0] is not None
    except Exception:
        return False


def show_plan(robot, Q=None, t=None, obstacles=None, paths=None, png: Optional[str] = "plan.png",
              browser: bool = False, port: int = 8080, plan: Union[None, str, Plan] = None,
              trace_link: Optional[str] = None, save: Optional[str] = None, block: bool = True,
              geometry=None):
    """Look at a solved trajectory: save a rendered PNG and, with ``browser=True``, serve the
    interactive browser view (blocks until Ctrl-C unless ``block=False``).

    Args:
        robot: a :class:`~optas.models.RobotModel` (or a URDF path).
        Q: ``ndof×N`` joint positions (list, NumPy, ``casadi.DM``); or give ``plan``.
        t: ``N`` times (s); default evenly spaced over 5 s.
        obstacles: spheres, e.g. ``[([x, y, z], r), ...]`` or a ``K×4`` array (m), and/or
            :mod:`optas.collision` obstacles with numbers (boxes, capsules, planes, point clouds).
        paths: target paths ``{name: 3×M}`` (m).
        geometry: a :class:`~optas.collision.RobotGeometry`: draw (and save) the robot's fitted balls.
        png: output image (``None`` renders nothing).
        browser: also serve the browser view on ``http://127.0.0.1:port/``.
        save: also write the plan to this ``.npz``/``.json`` file (for ``optas view``).
    Returns:
        The PNG path, or ``(png, ViewServer)`` when ``browser`` and not ``block``.
    """
    from .browser import _load_robot

    robot = _load_robot(robot)
    if isinstance(plan, str):
        plan = load_plan(plan)
    if plan is None:
        if Q is None:
            raise ValueError("show_plan needs Q (ndof×N) or plan=")
        plan = make_plan(robot, Q, t, obstacles=obstacles, paths=paths, geometry=geometry)
    elif geometry is not None:
        plan = dataclasses.replace(plan, balls=normalize_balls(geometry))
    if save:
        from .plan import write_plan

        write_plan(save, plan)
    out = render_plan(robot, plan, png, trace_link=trace_link) if png else None
    if browser:
        from .browser import serve

        view = serve(robot, plan=plan, port=port, block=block, trace_link=trace_link)
        if not block:
            return out, view
    return out
