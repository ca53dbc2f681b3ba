"""Plan files: a solved joint trajectory with its obstacles and target paths.

A plan is stored as ``.npz`` (NumPy) or ``.json`` with these keys:

``format``       ``"optas-plan-1"``
``joint_names``  the ``ndof`` actuated joint names, the row order of ``Q``
``t``            ``N`` times in seconds, increasing
``Q``            ``ndof×N`` joint positions (rad or m), one column per time
``obstacles``    optional ``K×4`` spheres ``[x, y, z, radius]`` in the robot's root frame (m)
``paths``        optional named target paths, each ``3×M`` points (m, root frame);
                 in ``.npz`` stored as ``path_names`` plus ``path_0``, ``path_1``, ...
``urdf``         optional path of the robot description the plan was made for
``shapes``       optional obstacles of :mod:`optas.collision` as plain dicts (root frame, m), see
                 :data:`SHAPE_FIELDS`; in ``.npz`` one JSON text, a cloud's points stored apart as
                 ``shape_points_<i>`` (``i``: the shape's index)
``balls``        optional fitted collision balls of the robot, ``{link: n×4 [x, y, z, r]}`` in each
                 **link's** frame (m); in ``.npz`` stored as ``ball_links`` plus ``balls_0``, ...

A shape dict (numbers only, lists of floats)::

    {"kind": "sphere",  "name": ..., "position": [3], "radius": r}
    {"kind": "box",     "name": ..., "position": [3], "half_extents": [3], "rotation": 3×3}
    {"kind": "capsule", "name": ..., "p0": [3], "p1": [3], "radius": r}
    {"kind": "plane",   "name": ..., "normal": [3], "offset": d}     # the half-space n·x ≤ d
    {"kind": "points",  "name": ..., "points": n×3, "radius": r}

Files without ``shapes`` or ``balls`` (written before they existed) load with none.

Only NumPy is needed here, so ``import optas.visualize`` stays light (an optas.collision obstacle is
recognised by its attributes, not by importing the module).
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

FORMAT = "optas-plan-1"
#: a point or direction: 3 numbers (list, tuple or array)
Vec3 = Union[Sequence[float], np.ndarray]


def _array(x, what: str) -> np.ndarray:
    try:
        return np.array(x, dtype=float)  # casadi.DM converts through __array__
    except Exception as e:
        raise TypeError(f"{what} must be array-like (list, NumPy array or casadi.DM), "
                        f"got {type(x).__name__}: {e}") from None


def normalize_obstacles(obstacles) -> np.ndarray:
    """Spheres as a ``K×4`` array ``[x, y, z, radius]`` (m).

    Accepts ``None``, a ``K×4`` array, or a list of ``(position, radius)`` pairs or of
    dicts with ``position`` and ``radius``.
    """
    if obstacles is None:
        return np.zeros((0, 4))
    if isinstance(obstacles, np.ndarray) or hasattr(obstacles, "__array__"):
        a = _array(obstacles, "obstacles")
        if a.size % 4 or (a.ndim == 2 and a.shape[1] != 4):
            raise ValueError(f"obstacles as an array must be K×4 [x, y, z, radius], got shape {a.shape}")
        a = a.reshape(-1, 4)
    else:
        rows = []
        for i, ob in enumerate(obstacles):
            if isinstance(ob, Mapping):
                if "position" not in ob or "radius" not in ob:
                    raise ValueError(f"obstacle {i}: a dict needs 'position' and 'radius', got keys {sorted(ob)}")
                p, r = ob["position"], ob["radius"]
            else:
                try:
                    row = np.asarray(ob, dtype=float).ravel()
                except (TypeError, ValueError):
                    row = None  # a ragged (position, radius) pair
                if row is not None and row.size == 4:
                    p, r = row[:3], row[3]
                else:
                    try:
                        p, r = ob
                    except (TypeError, ValueError):
                        raise ValueError(
                            f"obstacle {i}: expected (position, radius), a dict or [x, y, z, r], got {ob!r}") from None
            p = _array(p, f"obstacle {i} position").ravel()
            if p.size != 3:
                raise ValueError(f"obstacle {i}: position needs 3 entries (x, y, z in m), got {p.size}")
            rows.append([*p, float(np.asarray(r, dtype=float).ravel()[0])])
        a = np.array(rows, dtype=float).reshape(-1, 4)
    if np.any(a[:, 3] <= 0):
        raise ValueError(f"obstacle radii must be positive, got {a[:, 3].tolist()}")
    return a


def normalize_paths(paths) -> Dict[str, np.ndarray]:
    """Named target paths as ``{name: 3×M}`` (m). A single array is named ``"path"``."""
    if paths is None:
        return {}
    if not isinstance(paths, Mapping):
        if isinstance(paths, (list, tuple)) and paths and np.ndim(paths[0]) == 2:
            paths = {f"path_{i}": p for i, p in enumerate(paths)}
        else:
            paths = {"path": paths}
    out = {}
    for name, p in paths.items():
        a = _array(p, f"path {name!r}")
        if a.ndim == 1 and a.size == 3:
            a = a.reshape(3, 1)
        if a.ndim != 2 or 3 not in a.shape:
            raise ValueError(f"path {name!r} must be 3×M points (m), got shape {a.shape}")
        out[str(name)] = a if a.shape[0] == 3 else a.T
    return out


# ------------------------------------------------------------------ shapes (optas.collision obstacles)

#: every shape kind's numeric fields and their shapes (``-1``: any number of rows); lengths in m,
#: positions and directions in the robot's root frame
SHAPE_FIELDS: Dict[str, Dict[str, Tuple[int, ...]]] = {
    "sphere": {"position": (3,), "radius": ()},
    "box": {"position": (3,), "half_extents": (3,), "rotation": (3, 3)},
    "capsule": {"p0": (3,), "p1": (3,), "radius": ()},
    "plane": {"normal": (3,), "offset": ()},
    "points": {"points": (-1, 3), "radius": ()},
}
_SHAPE_DEFAULTS: Dict[Tuple[str, str], Any] = {
    ("box", "rotation"): np.eye(3),
    ("plane", "offset"): 0.0,
    ("points", "radius"): 0.0,
}
#: fields that are lengths and so must be ≥ 0
_LENGTHS = {"radius", "half_extents"}

#: colour (RGB in [0, 1]) and opacity each view draws a shape kind in
SHAPE_RGBA: Dict[str, Tuple[float, float, float, float]] = {
    "sphere": (0.9, 0.15, 0.15, 0.5),
    "box": (0.2, 0.7, 0.45, 0.55),
    "capsule": (0.6, 0.3, 0.9, 0.6),
    "plane": (0.3, 0.75, 0.9, 0.3),
    "points": (0.9, 0.2, 0.7, 1.0),
}
#: colour and opacity of the robot's fitted collision balls
BALL_RGBA: Tuple[float, float, float, float] = (1.0, 0.85, 0.0, 0.35)


def is_obstacle(x: Any) -> bool:
    """Whether ``x`` looks like an :class:`optas.collision.Obstacle` (checked by its attributes, so that
    this module does not import CasADi-heavy optas.collision)."""
    return isinstance(getattr(x, "kind", None), str) and hasattr(x, "fields") and callable(getattr(x, "numbers", None))


def obstacle_shape(obstacle: Any) -> Dict[str, Any]:
    """The plan dict of an optas.collision obstacle with numbers in every field.

    A field that depends on builder parameters is a ``ValueError``: a plan stores numbers, so draw
    ``obstacle.evaluated(value_of)`` (``value_of(expr)``: the expression's value, e.g. at the solved
    parameters) instead.
    """
    kind, name = obstacle.kind, obstacle.name
    if kind not in SHAPE_FIELDS:
        raise ValueError(f"cannot draw obstacle {name!r} of kind {kind!r}; drawable kinds: {sorted(SHAPE_FIELDS)}")
    d: Dict[str, Any] = {"kind": kind, "name": name}
    for f in SHAPE_FIELDS[kind]:
        if kind == "points" and f == "points":
            d[f] = np.asarray(obstacle.points, dtype=float)  # not a field: always numbers
            continue
        try:
            d[f] = obstacle.numbers(f)
        except ValueError:
            raise ValueError(
                f"{kind} obstacle {name!r}: its {f} depends on builder parameters, but a plan stores numbers; "
                f"pass {name!r}.evaluated(value_of) instead (value_of(expr) gives an expression's value, e.g. "
                "at the parameters given to the solver)") from None
    return normalize_shape(d)


def normalize_shape(shape: Any, index: int = 0) -> Dict[str, Any]:
    """One shape as a plan dict (see :data:`SHAPE_FIELDS`): from an optas.collision obstacle or a
    dict; numbers checked (finite, lengths ≥ 0, a rotation matrix), a plane's normal normalised."""
    if is_obstacle(shape):
        return obstacle_shape(shape)
    if not isinstance(shape, Mapping) or "kind" not in shape:
        raise TypeError(f"shape {index}: expected an optas.collision obstacle or a dict with 'kind', got "
                        f"{type(shape).__name__}")
    kind = str(shape["kind"])
    if kind not in SHAPE_FIELDS:
        raise ValueError(f"shape {index}: unknown kind {kind!r}; expected one of {sorted(SHAPE_FIELDS)}")
    name = str(shape.get("name") or f"{kind}_{index}")
    owner = f"{kind} {name!r}"
    out: Dict[str, Any] = {"kind": kind, "name": name}
    for f, dims in SHAPE_FIELDS[kind].items():
        if f in shape:
            value = shape[f]
        elif (kind, f) in _SHAPE_DEFAULTS:
            value = _SHAPE_DEFAULTS[kind, f]
        else:
            raise ValueError(f"{owner}: needs {f!r} (keys given: {sorted(shape)})")
        a = _array(value, f"{owner} {f}")
        if dims == (-1, 3):
            if a.size == 0:
                a = np.zeros((0, 3))
            elif a.ndim == 1 and a.size == 3:
                a = a.reshape(1, 3)
            if a.ndim != 2 or a.shape[1] != 3:
                raise ValueError(f"{owner}: {f} must be n×3 (m), got shape {a.shape}")
        else:
            if a.size != int(np.prod(dims)):
                raise ValueError(f"{owner}: {f} must have shape {dims}, got shape {a.shape}")
            a = a.reshape(dims)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{owner}: {f} must be finite, got {a.tolist()}")
        if f in _LENGTHS and np.any(a < 0):
            raise ValueError(f"{owner}: {f} must be ≥ 0 (m), got {a.tolist()}")
        if f == "rotation" and (not np.allclose(a.T @ a, np.eye(3), atol=1e-6) or np.linalg.det(a) < 0):
            raise ValueError(f"{owner}: rotation must be a rotation matrix (orthonormal, det +1), got {a.tolist()}")
        if f == "normal":
            length = float(np.linalg.norm(a))
            if length < 1e-9:
                raise ValueError(f"{owner}: normal must not be zero")
            a = a / length
        out[f] = float(a) if a.ndim == 0 else a.tolist()
    return out


def normalize_shapes(shapes: Any) -> List[Dict[str, Any]]:
    """Shapes as a list of plan dicts (from optas.collision obstacles or dicts); names must differ."""
    if shapes is None:
        return []
    if is_obstacle(shapes) or isinstance(shapes, Mapping):
        shapes = [shapes]
    out = [normalize_shape(s, i) for i, s in enumerate(shapes)]
    seen: Dict[str, str] = {}
    for s in out:
        if s["name"] in seen:
            raise ValueError(f"two shapes are named {s['name']!r} ({seen[s['name']]} and {s['kind']}); "
                             "every shape needs a name of its own")
        seen[s["name"]] = s["kind"]
    return out


def split_obstacles(obstacles: Any) -> Tuple[np.ndarray, List[Dict[str, Any]]]:
    """Obstacles in any accepted form, split into ``K×4`` spheres (see :func:`normalize_obstacles`)
    and shape dicts (optas.collision obstacles, or dicts with a ``kind``)."""
    if obstacles is None:
        return np.zeros((0, 4)), []
    if is_obstacle(obstacles) or (isinstance(obstacles, Mapping) and "kind" in obstacles):
        return np.zeros((0, 4)), normalize_shapes([obstacles])
    if isinstance(obstacles, np.ndarray) or hasattr(obstacles, "__array__"):
        return normalize_obstacles(obstacles), []
    spheres, shapes = [], []
    for ob in obstacles:
        if is_obstacle(ob) or (isinstance(ob, Mapping) and "kind" in ob):
            shapes.append(ob)
        else:
            spheres.append(ob)
    return normalize_obstacles(spheres), normalize_shapes(shapes)


def normalize_balls(balls: Any) -> Dict[str, np.ndarray]:
    """Collision balls as ``{link: n×4 [x, y, z, r]}`` (m, link frame) from a
    :class:`~optas.collision.RobotGeometry`, or a mapping of link to ``n×4`` numbers or to
    :class:`~optas.collision.LinkBalls`."""
    if balls is None:
        return {}
    shapes = getattr(balls, "shapes", None)
    if isinstance(shapes, Mapping) and hasattr(balls, "ball_radii"):  # a RobotGeometry
        balls = shapes
    if not isinstance(balls, Mapping):
        raise TypeError(f"balls must be a RobotGeometry or {{link: n×4 [x, y, z, r]}}, got {type(balls).__name__}")
    out: Dict[str, np.ndarray] = {}
    for link, b in balls.items():
        if hasattr(b, "centers") and hasattr(b, "radii"):  # LinkBalls
            a = np.column_stack([_array(b.centers, f"balls of {link!r}").reshape(-1, 3),
                                 _array(b.radii, f"balls of {link!r}").ravel()])
        else:
            a = _array(b, f"balls of {link!r}")
            if a.size == 4:
                a = a.reshape(1, 4)
        if a.ndim != 2 or a.shape[1] != 4:
            raise ValueError(f"balls of link {link!r} must be n×4 [x, y, z, r] (m), got shape {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a[:, 3] < 0):
            raise ValueError(f"balls of link {link!r} must be finite with radii ≥ 0, got {a.tolist()}")
        out[str(link)] = a
    return out


# ---------------------------------------------- shape geometry (shared by the VTK and browser views)


def shape_extent_points(shape: Mapping[str, Any]) -> np.ndarray:
    """Points (k×3, m) whose bounding box holds a shape; none for a plane (unbounded)."""
    kind = shape["kind"]
    if kind == "sphere":
        p, r = np.asarray(shape["position"]), float(shape["radius"])
        return np.array([p - r, p + r])
    if kind == "box":
        p, h, R = np.asarray(shape["position"]), np.asarray(shape["half_extents"]), np.asarray(shape["rotation"])
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return np.asarray(p + (signs * h) @ R.T)
    if kind == "capsule":
        r = float(shape["radius"])
        return np.array([np.asarray(shape[e]) + s * r for e in ("p0", "p1") for s in (-1, 1)])
    if kind == "points":
        P, r = np.asarray(shape["points"], dtype=float).reshape(-1, 3), float(shape["radius"])
        return np.array([P.min(axis=0) - r, P.max(axis=0) + r]) if len(P) else np.zeros((0, 3))
    return np.zeros((0, 3))


def capsule_mesh(p0: Vec3, p1: Vec3, radius: float, segments: int = 24,
                 rings: int = 6) -> Tuple[np.ndarray, np.ndarray]:
    """A triangle mesh (vertices V×3 in m, faces F×3) of the capsule of ``radius`` (m) around the
    segment ``p0``–``p1`` (world frame): ``segments`` around, ``rings`` per hemisphere."""
    a, b = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    # latitude rings from the bottom pole to the top one; the equator appears twice (once at each
    # end of the segment), which makes the cylinder between the hemispheres
    lat = np.linspace(-0.5 * np.pi, 0.0, rings + 1)[1:]
    heights = [(np.sin(t) * radius, np.cos(t) * radius) for t in lat]
    heights += [(length + np.sin(t) * radius, np.cos(t) * radius) for t in -lat[::-1]]
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    circle = np.outer(np.cos(phi), x) + np.outer(np.sin(phi), y)
    V = [a - radius * z] + [a + h * z + rho * c for h, rho in heights for c in circle] + [b + radius * z]
    top = len(V) - 1
    F = []
    j = np.arange(segments)
    k = (j + 1) % segments
    F += [[0, 1 + k[i], 1 + j[i]] for i in range(segments)]
    for r in range(len(heights) - 1):
        lo, hi = 1 + r * segments, 1 + (r + 1) * segments
        for i in range(segments):
            F.append([lo + j[i], lo + k[i], hi + k[i]])
            F.append([lo + j[i], hi + k[i], hi + j[i]])
    last = 1 + (len(heights) - 1) * segments
    F += [[last + j[i], last + k[i], top] for i in range(segments)]
    return np.array(V), np.array(F, dtype=np.int64)


def plane_patch(normal: Vec3, offset: float, center: Vec3 = (0.0, 0.0, 0.0),
                size: float = 2.0) -> Tuple[np.ndarray, np.ndarray]:
    """A square of side ``size`` (m) on the plane ``n·x = offset``, centred at ``center`` (world
    frame, m) projected on it: vertices 4×3 and two triangles."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    c = np.asarray(center, dtype=float)
    c = c - (float(n @ c) - float(offset)) * n
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    h = 0.5 * float(size)
    V = np.array([c - h * u - h * v, c + h * u - h * v, c + h * u + h * v, c - h * u + h * v])
    return V, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)


def balls_in_world(balls: Mapping[str, np.ndarray], poses: Mapping[str, np.ndarray]) -> np.ndarray:
    """The balls ``{link: n×4}`` (link frames) placed by the link poses ``{link: 4×4}``: an M×4
    array ``[x, y, z, r]`` in the world frame (m)."""
    rows = [np.column_stack([b[:, :3] @ poses[link][:3, :3].T + poses[link][:3, 3], b[:, 3]])
            for link, b in balls.items() if len(b)]
    return np.vstack(rows) if rows else np.zeros((0, 4))


@dataclass
class Plan:
    """A joint trajectory ``Q`` (``ndof×N``) at times ``t`` (s) with the scene it was planned in."""

    joint_names: List[str]
    t: np.ndarray
    Q: np.ndarray
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    paths: Dict[str, np.ndarray] = field(default_factory=dict)
    urdf: Optional[str] = None
    #: optas.collision obstacles as plain dicts (see :data:`SHAPE_FIELDS`), root frame, m
    shapes: List[Dict[str, Any]] = field(default_factory=list)
    #: the robot's fitted collision balls ``{link: n×4 [x, y, z, r]}``, link frames, m
    balls: Dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        self.joint_names = [str(j) for j in self.joint_names]
        self.Q = _array(self.Q, "Q")
        if self.Q.ndim == 1:
            self.Q = self.Q.reshape(-1, 1)
        self.t = _array(self.t, "t").ravel()
        n = len(self.joint_names)
        if self.Q.shape[0] != n:
            raise ValueError(
                f"Q must be ndof×N with ndof={n} rows (one per joint name), got shape {self.Q.shape}"
                + (" — transpose it" if self.Q.shape[1] == n else "")
            )
        if self.t.size != self.Q.shape[1]:
            raise ValueError(f"t has {self.t.size} times but Q has {self.Q.shape[1]} columns")
        if self.t.size > 1 and np.any(np.diff(self.t) <= 0):
            raise ValueError("t must be strictly increasing (seconds)")
        # optas.collision obstacles given as obstacles go to shapes (spheres too: they keep their names)
        spheres, shapes = split_obstacles(self.obstacles)
        self.obstacles = spheres
        self.shapes = normalize_shapes(list(normalize_shapes(self.shapes)) + shapes)
        self.paths = normalize_paths(self.paths)
        self.balls = normalize_balls(self.balls)

    @property
    def duration(self) -> float:
        """Length of the plan in seconds."""
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    def Q_for(self, robot) -> np.ndarray:
        """``Q`` with rows in the order of ``robot.actuated_joint_names``.

        A plan joint the robot does not have is an error; a robot joint the plan lacks
        is held at 0 with a warning.
        """
        from ..exceptions import unknown_name

        names = robot.actuated_joint_names
        for j in self.joint_names:
            if j not in names:
                raise unknown_name("plan joint (not an actuated joint of the robot)", j, names)
        out = np.zeros((len(names), self.Q.shape[1]))
        missing = []
        for i, j in enumerate(names):
            if j in self.joint_names:
                out[i] = self.Q[self.joint_names.index(j)]
            else:
                missing.append(j)
        if missing:
            warnings.warn(f"plan has no values for joints {missing}; they are held at 0", stacklevel=2)
        return out

    def q_at(self, robot, time: float) -> np.ndarray:
        """Joint positions at ``time`` (s), linearly interpolated, in the robot's order."""
        Q = self.Q_for(robot)
        if self.t.size == 1:
            return Q[:, 0]
        return np.array([np.interp(time, self.t, row) for row in Q])


def make_plan(robot_or_joint_names, Q, t=None, duration: Optional[float] = None, obstacles=None,
              paths=None, urdf: Optional[str] = None, geometry=None) -> Plan:
    """A :class:`Plan` from a solver's ``Q`` (``ndof×N``; list, NumPy or ``casadi.DM``).

    ``t`` defaults to ``N`` evenly spaced times over ``duration`` seconds (default 5 s).
    ``obstacles``: spheres (see :func:`normalize_obstacles`) and/or optas.collision obstacles with
    numbers (a symbolic one is a ``ValueError``: pass ``obstacle.evaluated(...)``), root frame.
    ``geometry``: a :class:`~optas.collision.RobotGeometry` whose fitted balls the views draw on
    the links (or ``{link: n×4 [x, y, z, r]}``, link frames, m).
    """
    balls = normalize_balls(geometry)
    if isinstance(robot_or_joint_names, (list, tuple)):
        names = list(robot_or_joint_names)
    else:
        names = robot_or_joint_names.actuated_joint_names
        if balls:
            from .urdf_visuals import check_links

            check_links(robot_or_joint_names, list(balls), "ball link (not a link of the robot)")
        if (urdf is None and getattr(robot_or_joint_names, "_source", None)
                and os.path.isfile(str(robot_or_joint_names._source))):
            urdf = os.path.abspath(str(robot_or_joint_names._source))
    Qa = _array(Q, "Q")
    if Qa.ndim == 1:
        Qa = Qa.reshape(-1, 1)
    if Qa.shape[0] != len(names) and Qa.ndim == 2 and Qa.shape[1] == len(names):
        raise ValueError(f"Q must be ndof×N (ndof={len(names)} rows), got shape {Qa.shape} — transpose it")
    if t is None:
        n = Qa.shape[1]
        t = np.linspace(0.0, 5.0 if duration is None else float(duration), n) if n > 1 else np.zeros(1)
    return Plan(names, t, Qa, obstacles, paths, urdf, balls=balls)


def save_plan(filename: str, robot_or_joint_names, Q, t=None, duration: Optional[float] = None,
              obstacles=None, paths=None, urdf: Optional[str] = None, geometry=None) -> str:
    """Write a plan file (``.npz`` or ``.json``, by extension) and return its path.

    Args:
        filename: output path; ``.npz`` is added when it has neither extension.
        robot_or_joint_names: a :class:`~optas.models.RobotModel` or the joint names (rows of ``Q``).
        Q: ``ndof×N`` joint positions, e.g. ``solver.solve()[f"{robot.name}/q"]``.
        t: ``N`` times (s); default ``N`` evenly spaced over ``duration`` (default 5 s).
        obstacles: spheres, see :func:`normalize_obstacles`, and/or optas.collision obstacles
            (numbers; stored as ``shapes``).
        paths: target paths ``{name: 3×M}`` (m).
        geometry: a :class:`~optas.collision.RobotGeometry`: its fitted balls are stored as ``balls``.
    """
    plan = make_plan(robot_or_joint_names, Q, t, duration, obstacles, paths, urdf, geometry)
    return write_plan(filename, plan)


def write_plan(filename: str, plan: Plan) -> str:
    """Write ``plan`` to ``filename`` (``.npz`` or ``.json``) and return the path."""
    if not filename.lower().endswith((".npz", ".json")):
        filename += ".npz"
    if filename.lower().endswith(".json"):
        data = {
            "format": FORMAT,
            "joint_names": plan.joint_names,
            "t": plan.t.tolist(),
            "Q": plan.Q.tolist(),
            "obstacles": plan.obstacles.tolist(),
            "paths": {k: v.tolist() for k, v in plan.paths.items()},
        }
        if plan.urdf:
            data["urdf"] = plan.urdf
        if plan.shapes:
            data["shapes"] = plan.shapes
        if plan.balls:
            data["balls"] = {k: v.tolist() for k, v in plan.balls.items()}
        with open(filename, "w", encoding="utf-8") as f:
            json.dump(data, f)
    else:
        arrays = {
            "format": np.array(FORMAT),
            "joint_names": np.array(plan.joint_names, dtype=str),
            "t": plan.t,
            "Q": plan.Q,
            "obstacles": plan.obstacles,
            "path_names": np.array(list(plan.paths), dtype=str),
        }
        for i, p in enumerate(plan.paths.values()):
            arrays[f"path_{i}"] = p
        if plan.urdf:
            arrays["urdf"] = np.array(plan.urdf)
        if plan.shapes:
            # One JSON text for the small fields (the file stays loadable without pickle); a
            # cloud's points as an array of their own, which is far smaller than JSON for big clouds.
            meta = []
            for i, sh in enumerate(plan.shapes):
                if sh["kind"] == "points":
                    arrays[f"shape_points_{i}"] = np.asarray(sh["points"], dtype=float).reshape(-1, 3)
                    sh = {k: v for k, v in sh.items() if k != "points"}
                meta.append(sh)
            arrays["shapes"] = np.array(json.dumps(meta))
        if plan.balls:
            arrays["ball_links"] = np.array(list(plan.balls), dtype=str)
            for i, b in enumerate(plan.balls.values()):
                arrays[f"balls_{i}"] = b
        np.savez(filename, **arrays)  # type: ignore[arg-type]  # mypy checks **arrays against allow_pickle
    return filename


def load_plan(filename: str) -> Plan:
    """Read a plan file written by :func:`save_plan` (or by hand in the same format)."""
    if not os.path.isfile(filename):
        raise FileNotFoundError(f"plan file {filename!r} does not exist")
    try:
        if filename.lower().endswith(".json"):
            with open(filename, encoding="utf-8") as f:
                d = json.load(f)
            paths = d.get("paths") or {}
            urdf = d.get("urdf")
            shapes = d.get("shapes") or []
            balls = d.get("balls") or {}
        else:
            with np.load(filename, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
            names = [str(n) for n in d.get("path_names", np.array([], dtype=str)).tolist()]
            paths = {n: d[f"path_{i}"] for i, n in enumerate(names)}
            urdf = str(d["urdf"]) if "urdf" in d else None
            shapes = json.loads(str(d["shapes"])) if "shapes" in d else []
            for i, sh in enumerate(shapes):
                if sh.get("kind") == "points":
                    sh["points"] = d.get(f"shape_points_{i}", np.zeros((0, 3)))
            links = [str(n) for n in np.atleast_1d(d.get("ball_links", np.array([], dtype=str))).tolist()]
            balls = {n: d[f"balls_{i}"] for i, n in enumerate(links)}
        missing = [k for k in ("joint_names", "Q") if k not in d]
        if missing:
            raise ValueError(f"missing keys {missing}")
        fmt = str(d.get("format", FORMAT))
        if fmt != FORMAT:
            raise ValueError(f"unknown format {fmt!r} (expected {FORMAT!r})")
        names = [str(n) for n in np.atleast_1d(np.asarray(d["joint_names"])).tolist()]
        Q = np.asarray(d["Q"], dtype=float)
        t = d.get("t")
        if t is None:
            t = np.linspace(0.0, 5.0, Q.shape[-1]) if Q.ndim == 2 and Q.shape[-1] > 1 else np.zeros(1)
        obstacles = d.get("obstacles")
        return Plan(names, t, Q, obstacles if obstacles is not None and np.size(obstacles) else np.zeros((0, 4)),
                    paths, urdf, shapes, balls)
    except (ValueError, KeyError, TypeError, OSError) as e:
        raise ValueError(f"plan file {filename!r} is not a valid optas plan: {e}") from None
