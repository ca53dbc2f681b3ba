"""Robot visual geometry from a URDF: meshes (STL, OBJ, DAE, ...) and primitives as triangles.

Both the VTK view and the browser view draw the same :class:`VisualPart` list, so a
robot looks the same in a PNG and in the browser. Every part is a triangle mesh in
its *visual frame*; ``T_link_visual`` places it in the frame of its link, and
:class:`LinkPoser` gives every link's pose in the robot's root frame (metres).

Colours follow what RViz does: the URDF ``<material>`` colour when the visual has one
(inline or by name), else the colour stored in the mesh file (DAE/OBJ materials),
else :data:`DEFAULT_RGBA`. Mesh paths may be ``package://pkg/...``, ``file://...``,
absolute, or relative to the URDF file; ``package://`` is resolved through
``ROS_PACKAGE_PATH``, ``AMENT_PREFIX_PATH``/``CMAKE_PREFIX_PATH``, the ``share``
directories of installed Python packages (e.g. ``example-robot-data``'s
``cmeel.prefix/share``) and the folders above the URDF file.
"""

from __future__ import annotations

import functools
import warnings
import weakref
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple, cast

import numpy as np

from ..models.mesh_files import package_dirs, resolve_mesh_filename  # noqa: F401  (re-exported)

#: Colour (RGBA in [0, 1]) of a visual with no URDF material and no colour in its file.
RGBA = Tuple[float, float, float, float]
DEFAULT_RGBA = (0.75, 0.75, 0.78, 1.0)


class MeshNotFoundWarning(UserWarning):
    """A URDF visual's mesh file could not be found or read; the rest of the robot is drawn."""


@dataclass
class VisualPart:
    """One coloured triangle mesh of a link.

    Attributes:
        link: name of the URDF link.
        T_link_visual: 4×4 pose of the visual frame in the link frame.
        vertices: n×3 vertex positions in the visual frame (metres, mesh scale applied).
        faces: m×3 vertex indices.
        rgba: colour, each channel in [0, 1].
        source: the mesh file or the primitive (``"box"``, ``"cylinder"``, ``"sphere"``).
    """

    link: str
    T_link_visual: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    rgba: Tuple[float, float, float, float]
    source: str
    key: Tuple = field(default=(), repr=False)  # identifies the geometry, for caches


# ----------------------------------------------------------------- small maths


def rpy_to_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw (rad, fixed axes x, y, z) as a 3×3 rotation: Rz(y) Ry(p) Rx(r)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def origin_to_matrix(origin) -> np.ndarray:
    """4×4 transform of a urdf_parser_py ``Pose`` (``None`` is the identity)."""
    T = np.eye(4)
    if origin is not None:
        T[:3, :3] = rpy_to_matrix(origin.rpy or (0, 0, 0))
        T[:3, 3] = origin.xyz or (0, 0, 0)
    return T


def matrix_to_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a 3×3 rotation matrix."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=float)[:3, :3]).as_quat()
    return np.array([w, x, y, z])


# ----------------------------------------------------------- mesh file paths


# -------------------------------------------------------------- mesh loading


def _rgba(values: Any) -> RGBA:
    """The four floats of a colour given as r, g, b, a values."""
    return cast(RGBA, tuple(float(c) for c in values))


def _visual_rgba(visual) -> Optional[RGBA]:
    """The colour trimesh stored with a sub-mesh (material or per-face colours), or ``None``."""
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        mat = getattr(visual, "material", None)
        if mat is None:
            return None
        color = getattr(mat, "baseColorFactor", None)
        if color is None:
            color = getattr(mat, "diffuse", None)
        image = getattr(mat, "image", None) or getattr(mat, "baseColorTexture", None)
        if image is not None:
            # A textured mesh: its mean texel colour, tinted by the material colour.
            try:
                mean = np.asarray(image.convert("RGBA")).reshape(-1, 4).mean(axis=0) / 255.0
                tint = np.asarray(color, dtype=float) / 255.0 if color is not None else np.ones(4)
                return _rgba(np.clip(mean * tint, 0, 1))
            except Exception:  # an unreadable texture is not worth failing the draw
                pass
        if color is None:
            return None
        c = np.asarray(color, dtype=float).ravel()
        c = c / 255.0 if c.max() > 1.0 or c.dtype.kind in "ui" else c
        if c.size == 3:
            c = np.append(c, 1.0)
        return _rgba(c[:4])
    if kind in ("face", "vertex"):
        colors = visual.face_colors if kind == "face" else visual.vertex_colors
        return _rgba(np.asarray(colors, dtype=float).mean(axis=0) / 255.0)
    return None


@functools.lru_cache(maxsize=256)
def load_mesh_file(path: str) -> Tuple[Tuple[np.ndarray, np.ndarray, Optional[Tuple[float, ...]]], ...]:
    """Triangle meshes of a mesh file, in the file's frame (its node transforms applied).

    Returns a tuple of ``(vertices n×3, faces m×3, rgba or None)``, one per sub-mesh.
    Cached: a trajectory of a robot reads every file once.
    """
    import trimesh

    loaded = cast(trimesh.Scene, trimesh.load(path, force="scene", process=False))  # force="scene": a Scene
    parts = []
    for node in loaded.graph.nodes_geometry:
        T, geom_name = loaded.graph[node]
        geom = loaded.geometry[geom_name]
        if not hasattr(geom, "faces") or len(getattr(geom, "faces", ())) == 0:
            continue  # point clouds and paths in a mesh file are not drawn
        V = np.asarray(geom.vertices, dtype=float) @ T[:3, :3].T + T[:3, 3]
        parts.append((V, np.asarray(geom.faces, dtype=np.int64), _visual_rgba(geom.visual)))
    if not parts:
        raise ValueError("no triangles in the file")
    return tuple(parts)


@functools.lru_cache(maxsize=64)
def primitive_mesh(kind: str, dims: Tuple[float, ...]) -> Tuple[np.ndarray, np.ndarray]:
    """Triangles of a URDF primitive centred on its frame: box (x, y, z sizes),
    cylinder (radius, length; axis z, as in URDF), sphere (radius). Metres."""
    import trimesh

    if kind == "box":
        m = trimesh.creation.box(extents=dims)
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=dims[0], height=dims[1], sections=32)
    elif kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3, radius=dims[0])
    else:
        raise ValueError(f"unknown primitive {kind!r}; expected 'box', 'cylinder' or 'sphere'")
    return np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64)


def _material_rgba(urdf, material) -> Optional[RGBA]:
    if material is None:
        return None
    color = getattr(material, "color", None)
    if color is not None and color.rgba is not None:
        return _rgba(color.rgba)
    name = getattr(material, "name", None)
    if name:
        for m in getattr(urdf, "materials", None) or []:
            if m.name == name and getattr(m, "color", None) is not None and m.color.rgba is not None:
                return _rgba(m.color.rgba)
    return None


def robot_visual_parts(robot, links: Optional[Sequence[str]] = None) -> List[VisualPart]:
    """Every visual of ``robot`` (a :class:`~optas.models.RobotModel`) as triangle meshes.

    A missing or unreadable mesh file is a :class:`MeshNotFoundWarning` naming the file
    and the link; the other visuals are still returned.
    """
    urdf = robot.get_urdf()
    dirname = robot.get_urdf_dirname()
    wanted = None if links is None else set(links)
    parts: List[VisualPart] = []
    for link in urdf.links:
        if wanted is not None and link.name not in wanted:
            continue
        visuals = list(getattr(link, "visuals", None) or ([link.visual] if getattr(link, "visual", None) else []))
        for visual in visuals:
            if visual is None or visual.geometry is None:
                continue
            geometry = visual.geometry
            T = origin_to_matrix(visual.origin)
            urdf_rgba = _material_rgba(urdf, visual.material)
            kind = type(geometry).__name__.lower()
            if kind == "mesh":
                path, tried = resolve_mesh_filename(geometry.filename, dirname)
                if path is None:
                    warnings.warn(
                        f"link {link.name!r}: mesh file {geometry.filename!r} not found "
                        f"(looked in: {', '.join(tried)}); drawing the rest of the robot",
                        MeshNotFoundWarning,
                        stacklevel=2,
                    )
                    continue
                try:
                    sub = load_mesh_file(path)
                except Exception as e:  # trimesh raises many types for bad files
                    warnings.warn(
                        f"link {link.name!r}: cannot read mesh file {path!r} ({type(e).__name__}: {e}); "
                        "drawing the rest of the robot",
                        MeshNotFoundWarning,
                        stacklevel=2,
                    )
                    continue
                scale = np.asarray(geometry.scale if geometry.scale is not None else (1.0, 1.0, 1.0), dtype=float)
                if scale.size == 1:
                    scale = np.repeat(scale, 3)
                for i, (V, F, file_rgba) in enumerate(sub):
                    rgba = urdf_rgba or file_rgba or DEFAULT_RGBA
                    parts.append(VisualPart(link.name, T, V * scale, F, cast(RGBA, tuple(rgba)), path,
                                            (path, i, tuple(scale))))
            elif kind in ("box", "cylinder", "sphere"):
                if kind == "box":
                    dims = tuple(float(s) for s in geometry.size)
                elif kind == "cylinder":
                    dims = (float(geometry.radius), float(geometry.length))
                else:
                    dims = (float(geometry.radius),)
                V, F = primitive_mesh(kind, dims)
                parts.append(VisualPart(link.name, T, V, F, cast(RGBA, tuple(urdf_rgba or DEFAULT_RGBA)), kind,
                                        (kind, dims)))
            else:
                warnings.warn(f"link {link.name!r}: visual geometry {type(geometry).__name__} is not drawn",
                              MeshNotFoundWarning, stacklevel=2)
    return parts


# ------------------------------------------------------------- link poses


class LinkPoser:
    """Poses of a robot's links in its root frame, from one CasADi function built once.

    Call ``poser(q)`` with ``q`` of length ``robot.ndof`` to get ``{link: 4×4 ndarray}``.
    """

    def __init__(self, robot, links: Sequence[str]):
        import casadi as cs

        self.robot = robot
        self.links = list(dict.fromkeys(links))
        q = cs.SX.sym("q", robot.ndof)
        Ts = [robot.get_global_link_transform(link, q) for link in self.links]
        self._f = cs.Function("visual_link_poses", [q], [cs.horzcat(*Ts) if Ts else cs.DM(4, 0)])

    def __call__(self, q) -> Dict[str, np.ndarray]:
        q = np.asarray(q, dtype=float).ravel()
        if q.size != self.robot.ndof:
            from ..exceptions import ShapeError

            raise ShapeError(
                f"a configuration of robot {self.robot.get_name()!r} has ndof={self.robot.ndof} entries "
                f"(joints {self.robot.actuated_joint_names}), got {q.size}"
            )
        M = np.array(self._f(q))
        return {link: M[:, 4 * i: 4 * i + 4] for i, link in enumerate(self.links)}


_POSERS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def link_poser(robot, links: Sequence[str]) -> LinkPoser:
    """A cached :class:`LinkPoser` for ``robot`` and ``links`` (rebuilt if the robot changed)."""
    key = (tuple(links), robot.ndof, tuple(robot.link_names))
    per_robot = _POSERS.setdefault(robot, {})
    if key not in per_robot:
        per_robot[key] = LinkPoser(robot, links)
    poser: LinkPoser = per_robot[key]
    return poser


def check_links(robot, names: Sequence[str], what: str = "link") -> None:
    """Raise :class:`~optas.exceptions.UnknownNameError` for a name that is not a link of ``robot``."""
    from ..exceptions import unknown_name

    valid = robot.link_names
    for n in names:
        if n not in valid:
            raise unknown_name(what, n, valid)
