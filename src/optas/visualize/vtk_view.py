"""The VTK 3-D view (:class:`Visualizer`): on screen when there is a display, off screen otherwise.

Positions are in metres in the world (robot root) frame; orientations are a quaternion
``[x, y, z, w]`` or Euler angles (``euler_seq``, radians unless ``euler_degrees``); colours
are RGB in [0, 1], ``alpha`` is the opacity in [0, 1].

Off-screen rendering uses the VTK wheel's EGL (or OSMesa) back end, so ``save()`` works on
a machine without a display (CI, a server) and returns at once.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any, Dict, List, Optional, Sequence, Union, cast

import numpy as np

from .urdf_visuals import VisualPart, check_links, link_poser, robot_visual_parts

ArrayLike = Union[Sequence[float], np.ndarray, "object"]


def has_display() -> bool:
    """Whether an on-screen window can be opened here (X11/Wayland on Linux; always elsewhere)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _import_vtk(offscreen: bool):
    """Import the VTK modules we use (only here: ``import optas`` must not load VTK)."""
    if offscreen and sys.platform.startswith("linux") and "VTK_DEFAULT_OPENGL_WINDOW" not in os.environ:
        # Without a display VTK would first try X11 and print a warning; go to EGL directly
        # (the VTK >= 9.4 wheels fall back to OSMesa if EGL is missing too).
        os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"
    try:
        import vtkmodules.vtkInteractionStyle  # noqa: F401  (registers the interactor styles)
        import vtkmodules.vtkRenderingFreeType  # noqa: F401  (text)
        import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL back end)
        from vtkmodules import (
            vtkCommonCore,
            vtkCommonDataModel,
            vtkCommonTransforms,
            vtkFiltersCore,
            vtkFiltersSources,
            vtkIOGeometry,
            vtkIOImage,
            vtkRenderingCore,
        )
        from vtkmodules.util import numpy_support
    except ImportError as e:
        raise ImportError(
            f"optas.Visualizer needs VTK ({e}); install it with: pip install 'optas[viz]' (or pip install 'vtk>=9.4')"
        ) from None

    class _V:
        pass

    v: Any = _V()  # a namespace: its attributes are set below
    for mod in (vtkCommonCore, vtkCommonDataModel, vtkCommonTransforms, vtkFiltersCore, vtkFiltersSources,
                vtkIOGeometry, vtkIOImage, vtkRenderingCore, vtkmodules.vtkRenderingFreeType,
                vtkmodules.vtkInteractionStyle):
        for name in dir(mod):
            if name.startswith("vtk"):
                setattr(v, name, getattr(mod, name))
    v.numpy_support = numpy_support
    return v


def _vec(x, n: Optional[int] = None, what: str = "value") -> np.ndarray:
    a = np.array(x, dtype=float).ravel()
    if n is not None and a.size != n:
        raise ValueError(f"{what} needs {n} entries, got {a.size}")
    return a


def _points_rows(points, what: str) -> np.ndarray:
    """Points as an M×3 array from 3×M columns (or M×3 rows when M ≠ 3)."""
    P = np.array(points, dtype=float)
    if P.ndim == 1 and P.size in (0, 3):
        P = P.reshape(3, -1)
    if P.ndim != 2 or 3 not in P.shape:
        raise ValueError(f"{what} must be 3×M (or M×3), got shape {P.shape}")
    return np.ascontiguousarray(P.T if P.shape[0] == 3 else P)


def _rotation(orientation, euler_seq: str = "xyz", euler_degrees: bool = False) -> np.ndarray:
    """3×3 rotation from a quaternion ``[x, y, z, w]`` or Euler angles."""
    from scipy.spatial.transform import Rotation

    o = _vec(orientation)
    if o.size == 4:
        return cast(np.ndarray, Rotation.from_quat(o).as_matrix())
    if o.size == 3:
        return cast(np.ndarray, Rotation.from_euler(euler_seq, o, degrees=euler_degrees).as_matrix())
    raise ValueError(f"orientation must be a quaternion [x, y, z, w] (4) or Euler angles (3), got {o.size} entries")


def _transform(position, orientation, euler_seq="xyz", euler_degrees=False) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rotation(orientation, euler_seq, euler_degrees)
    T[:3, 3] = _vec(position, 3, "position")
    return T


def alphas_from_spec(alpha_spec: Optional[Dict], n: int) -> List[float]:
    """Opacity of each of ``n`` frames of a trajectory from an ``alpha_spec``.

    Styles: ``"none"`` all 1; ``"A"`` ramp ``alpha_min``→``alpha_max``; ``"B"`` all
    ``alpha_min`` but the last (``alpha_max``); ``"C"`` ``alpha_start``, then
    ``alpha_mid``, then ``alpha_end``.
    """
    spec = dict(alpha_spec or {"style": "none"})
    style = spec.get("style", "none")
    if style == "none":
        return [1.0] * n
    if style == "A":
        return cast(List[float], np.linspace(spec.get("alpha_min", 0.1), spec.get("alpha_max", 1.0), n).tolist())
    if style == "B":
        return [spec.get("alpha_min", 0.1)] * (n - 1) + [spec.get("alpha_max", 1.0)]
    if style == "C":
        if n == 1:
            return [spec.get("alpha_end", 1.0)]
        return [spec.get("alpha_start", 1.0)] + [spec.get("alpha_mid", 0.1)] * (n - 2) + [spec.get("alpha_end", 1.0)]
    raise ValueError(f"unknown alpha_spec style {style!r}; expected 'none', 'A', 'B' or 'C'")


class _Animation:
    """Frames of actors shown one at a time, on screen by a VTK timer."""

    def __init__(self, frames: List[list], duration: float):
        self.frames = frames
        self.duration = float(duration)
        self.step = 0

    def show(self, step: int) -> None:
        self.step = step % len(self.frames)
        for i, frame in enumerate(self.frames):
            for a in frame:
                a.SetVisibility(i == self.step)


class Visualizer:
    """A 3-D view of robots, frames, primitives, meshes and trajectories (VTK).

    Args:
        window_size: ``[width, height]`` in pixels.
        background_color: RGB in [0, 1].
        camera_position: where the camera is, world frame (m).
        camera_focal_point: the point it looks at, world frame (m).
        camera_view_up: its up direction, world frame.
        quit_after_delay: close an on-screen window after this many seconds.
        offscreen: render without a window; default: off screen when there is no display.
    """

    def __init__(
        self,
        window_size: Sequence[int] = (1440, 810),
        background_color: ArrayLike = (0.0, 0.0, 0.0),
        camera_position: ArrayLike = (2.0, 2.0, 2.0),
        camera_focal_point: ArrayLike = (0.0, 0.0, 0.0),
        camera_view_up: ArrayLike = (0.0, 0.0, 1.0),
        quit_after_delay: Optional[float] = None,
        offscreen: Optional[bool] = None,
    ):
        self.offscreen = (not has_display()) if offscreen is None else bool(offscreen)
        self._vtk = v = _import_vtk(self.offscreen)
        self.ren = v.vtkRenderer()
        self.ren.SetBackground(*_vec(background_color, 3, "background_color"))
        self.renWin = v.vtkRenderWindow()
        self.renWin.SetOffScreenRendering(1 if self.offscreen else 0)
        # Smooth edges; FXAA is not used because it blanks the off-screen (EGL) read-back.
        self.renWin.SetMultiSamples(8)
        self.renWin.AddRenderer(self.ren)
        self.renWin.SetSize(int(window_size[0]), int(window_size[1]))
        self.renWin.SetWindowName("optas")
        self.camera = self.ren.GetActiveCamera()
        self.camera.SetPosition(*_vec(camera_position, 3, "camera_position"))
        self.camera.SetFocalPoint(*_vec(camera_focal_point, 3, "camera_focal_point"))
        self.camera.SetViewUp(*_vec(camera_view_up, 3, "camera_view_up"))
        self.iren: Any = None  # the vtkRenderWindowInteractor, once shown on screen
        self.quit_after_delay = quit_after_delay
        self.actors: List = []
        self.animate_callbacks: List[_Animation] = []
        self._polydata: Dict[tuple, object] = {}
        self._camera_set_by_user = True

    # ----------------------------------------------------------------- camera

    def reset_camera(self, position: Optional[ArrayLike] = None, view_dir: Optional[ArrayLike] = None,
                     view_up: Optional[ArrayLike] = None) -> None:
        """Place the camera at ``position`` looking along ``view_dir`` with ``view_up`` up.

        With no arguments, frame everything drawn so far (keeping the view direction).
        """
        if position is None and view_dir is None:
            if view_up is not None:
                self.camera.SetViewUp(*_vec(view_up, 3, "view_up"))
            self.ren.ResetCamera()
            return
        position = _vec(position if position is not None else self.camera.GetPosition(), 3, "position")
        view_dir = _vec(view_dir if view_dir is not None else
                        np.subtract(self.camera.GetFocalPoint(), self.camera.GetPosition()), 3, "view_dir")
        if not np.linalg.norm(view_dir) > 0:
            raise ValueError("view_dir must be a non-zero direction")
        self.camera.SetPosition(*position)
        self.camera.SetFocalPoint(*(position + view_dir))
        if view_up is not None:
            self.camera.SetViewUp(*_vec(view_up, 3, "view_up"))

    # ------------------------------------------------------------- helpers

    def _add(self, actor, add: bool = True):
        if add:
            self.ren.AddActor(actor)
            self.actors.append(actor)
        return actor

    @staticmethod
    def set_transformation(actor, tf: ArrayLike) -> None:
        """Place ``actor`` by a 4×4 homogeneous transform (world frame)."""
        from vtkmodules.vtkCommonTransforms import vtkTransform

        T = np.array(tf, dtype=float).reshape(4, 4)
        t = vtkTransform()
        t.SetMatrix(T.ravel().tolist())
        actor.SetUserTransform(t)

    @staticmethod
    def set_rgba(actor, rgb: Optional[ArrayLike], alpha: float = 1.0) -> None:
        """Colour (RGB in [0, 1]; ``None`` keeps it) and opacity of ``actor``."""
        if rgb is not None:
            actor.GetProperty().SetColor(*_vec(rgb, 3, "rgb"))
        a = float(np.asarray(alpha, dtype=float).ravel()[0])
        if not 0.0 <= a <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {a}")
        actor.GetProperty().SetOpacity(a)

    def _actor(self, source_or_polydata):
        v = self._vtk
        mapper = v.vtkPolyDataMapper()
        if hasattr(source_or_polydata, "GetOutputPort"):
            mapper.SetInputConnection(source_or_polydata.GetOutputPort())
        else:
            mapper.SetInputData(source_or_polydata)
        actor = v.vtkActor()
        actor.SetMapper(mapper)
        return actor

    def _polydata_from_triangles(self, V: np.ndarray, F: np.ndarray):
        v = self._vtk
        ns = v.numpy_support
        pts = v.vtkPoints()
        pts.SetData(ns.numpy_to_vtk(np.ascontiguousarray(V, dtype=float), deep=True))
        cells = v.vtkCellArray()
        offsets = np.arange(0, 3 * len(F) + 1, 3, dtype=np.int64)
        cells.SetData(ns.numpy_to_vtkIdTypeArray(offsets, deep=True),
                      ns.numpy_to_vtkIdTypeArray(np.ascontiguousarray(F, dtype=np.int64).ravel(), deep=True))
        pd = v.vtkPolyData()
        pd.SetPoints(pts)
        pd.SetPolys(cells)
        # Split normals at sharp edges so CAD meshes shade like they do in RViz.
        normals = v.vtkPolyDataNormals()
        normals.SetInputData(pd)
        normals.SetFeatureAngle(40.0)
        normals.SplittingOn()
        normals.ConsistencyOn()
        normals.Update()
        return normals.GetOutput()

    # --------------------------------------------------------- primitives

    def line(self, start: ArrayLike = (0.0, 0.0, 0.0), end: ArrayLike = (1.0, 0.0, 0.0),
             rgb: Optional[ArrayLike] = None, alpha: float = 1.0, linewidth: float = 1.0):
        """Draw a line segment from ``start`` to ``end`` (m); ``linewidth`` in pixels."""
        return self.polyline(np.column_stack([_vec(start, 3, "start"), _vec(end, 3, "end")]), rgb, alpha, linewidth)

    def polyline(self, points: ArrayLike, rgb: Optional[ArrayLike] = None, alpha: float = 1.0,
                 linewidth: float = 1.0, add: bool = True):
        """Draw a polyline through the columns of ``points`` (3×M, m)."""
        v = self._vtk
        P = np.array(points, dtype=float)
        if P.ndim != 2 or P.shape[0] != 3:
            raise ValueError(f"points must be 3×M, got shape {P.shape}")
        src = v.vtkPolyLineSource()
        src.SetNumberOfPoints(P.shape[1])
        for i in range(P.shape[1]):
            src.SetPoint(i, *P[:, i])
        actor = self._actor(src)
        actor.GetProperty().SetLineWidth(float(linewidth))
        actor.GetProperty().LightingOff()  # lines keep their colour from every side
        self.set_rgba(actor, rgb, alpha)
        return self._add(actor, add)

    def sphere(self, radius: float = 1.0, position: ArrayLike = (0.0, 0.0, 0.0), rgb: Optional[ArrayLike] = None,
               alpha: float = 1.0, theta_resolution: int = 20, phi_resolution: int = 20, add: bool = True):
        """Draw a sphere of ``radius`` (m) centred at ``position``."""
        v = self._vtk
        src = v.vtkSphereSource()
        src.SetRadius(float(np.asarray(radius, dtype=float).ravel()[0]))
        src.SetThetaResolution(int(theta_resolution))
        src.SetPhiResolution(int(phi_resolution))
        actor = self._actor(src)
        T = np.eye(4)
        T[:3, 3] = _vec(position, 3, "position")
        self.set_transformation(actor, T)
        self.set_rgba(actor, rgb, alpha)
        return self._add(actor, add)

    def sphere_traj(self, position_traj: ArrayLike, radius: float = 1.0, rgb: Optional[ArrayLike] = None,
                    theta_resolution: int = 20, phi_resolution: int = 20, alpha_spec: Optional[Dict] = None,
                    animate: bool = False, duration: float = 5.0) -> list:
        """Draw a sphere at each column of ``position_traj`` (3×N, m), or animate them over ``duration`` s."""
        P = np.array(position_traj, dtype=float)
        if P.ndim != 2 or P.shape[0] != 3:
            raise ValueError(f"position_traj must be 3×N, got shape {P.shape}")
        alphas = alphas_from_spec(alpha_spec, P.shape[1])
        actors = [self.sphere(radius, P[:, i], rgb, a, theta_resolution, phi_resolution) for i, a in enumerate(alphas)]
        if animate:
            self._animate([[a] for a in actors], duration)
        return actors

    def box(self, scale: ArrayLike = (1.0, 1.0, 1.0), rgb: Optional[ArrayLike] = None, alpha: float = 1.0,
            position: ArrayLike = (0.0, 0.0, 0.0), orientation: ArrayLike = (0.0, 0.0, 0.0),
            euler_seq: str = "xyz", euler_degrees: bool = False):
        """Draw a box of size ``scale`` = [L, W, H] (m) centred at ``position``."""
        return self._box(scale, rgb, alpha, _transform(position, orientation, euler_seq, euler_degrees))

    def _box(self, scale, rgb, alpha, T):
        v = self._vtk
        s = _vec(scale, 3, "scale")
        src = v.vtkCubeSource()
        src.SetBounds(-s[0] / 2, s[0] / 2, -s[1] / 2, s[1] / 2, -s[2] / 2, s[2] / 2)
        actor = self._actor(src)
        self.set_transformation(actor, T)
        self.set_rgba(actor, rgb, alpha)
        return self._add(actor)

    def _cylinder(self, radius, height, rgb, alpha, resolution, T):
        v = self._vtk
        src = v.vtkCylinderSource()
        src.SetRadius(float(radius))
        src.SetHeight(float(height))
        src.SetResolution(int(resolution))
        src.CappingOn()
        actor = self._actor(src)
        self.set_transformation(actor, T)
        self.set_rgba(actor, rgb, alpha)
        return self._add(actor)

    def cylinder(self, radius: float = 1.0, height: float = 1.0, rgb: Optional[ArrayLike] = None, alpha: float = 1.0,
                 resolution: int = 20, position: ArrayLike = (0.0, 0.0, 0.0), orientation: ArrayLike = (0.0, 0.0, 0.0),
                 euler_seq: str = "xyz", euler_degrees: bool = False):
        """Draw a cylinder with its axis along its frame's **y** axis (VTK's convention)."""
        return self._cylinder(radius, height, rgb, alpha, resolution,
                              _transform(position, orientation, euler_seq, euler_degrees))

    def cylinder_urdf(self, radius: float = 1.0, height: float = 1.0, rgb: Optional[ArrayLike] = None,
                      alpha: float = 1.0, resolution: int = 20, position: ArrayLike = (0.0, 0.0, 0.0),
                      orientation: ArrayLike = (0.0, 0.0, 0.0), euler_seq: str = "xyz", euler_degrees: bool = False):
        """Draw a cylinder with its axis along its frame's **z** axis (the URDF convention)."""
        T = _transform(position, orientation, euler_seq, euler_degrees)
        Rx = np.eye(4)
        Rx[1:3, 1:3] = [[0.0, -1.0], [1.0, 0.0]]  # +90° about x takes VTK's y axis to z
        return self._cylinder(radius, height, rgb, alpha, resolution, T @ Rx)

    def spheres(self, centers: ArrayLike, radii: ArrayLike, rgb: Optional[ArrayLike] = None, alpha: float = 1.0,
                resolution: int = 16, add: bool = True):
        """Draw many spheres as one actor (fast for thousands): centres are the columns of
        ``centers`` (3×M, m; an M×3 array with M ≠ 3 is read by rows), ``radii`` M values or one (m)."""
        v = self._vtk
        ns = v.numpy_support
        C = _points_rows(centers, "centers")
        r = np.asarray(radii, dtype=float).ravel()
        r = np.full(len(C), float(r[0])) if r.size == 1 else r
        if r.size != len(C):
            raise ValueError(f"radii needs {len(C)} entries (one per centre) or one, got {r.size}")
        if np.any(r < 0):
            raise ValueError(f"radii must be ≥ 0 (m), got {r.tolist()}")
        pd = v.vtkPolyData()
        pts = v.vtkPoints()
        pts.SetData(ns.numpy_to_vtk(np.ascontiguousarray(C), deep=True))
        pd.SetPoints(pts)
        scale = ns.numpy_to_vtk(np.ascontiguousarray(r), deep=True)
        scale.SetName("radius")
        pd.GetPointData().SetScalars(scale)
        src = v.vtkSphereSource()
        src.SetRadius(1.0)  # scaled by each point's radius
        src.SetThetaResolution(int(resolution))
        src.SetPhiResolution(int(resolution))
        glyphs = v.vtkGlyph3D()
        glyphs.SetSourceConnection(src.GetOutputPort())
        glyphs.SetInputData(pd)
        glyphs.SetScaleModeToScaleByScalar()
        glyphs.SetScaleFactor(1.0)
        glyphs.OrientOff()
        actor = self._actor(glyphs)
        actor.GetMapper().ScalarVisibilityOff()  # the radii scale the glyphs; they are not colours
        self.set_rgba(actor, rgb, alpha)
        return self._add(actor, add)

    def point_cloud(self, points: ArrayLike, rgb: Optional[ArrayLike] = None, alpha: float = 1.0,
                    point_size: float = 4.0, add: bool = True):
        """Draw points (columns of 3×M, m; an M×3 array with M ≠ 3 is read by rows) as round dots
        ``point_size`` pixels wide: one actor of vertices, fast for 10⁵ points."""
        v = self._vtk
        ns = v.numpy_support
        P = _points_rows(points, "points")
        pd = v.vtkPolyData()
        pts = v.vtkPoints()
        pts.SetData(ns.numpy_to_vtk(np.ascontiguousarray(P), deep=True))
        pd.SetPoints(pts)
        cells = v.vtkCellArray()
        cells.SetData(ns.numpy_to_vtkIdTypeArray(np.arange(len(P) + 1, dtype=np.int64), deep=True),
                      ns.numpy_to_vtkIdTypeArray(np.arange(len(P), dtype=np.int64), deep=True))
        pd.SetVerts(cells)
        actor = self._actor(pd)
        prop = actor.GetProperty()
        prop.SetPointSize(float(point_size))
        prop.RenderPointsAsSpheresOn()
        self.set_rgba(actor, rgb, alpha)
        return self._add(actor, add)

    def capsule(self, p0: ArrayLike, p1: ArrayLike, radius: float, rgb: Optional[ArrayLike] = None,
                alpha: float = 1.0, resolution: int = 24):
        """Draw the capsule of ``radius`` (m) around the segment ``p0``–``p1`` (world frame, m)."""
        from .plan import capsule_mesh

        V, F = capsule_mesh(_vec(p0, 3, "p0"), _vec(p1, 3, "p1"), float(radius), int(resolution),
                            max(3, int(resolution) // 4))
        actor = self._actor(self._polydata_from_triangles(V, F))
        self.set_rgba(actor, rgb, alpha)
        return self._add(actor)

    def plane(self, normal: ArrayLike = (0.0, 0.0, 1.0), offset: float = 0.0, center: ArrayLike = (0.0, 0.0, 0.0),
              size: float = 2.0, rgb: Optional[ArrayLike] = None, alpha: float = 1.0):
        """Draw a square patch ``size`` m wide of the plane ``normal·x = offset`` (world frame, m),
        centred at ``center`` projected on the plane."""
        from .plan import plane_patch

        n = _vec(normal, 3, "normal")
        if not np.linalg.norm(n) > 0:
            raise ValueError("normal must be a non-zero direction")
        V, F = plane_patch(n, float(offset), _vec(center, 3, "center"), float(size))
        actor = self._actor(self._polydata_from_triangles(V, F))
        # Drawn just behind lines in the same plane (a floor grid), which stay visible on it.
        actor.GetMapper().SetRelativeCoincidentTopologyPolygonOffsetParameters(2.0, 2.0)
        self.set_rgba(actor, rgb, alpha)
        return self._add(actor)

    def obstacle(self, shape, rgb: Optional[ArrayLike] = None, alpha: Optional[float] = None,
                 center: ArrayLike = (0.0, 0.0, 0.0), plane_size: float = 2.0, point_size: float = 4.0) -> list:
        """Draw an :mod:`optas.collision` obstacle with numbers (or its plan dict, see
        :data:`optas.visualize.plan.SHAPE_FIELDS`) in its kind's colour
        (:data:`~optas.visualize.plan.SHAPE_RGBA`) unless ``rgb``/``alpha`` are given.

        A plane is a square patch ``plane_size`` m wide centred at ``center`` projected on it; a point
        cloud is dots ``point_size`` pixels wide, and, for up to 5000 points of a radius of 5 mm or
        more, translucent balls of that radius too.
        """
        from .plan import SHAPE_RGBA, normalize_shape

        s = normalize_shape(shape)
        kind = s["kind"]
        rgb = SHAPE_RGBA[kind][:3] if rgb is None else rgb
        a = SHAPE_RGBA[kind][3] if alpha is None else float(alpha)
        if kind == "sphere":
            return [self.sphere(s["radius"], s["position"], rgb, a, theta_resolution=32, phi_resolution=32)]
        if kind == "box":
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = s["rotation"], s["position"]
            return [self._box(2.0 * np.asarray(s["half_extents"]), rgb, a, T)]
        if kind == "capsule":
            return [self.capsule(s["p0"], s["p1"], s["radius"], rgb, a)]
        if kind == "plane":
            return [self.plane(s["normal"], s["offset"], center, plane_size, rgb, a)]
        P = np.asarray(s["points"], dtype=float).reshape(-1, 3)
        actors = [self.point_cloud(P.T, rgb, a, point_size)]
        if s["radius"] >= 0.005 and 0 < len(P) <= 5000:
            actors.append(self.spheres(P.T, s["radius"], rgb, 0.35 * a, resolution=10))
        return actors

    def collision_balls(self, robot_model, q: Optional[ArrayLike] = None, balls=None,
                        rgb: Optional[ArrayLike] = None, alpha: Optional[float] = None, resolution: int = 16):
        """Draw the robot's fitted collision balls at configuration ``q`` (default zeros), one actor.

        ``balls``: a :class:`~optas.collision.RobotGeometry` (default: ``robot_geometry(robot_model)``)
        or ``{link: n×4 [x, y, z, r]}`` in the link frames (m). Colour
        :data:`~optas.visualize.plan.BALL_RGBA` unless ``rgb``/``alpha`` are given.
        """
        from .plan import BALL_RGBA, balls_in_world, normalize_balls

        if balls is None:
            from ..collision import robot_geometry

            balls = robot_geometry(robot_model)
        b = normalize_balls(balls)
        check_links(robot_model, list(b), "ball link (not a link of the robot)")
        q = np.zeros(robot_model.ndof) if q is None else np.array(q, dtype=float).ravel()
        poses = link_poser(robot_model, [link for link in robot_model.link_names if link in b])(q)
        W = balls_in_world(b, poses)
        return self.spheres(W[:, :3].T, W[:, 3], BALL_RGBA[:3] if rgb is None else rgb,
                            BALL_RGBA[3] if alpha is None else float(alpha), resolution)

    def text(self, msg: str = "Hello, world!", position: ArrayLike = (0.0, 0.0, 0.0),
             scale: ArrayLike = (1.0, 1.0, 1.0), rgb: Optional[ArrayLike] = None, alpha: float = 1.0):
        """Draw ``msg`` at ``position`` (m), always facing the camera; ``scale`` is the glyph size (m)."""
        v = self._vtk
        src = v.vtkVectorText()
        src.SetText(str(msg))
        mapper = v.vtkPolyDataMapper()
        mapper.SetInputConnection(src.GetOutputPort())
        follower = v.vtkFollower()
        follower.SetMapper(mapper)
        follower.SetPosition(*_vec(position, 3, "position"))
        s = _vec(scale)
        follower.SetScale(*(np.repeat(s, 3) if s.size == 1 else s[:3]))
        follower.SetCamera(self.camera)
        follower.GetProperty().LightingOff()
        self.set_rgba(follower, rgb, alpha)
        return self._add(follower)

    def link(self, T: Optional[ArrayLike] = None, axis_scale: float = 0.1, axis_linewidth: float = 1.0,
             center_radius: float = 0.01, center_rgb: Optional[ArrayLike] = None, center_alpha: float = 1.0,
             center_theta_resolution: int = 20, center_phi_resolution: int = 20, axis_alpha: float = 1.0) -> list:
        """Draw a coordinate frame (x red, y green, z blue, ``axis_scale`` m long) at the 4×4 pose ``T``."""
        T = np.eye(4) if T is None else np.array(T, dtype=float).reshape(4, 4)
        p = T[:3, 3]
        actors = [self.line(p, p + axis_scale * T[:3, i], rgb=rgb, alpha=axis_alpha, linewidth=axis_linewidth)
                  for i, rgb in enumerate(([1, 0, 0], [0, 1, 0], [0, 0, 1]))]
        actors.append(self.sphere(center_radius, p, center_rgb, center_alpha, center_theta_resolution,
                                  center_phi_resolution))
        return actors

    def grid_floor(self, num_cells: int = 10, rgb: Optional[ArrayLike] = None, alpha: float = 1.0,
                   linewidth: float = 3.0, inner_rgb: Optional[ArrayLike] = None, inner_alpha: Optional[float] = None,
                   inner_linewidth: float = 1.0, stride: float = 1.0, euler: ArrayLike = (0, 0, 0),
                   euler_seq: str = "xyz", euler_degrees: bool = True) -> list:
        """Draw a square grid of ``num_cells``×``num_cells`` cells of ``stride`` m, centred on the origin,
        with thinner lines halfway between the main ones; ``euler`` tilts its plane."""
        n = int(np.asarray(num_cells).ravel()[0])
        if n <= 0 or n % 2:
            raise ValueError(f"num_cells must be a positive even number, got {n}")
        stride = float(np.asarray(stride, dtype=float).ravel()[0])
        R = _rotation(euler, euler_seq, euler_degrees)
        half = 0.5 * n * stride
        inner_rgb = rgb if inner_rgb is None else inner_rgb
        inner_alpha = alpha if inner_alpha is None else inner_alpha

        def seg(a, b, *style):
            return self.line(R @ np.array(a), R @ np.array(b), *style)

        actors = []
        for i in range(n):
            c = -half + (i + 0.5) * stride
            actors.append(seg([c, -half, 0], [c, half, 0], inner_rgb, inner_alpha, inner_linewidth))
            actors.append(seg([-half, c, 0], [half, c, 0], inner_rgb, inner_alpha, inner_linewidth))
        for i in range(n + 1):
            c = -half + i * stride
            actors.append(seg([c, -half, 0], [c, half, 0], rgb, alpha, linewidth))
            actors.append(seg([-half, c, 0], [half, c, 0], rgb, alpha, linewidth))
        return actors

    # -------------------------------------------------------------- meshes

    def _mesh_file_actors(self, filename: str, scale, rgb, alpha, T) -> list:
        from .urdf_visuals import load_mesh_file

        if not os.path.isfile(filename):
            raise FileNotFoundError(f"mesh file {filename!r} does not exist")
        s = np.ones(3) if scale is None else _vec(scale)
        s = np.repeat(s, 3) if s.size == 1 else s
        actors = []
        for i, (V, F, file_rgba) in enumerate(load_mesh_file(os.path.abspath(filename))):
            key = (os.path.abspath(filename), i, tuple(s))
            if key not in self._polydata:
                self._polydata[key] = self._polydata_from_triangles(V * s, F)
            actor = self._actor(self._polydata[key])
            self.set_transformation(actor, T)
            color = rgb if rgb is not None else (file_rgba[:3] if file_rgba is not None else None)
            self.set_rgba(actor, color, alpha)
            actors.append(self._add(actor))
        return actors

    def obj(self, obj_filename: str, png_texture_filename: Optional[str] = None,
            position: ArrayLike = (0.0, 0.0, 0.0), orientation: ArrayLike = (0.0, 0.0, 0.0),
            euler_seq: str = "xyz", euler_degrees: bool = False):
        """Draw a Wavefront ``.obj`` mesh, optionally textured by a PNG image."""
        v = self._vtk
        if not os.path.isfile(obj_filename):
            raise FileNotFoundError(f"OBJ file {obj_filename!r} does not exist")
        T = _transform(position, orientation, euler_seq, euler_degrees)
        if png_texture_filename is None:
            actors = self._mesh_file_actors(obj_filename, None, None, 1.0, T)
            return actors[0] if len(actors) == 1 else actors
        if not os.path.isfile(png_texture_filename):
            raise FileNotFoundError(f"texture file {png_texture_filename!r} does not exist")
        reader = v.vtkOBJReader()
        reader.SetFileName(obj_filename)
        actor = self._actor(reader)
        image = v.vtkPNGReader()
        image.SetFileName(png_texture_filename)
        texture = v.vtkTexture()
        texture.SetInputConnection(image.GetOutputPort())
        texture.InterpolateOn()
        actor.SetTexture(texture)
        self.set_transformation(actor, T)
        return self._add(actor)

    def stl(self, filename: str, scale: Optional[ArrayLike] = None, rgb: Optional[ArrayLike] = None,
            alpha: float = 1.0, position: ArrayLike = (0.0, 0.0, 0.0), orientation: ArrayLike = (0.0, 0.0, 0.0),
            euler_seq: str = "xyz", euler_degrees: bool = False):
        """Draw an STL mesh scaled by ``scale`` (per axis) at the given pose."""
        actors = self._mesh_file_actors(filename, scale, rgb, alpha,
                                        _transform(position, orientation, euler_seq, euler_degrees))
        return actors[0] if len(actors) == 1 else actors

    def mesh(self, filename: str, scale: Optional[ArrayLike] = None, rgb: Optional[ArrayLike] = None,
             alpha: float = 1.0, T: Optional[ArrayLike] = None) -> list:
        """Draw any mesh file trimesh reads (STL, OBJ, DAE, PLY, glTF, ...) at the 4×4 pose ``T``;
        colours from the file unless ``rgb`` is given."""
        return self._mesh_file_actors(filename, scale, rgb, alpha, np.eye(4) if T is None else np.asarray(T))

    # --------------------------------------------------------------- robots

    def _robot_parts(self, robot_model, links: Optional[Sequence[str]]) -> List[VisualPart]:
        cache = self.__dict__.setdefault("_parts_cache", {})
        key = (id(robot_model), tuple(robot_model.link_names), None if links is None else tuple(links))
        if key not in cache:
            cache[key] = (robot_model, robot_visual_parts(robot_model, links))  # keep the model alive
        parts: List[VisualPart] = cache[key][1]
        return parts

    def _part_actor(self, part: VisualPart, T_world_link: np.ndarray, alpha: float, rgb=None):
        key = part.key or (id(part),)
        if key not in self._polydata:
            self._polydata[key] = self._polydata_from_triangles(part.vertices, part.faces)
        actor = self._actor(self._polydata[key])
        self.set_transformation(actor, T_world_link @ part.T_link_visual)
        prop = actor.GetProperty()
        prop.SetColor(*(part.rgba[:3] if rgb is None else _vec(rgb, 3, "rgb")))
        prop.SetOpacity(float(alpha) * float(part.rgba[3]))
        prop.SetAmbient(0.25)
        prop.SetDiffuse(0.8)
        prop.SetSpecular(0.15)
        prop.SetSpecularPower(20.0)
        return actor

    def robot(self, robot_model, q: Optional[ArrayLike] = None, alpha: float = 1.0,
              show_links: Union[bool, Sequence[str]] = False, link_axis_scale: float = 0.2,
              link_axis_linewidth: float = 1.0, link_center_radius: float = 0.01,
              link_center_rgb: Optional[ArrayLike] = None, link_center_alpha: Optional[float] = None,
              display_link_names: Union[bool, Sequence[str]] = False,
              link_names_scale: ArrayLike = (0.005, 0.005, 0.005),
              link_names_rgb: ArrayLike = (1, 1, 1), link_names_alpha: float = 1.0,
              links: Optional[Sequence[str]] = None, rgb: Optional[ArrayLike] = None) -> list:
        """Draw ``robot_model`` (a :class:`~optas.models.RobotModel`) at configuration ``q`` (default zeros).

        Every URDF visual is drawn: STL/OBJ/DAE/... meshes, boxes, cylinders and spheres, at
        their origins and scales, in their material colours. ``show_links`` draws link frames
        (``True`` for all, or a list of link names); ``display_link_names`` labels them;
        ``links`` limits the drawing to those links; ``rgb`` overrides every colour.
        A missing mesh file is a :class:`~optas.visualize.MeshNotFoundWarning`.
        """
        return self._robot(robot_model, q, alpha, show_links, link_axis_scale, link_axis_linewidth,
                           link_center_radius, link_center_rgb, link_center_alpha, display_link_names,
                           link_names_scale, link_names_rgb, link_names_alpha, links, rgb)

    def _robot(self, robot_model, q, alpha, show_links, link_axis_scale, link_axis_linewidth, link_center_radius,
               link_center_rgb, link_center_alpha, display_link_names, link_names_scale, link_names_rgb,
               link_names_alpha, links, rgb, add: bool = True) -> list:
        all_links = robot_model.link_names
        frame_links = _link_selection(robot_model, show_links, "show_links link")
        label_links = _link_selection(robot_model, display_link_names, "display_link_names link")
        if links is not None:
            check_links(robot_model, links, "link")
        parts = self._robot_parts(robot_model, links)
        needed = list(dict.fromkeys([p.link for p in parts] + frame_links + label_links))
        q = np.zeros(robot_model.ndof) if q is None else np.array(q, dtype=float).ravel()
        poses = link_poser(robot_model, [link for link in all_links if link in set(needed)])(q)
        actors = [self._add(self._part_actor(p, poses[p.link], alpha, rgb), add) for p in parts]
        center_alpha = alpha if link_center_alpha is None else link_center_alpha
        for name in frame_links:
            actors += self.link(poses[name], link_axis_scale, link_axis_linewidth, link_center_radius,
                                link_center_rgb, center_alpha, axis_alpha=alpha)
        for name in label_links:
            actors.append(self.text(name, poses[name][:3, 3], link_names_scale, link_names_rgb, link_names_alpha))
        return actors

    def robot_traj(self, robot_model, Q: ArrayLike, alpha_spec: Optional[Dict] = None,
                   show_links: Union[bool, Sequence[str]] = False, link_axis_scale: float = 0.2,
                   link_axis_linewidth: float = 1.0, link_center_rgb: Optional[ArrayLike] = None,
                   link_center_alpha: Optional[float] = None, link_center_radius: float = 0.01,
                   display_link_names: Union[bool, Sequence[str]] = False,
                   link_names_scale: ArrayLike = (0.01, 0.01, 0.01), link_names_rgb: ArrayLike = (1, 1, 1),
                   link_names_alpha: float = 1.0, animate: bool = False, duration: float = 5.0,
                   links: Optional[Sequence[str]] = None, trace_link: Optional[str] = None,
                   trace_rgb: ArrayLike = (1.0, 1.0, 0.0), trace_linewidth: float = 3.0) -> list:
        """Draw ``robot_model`` at every column of ``Q`` (ndof×N), faded by ``alpha_spec``
        (see :func:`alphas_from_spec`), or animate it over ``duration`` seconds.

        ``trace_link`` also draws the path of that link's origin. ``save()`` of an animation
        writes its last frame.
        """
        Qa = np.array(Q, dtype=float)
        if Qa.ndim == 1:
            Qa = Qa.reshape(-1, 1)
        if Qa.shape[0] != robot_model.ndof:
            from ..exceptions import ShapeError

            hint = " — transpose it" if Qa.shape[1] == robot_model.ndof else ""
            raise ShapeError(f"Q must be ndof×N with ndof={robot_model.ndof} rows, got shape {Qa.shape}{hint}")
        # Check names before drawing anything, so a typo fails fast with the closest names.
        _link_selection(robot_model, show_links, "show_links link")
        _link_selection(robot_model, display_link_names, "display_link_names link")
        if links is not None:
            check_links(robot_model, links, "link")
        if trace_link is not None:
            check_links(robot_model, [trace_link], "trace_link link")
        alphas = alphas_from_spec(alpha_spec, Qa.shape[1])
        frames, actors = [], []
        for i, a in enumerate(alphas):
            frame = self._robot(robot_model, Qa[:, i], a, show_links, link_axis_scale, link_axis_linewidth,
                                link_center_radius, link_center_rgb, link_center_alpha, display_link_names,
                                link_names_scale, link_names_rgb, link_names_alpha, links, None)
            frames.append(frame)
            actors += frame
        if trace_link is not None:
            poser = link_poser(robot_model, [trace_link])
            P = np.column_stack([poser(Qa[:, i])[trace_link][:3, 3] for i in range(Qa.shape[1])])
            actors.append(self.polyline(P, trace_rgb, 1.0, trace_linewidth))
        if animate:
            self._animate(frames, duration)
        return actors

    def _animate(self, frames: List[list], duration: float) -> None:
        anim = _Animation(frames, float(np.asarray(duration, dtype=float).ravel()[0]))
        anim.show(len(frames) - 1)  # until started, and in save(): the last frame
        self.animate_callbacks.append(anim)

    # --------------------------------------------------------------- output

    def screenshot(self) -> np.ndarray:
        """Render and return the image as an H×W×3 uint8 array (top row first)."""
        v = self._vtk
        self.renWin.Render()
        grab = v.vtkWindowToImageFilter()
        grab.SetInput(self.renWin)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        grab.Update()
        img = grab.GetOutput()
        w, h, _ = img.GetDimensions()
        a = v.numpy_support.vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)
        return np.ascontiguousarray(a[::-1, :, :3])

    def save(self, file_name: str) -> str:
        """Render the scene to a PNG file (``.png`` added if missing) and return its path.

        Works off screen and returns at once (it never starts the interactive loop).
        An animation is saved at its last frame.
        """
        v = self._vtk
        if not str(file_name).lower().endswith(".png"):
            file_name = f"{file_name}.png"
        d = os.path.dirname(os.path.abspath(file_name))
        if not os.path.isdir(d):
            raise FileNotFoundError(f"cannot save {file_name!r}: folder {d!r} does not exist")
        self.renWin.Render()
        grab = v.vtkWindowToImageFilter()
        grab.SetInput(self.renWin)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        writer = v.vtkPNGWriter()
        writer.SetFileName(str(file_name))
        writer.SetInputConnection(grab.GetOutputPort())
        writer.Write()
        return str(file_name)

    def start(self) -> None:
        """Open the interactive window (mouse: rotate, pan, zoom) and run until it is closed.

        Without a display there is no window: this warns and returns (use :meth:`save`).
        """
        if self.offscreen:
            warnings.warn("Visualizer.start(): no display here (off-screen rendering); nothing to show — "
                          "use save('view.png'), or optas.visualize.serve(...) for a browser view", stacklevel=2)
            self.renWin.Render()
            return
        v = self._vtk
        self.iren = v.vtkRenderWindowInteractor()
        self.iren.SetRenderWindow(self.renWin)
        self.iren.SetInteractorStyle(v.vtkInteractorStyleTrackballCamera())
        self.iren.Initialize()
        timers = {}  # VTK timer id -> what to do when it fires
        for anim in self.animate_callbacks:
            dt_ms = max(1, int(round(1e3 * anim.duration / max(1, len(anim.frames) - 1))))
            anim.show(0)
            timers[self.iren.CreateRepeatingTimer(dt_ms)] = lambda anim=anim: anim.show(anim.step + 1)
        if self.quit_after_delay is not None:
            if not float(self.quit_after_delay) > 0:
                raise ValueError(f"quit_after_delay must be positive (s), got {self.quit_after_delay}")
            timers[self.iren.CreateOneShotTimer(int(1e3 * float(self.quit_after_delay)))] = self.close

        def on_timer(obj, _event):
            action = timers.get(obj.GetTimerEventId())
            if action is not None:
                action()
                if action is not self.close:
                    self.renWin.Render()

        self.iren.AddObserver("TimerEvent", on_timer)
        self.renWin.Render()
        self.iren.Start()

    def close(self, *_args) -> None:
        """Close the window (and end :meth:`start`)."""
        self.renWin.Finalize()
        if self.iren is not None:
            self.iren.TerminateApp()


def _link_selection(robot_model, selection, what: str) -> List[str]:
    if selection is True:
        return list(robot_model.link_names)
    if not selection:
        return []
    names = [selection] if isinstance(selection, str) else list(selection)
    check_links(robot_model, names, what)
    return names
