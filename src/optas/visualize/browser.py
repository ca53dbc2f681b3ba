"""The browser view: an interactive, animated 3-D page of a robot and its plan (viser).

:func:`serve` starts a web server on 127.0.0.1 (loopback only); open the printed URL. The
page is viser's prebuilt client shipped inside the ``viser`` wheel, so it loads nothing
from the internet. The scene, in the robot's root frame (z up, metres):

- the robot from its URDF visuals (the same meshes and colours as the VTK view);
- a plan's trajectory, played in real time (GUI: play/pause, time slider, speed);
- obstacles as translucent red spheres, target paths as coloured lines;
- a plan's :mod:`optas.collision` shapes (boxes, capsules, spheres, planes as square patches, point
  clouds) and the robot's fitted collision balls, attached to their links so that they move with the
  plan (GUI: a checkbox shows or hides them);
- optionally the path of one link (``trace_link``) and a floor grid.
"""

from __future__ import annotations

import threading
import time
import warnings
from typing import Optional, Sequence, Tuple, Union, cast

import numpy as np

from .plan import (
    BALL_RGBA,
    SHAPE_RGBA,
    Plan,
    balls_in_world,
    capsule_mesh,
    load_plan,
    make_plan,
    normalize_balls,
    normalize_paths,
    plane_patch,
    shape_extent_points,
    split_obstacles,
)
from .urdf_visuals import check_links, link_poser, matrix_to_wxyz, robot_visual_parts

_LOOPBACK = {"127.0.0.1", "localhost", "::1"}
_PATH_COLOURS = [(30, 200, 60), (40, 120, 255), (255, 170, 0), (200, 60, 220), (0, 200, 200)]


def _load_robot(robot):
    if isinstance(robot, str):
        from ..models import RobotModel

        if robot.endswith(".xacro"):
            return RobotModel(xacro_filename=robot)
        return RobotModel(urdf_filename=robot)
    return robot


def _rgb255(rgb: Sequence[float]) -> Tuple[int, int, int]:
    return cast(Tuple[int, int, int], tuple(int(round(255 * c)) for c in rgb[:3]))


def _free_port(host: str) -> int:
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class ViewServer:
    """A running browser view. Use :attr:`url`; :meth:`set_configuration`, :meth:`set_time`,
    :meth:`play`; :meth:`wait` blocks until Ctrl-C; :meth:`stop` shuts it down."""

    def __init__(self, robot, plan: Optional[Plan] = None, obstacles=None, paths=None,
                 host: str = "127.0.0.1", port: int = 8080, trace_link: Optional[str] = None,
                 grid: bool = True, autoplay: bool = True, loop: bool = True, fps: float = 30.0,
                 q: Optional[Sequence[float]] = None, geometry=None, plane_size: float = 2.0):
        if host not in _LOOPBACK:
            raise ValueError(f"the browser view serves on the loopback interface only (127.0.0.1), not {host!r}")
        try:
            import viser
        except ImportError as e:
            raise ImportError(f"the browser view needs viser ({e}); "
                              "install it with: pip install 'optas[viz]'") from None
        self.robot = robot
        self.plan = plan
        self.loop = loop
        self.fps = float(fps)
        self._Q = plan.Q_for(robot) if plan is not None else None
        obstacles, shapes = split_obstacles(obstacles)
        paths = normalize_paths(paths)
        if plan is not None:
            obstacles = np.vstack([plan.obstacles, obstacles])
            paths = {**plan.paths, **paths}
            shapes = plan.shapes + shapes
        balls = normalize_balls(geometry) if geometry is not None else (plan.balls if plan is not None else {})
        if trace_link is not None:
            check_links(robot, [trace_link], "trace_link link")
        if balls:
            check_links(robot, list(balls), "ball link (not a link of the robot)")
        q0 = np.zeros(robot.ndof) if q is None else np.asarray(q, dtype=float).ravel()
        if self._Q is not None and q is None:
            q0 = self._Q[:, 0]

        port = int(port)
        if port == 0:
            port = _free_port(host)  # viser's own port=0 handling leaves the page unable to connect
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.host, self.port = host, self.server.get_port()
        scene = self.server.scene
        scene.set_up_direction("+z")
        self.server.gui.configure_theme(show_logo=False, dark_mode=False)

        self._parts = robot_visual_parts(robot)
        # balls hang from their links' frames too, so those links need frames even without visuals
        framed = {p.link for p in self._parts} | set(balls)
        self._links = [link for link in robot.link_names if link in framed]
        self._poser = link_poser(robot, self._links)
        self._frames = {link: scene.add_frame(f"/robot/{link}", show_axes=False) for link in self._links}
        for i, part in enumerate(self._parts):
            rgb = cast(Tuple[int, int, int], tuple(int(round(255 * c)) for c in part.rgba[:3]))
            scene.add_mesh_simple(
                f"/robot/{part.link}/visual_{i}", part.vertices, part.faces, color=rgb,
                opacity=None if part.rgba[3] >= 1.0 else float(part.rgba[3]),
                wxyz=matrix_to_wxyz(part.T_link_visual[:3, :3]), position=part.T_link_visual[:3, 3],
            )
        for k, (x, y, z, r) in enumerate(obstacles):
            scene.add_icosphere(f"/obstacles/sphere_{k}", radius=float(r), color=(230, 40, 40), opacity=0.6,
                                position=(float(x), float(y), float(z)))
        lo, hi = self._bounds(q0, obstacles, shapes, balls)
        self._shape_handles: list = []
        for k, sh in enumerate(shapes):
            self._shape_handles += self._add_shape(f"/shapes/{k}_{sh['kind']}", sh, 0.5 * (lo + hi), plane_size)
        # children of the link frames (link-frame centres), so they move with the animated plan
        self._ball_handles: list = []
        for link, B in balls.items():
            for i, (x, y, z, radius) in enumerate(B):
                self._ball_handles.append(scene.add_icosphere(
                    f"/robot/{link}/ball_{i}", radius=float(radius), color=_rgb255(BALL_RGBA), opacity=BALL_RGBA[3],
                    subdivisions=2, position=(float(x), float(y), float(z))))
        for k, (name, P) in enumerate(paths.items()):
            self._add_path(f"/paths/{name}", P, _PATH_COLOURS[k % len(_PATH_COLOURS)])
        if trace_link is not None and self._Q is not None:
            poser = link_poser(robot, [trace_link])
            P = np.column_stack([poser(self._Q[:, i])[trace_link][:3, 3] for i in range(self._Q.shape[1])])
            self._add_path(f"/trace/{trace_link}", P, (250, 200, 0))
        if grid:
            scene.add_grid("/grid", width=4.0, height=4.0, cell_size=0.1, section_size=0.5)

        self.set_configuration(q0)
        self._frame_camera(lo, hi)

        # GUI: play/pause and a time slider over the plan.
        self._playing = threading.Event()
        self._stop = threading.Event()
        self._time = 0.0
        self._thread = None
        self._slider = None
        self._syncing = False  # set while Python moves the slider, so its callback does not echo
        if plan is not None and plan.t.size > 1:
            gui = self.server.gui
            t0, t1 = float(plan.t[0]), float(plan.t[-1])
            self._slider = gui.add_slider("time [s]", min=t0, max=t1, step=max((t1 - t0) / 1000.0, 1e-3),
                                          initial_value=t0)
            self._play_box = gui.add_checkbox("play", initial_value=autoplay)
            self._speed = gui.add_slider("speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)

            @self._slider.on_update
            def _(_event) -> None:
                if not self._syncing and not self._playing.is_set():
                    assert self._slider is not None
                    self.set_time(float(self._slider.value))

            @self._play_box.on_update
            def _(_event) -> None:
                self.play(bool(self._play_box.value))

            self._time = t0
            self.play(autoplay)
            self._thread = threading.Thread(target=self._run, name="optas-view-player", daemon=True)
            self._thread.start()
        if self._ball_handles or self._shape_handles:
            self._add_collision_toggles()

    @property
    def url(self) -> str:
        """Address of the page."""
        return f"http://{self.host}:{self.port}/"

    def _add_path(self, name: str, P: np.ndarray, colour) -> None:
        P = np.asarray(P, dtype=float)
        if P.shape[1] < 2:
            self.server.scene.add_icosphere(name, radius=0.01, color=colour, position=tuple(P[:, 0]))
            return
        segments = np.stack([P[:, :-1].T, P[:, 1:].T], axis=1)  # (M-1)×2×3
        self.server.scene.add_line_segments(name, segments.astype(np.float32), colors=colour, thickness=4.0,
                                            thickness_units="screen")

    def _bounds(self, q, obstacles: np.ndarray, shapes, balls) -> Tuple[np.ndarray, np.ndarray]:
        """Corners (lo, hi, m) of a box holding the robot at ``q`` and the scene (planes excepted)."""
        poses = self._poser(q)
        pts = [T[:3, 3] for T in poses.values()] or [np.zeros(3)]
        pts += [o[:3] + s * o[3] for o in obstacles for s in (-1, 1)]
        pts += [p for sh in shapes for p in shape_extent_points(sh)]
        if balls:
            pts += [c + s * r for *c, r in balls_in_world(balls, poses) for s in (-1, 1)]
        xyz = np.array(pts, dtype=float).reshape(-1, 3)
        return xyz.min(axis=0), xyz.max(axis=0)

    def _add_shape(self, name: str, shape, centre: np.ndarray, plane_size: float) -> list:
        """Draw one plan shape (see :data:`optas.visualize.plan.SHAPE_FIELDS`); its scene handles."""
        scene = self.server.scene
        kind = shape["kind"]
        *rgb, alpha = SHAPE_RGBA[kind]
        colour = _rgb255(rgb)
        opacity = None if alpha >= 1.0 else float(alpha)
        if kind == "sphere":
            return [scene.add_icosphere(name, radius=float(shape["radius"]), color=colour, opacity=opacity,
                                        position=tuple(shape["position"]))]
        if kind == "box":
            R = np.asarray(shape["rotation"], dtype=float)
            return [scene.add_box(name, color=colour, dimensions=tuple(2.0 * np.asarray(shape["half_extents"])),
                                  opacity=opacity, wxyz=matrix_to_wxyz(R), position=tuple(shape["position"]))]
        if kind == "capsule":
            V, F = capsule_mesh(shape["p0"], shape["p1"], float(shape["radius"]))
            return [scene.add_mesh_simple(name, V.astype(np.float32), F.astype(np.uint32), color=colour,
                                          opacity=opacity)]
        if kind == "plane":
            V, F = plane_patch(shape["normal"], float(shape["offset"]), centre, plane_size)
            return [scene.add_mesh_simple(name, V.astype(np.float32), F.astype(np.uint32), color=colour,
                                          opacity=opacity, side="double")]
        P = np.asarray(shape["points"], dtype=np.float32).reshape(-1, 3)
        if not len(P):
            return []
        # point_size is in metres here: the cloud's balls, but never smaller than 1 cm so they show
        return [scene.add_point_cloud(name, P, colors=colour, point_size=max(2.0 * float(shape["radius"]), 0.01),
                                      point_shape="circle")]

    def _add_collision_toggles(self) -> None:
        gui = self.server.gui
        if self._ball_handles:
            box = gui.add_checkbox("collision balls", initial_value=True)

            @box.on_update
            def _(_event) -> None:
                for h in self._ball_handles:
                    h.visible = bool(box.value)

        if self._shape_handles:
            shapes_box = gui.add_checkbox("obstacles", initial_value=True)

            @shapes_box.on_update
            def _(_event) -> None:
                for h in self._shape_handles:
                    h.visible = bool(shapes_box.value)

    def _frame_camera(self, lo: np.ndarray, hi: np.ndarray) -> None:
        centre = 0.5 * (lo + hi)
        size = max(float(np.max(hi - lo)), 0.3)
        cam = self.server.initial_camera
        cam.look_at = tuple(centre)
        cam.position = tuple(centre + size * np.array([1.6, 1.3, 0.9]))
        cam.up = (0.0, 0.0, 1.0)

    def set_configuration(self, q: Union[Sequence[float], np.ndarray]) -> None:
        """Show the robot at joint positions ``q`` (ndof, in ``robot.actuated_joint_names`` order)."""
        poses = self._poser(q)
        with self.server.atomic():
            for link, T in poses.items():
                frame = self._frames[link]
                frame.position = T[:3, 3]
                frame.wxyz = matrix_to_wxyz(T[:3, :3])

    def set_time(self, t: float) -> None:
        """Show the plan at time ``t`` (s), interpolating linearly between its samples."""
        if self.plan is None:
            raise ValueError("this view has no plan; use set_configuration(q)")
        assert self._Q is not None  # set with the plan
        self._time = float(np.clip(t, self.plan.t[0], self.plan.t[-1]))
        q = np.array([np.interp(self._time, self.plan.t, row) for row in self._Q])
        self.set_configuration(q)
        if self._slider is not None:
            self._syncing = True
            try:
                self._slider.value = self._time  # type: ignore[misc]  # viser's setter is not next to its getter
            finally:
                self._syncing = False

    def play(self, on: bool = True) -> None:
        """Start (or pause) the animation of the plan."""
        (self._playing.set if on else self._playing.clear)()

    def _run(self) -> None:
        assert self.plan is not None  # the player runs only with a plan
        t0, t1 = float(self.plan.t[0]), float(self.plan.t[-1])
        last = time.perf_counter()
        while not self._stop.is_set():
            time.sleep(1.0 / self.fps)
            now = time.perf_counter()
            dt, last = now - last, now
            if not self._playing.is_set():
                continue
            t = self._time + dt * float(self._speed.value)
            if t > t1:
                if self.loop:
                    t = t0 + (t - t1) % max(t1 - t0, 1e-9)
                else:
                    t = t1
                    self._playing.clear()
            try:
                self.set_time(t)
            except Exception as e:  # a client disconnecting mid-update must not kill the player
                warnings.warn(f"browser view: animation step failed: {e}", stacklevel=1)

    def wait(self) -> None:
        """Block until Ctrl-C, then stop the server."""
        try:
            while not self._stop.is_set():
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def stop(self) -> None:
        """Stop the animation and the server (frees the port)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.server.stop()


def serve(robot, plan: Union[None, str, Plan] = None, Q=None, t=None, obstacles=None, paths=None,
          host: str = "127.0.0.1", port: int = 8080, block: bool = True, trace_link: Optional[str] = None,
          q=None, autoplay: bool = True, grid: bool = True, geometry=None) -> ViewServer:
    """Serve an interactive 3-D page of ``robot`` and, if given, its plan, at ``http://host:port/``.

    Args:
        robot: a :class:`~optas.models.RobotModel` or the path of a URDF/xacro file.
        plan: a :class:`~optas.visualize.Plan` or a plan file (see :mod:`optas.visualize.plan`);
            or give ``Q`` (ndof×N) and ``t`` (N, s) directly.
        obstacles: spheres ``[x, y, z, r]`` (m) and/or optas.collision obstacles (numbers) added to
            the plan's.
        paths: target paths ``{name: 3×M}`` (m) added to the plan's.
        geometry: a :class:`~optas.collision.RobotGeometry` whose fitted balls are drawn on the links
            (default: the plan's ``balls``, if any).
        host: ``127.0.0.1`` (only loopback is allowed); port: TCP port (0 picks a free one).
        block: wait until Ctrl-C (``False`` returns the running :class:`ViewServer`).
        trace_link: draw the path of this link's origin over the plan.
        q: configuration to show when there is no plan.
    """
    robot = _load_robot(robot)
    if isinstance(plan, str):
        plan = load_plan(plan)
    if plan is None and Q is not None:
        plan = make_plan(robot, Q, t)
    view = ViewServer(robot, plan, obstacles, paths, host, port, trace_link=trace_link, grid=grid,
                      autoplay=autoplay, q=q, geometry=geometry)
    print(f"optas view: {view.url}  (Ctrl-C to stop)", flush=True)
    if block:
        view.wait()
    return view
