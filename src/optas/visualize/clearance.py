"""Clearance along a plan: the robot's smallest signed distance to each obstacle, and to itself.

:func:`clearance_curves` gives the numbers, :func:`clearance_plot` draws them to a PNG with
matplotlib (its Agg canvas: no window, and pyplot's backend is left as it is, so it runs headless
and in a GUI session alike). Distances are in metres, signed (negative: penetration), from the
:class:`~optas.collision.RobotGeometry`'s fitted balls, the robot's root frame:

- an obstacle of :mod:`optas.collision` but a point cloud: the rows of
  :meth:`~optas.collision.RobotGeometry.distance_function` (each link's smooth minimum over its
  balls, the values a collision constraint ``d ≥ margin`` holds), minimised over the links;
- a :class:`~optas.collision.Points` cloud: the exact distance of every ball to its nearest point
  (a k-d tree over the cloud) minus the ball's and the points' radii, minimised over the balls;
- the robot itself: :meth:`~optas.collision.RobotGeometry.self_distance_function` over the checked
  link pairs (:meth:`~optas.collision.RobotGeometry.self_pairs`), minimised over the pairs.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

if TYPE_CHECKING:
    from ..collision import Obstacle, RobotGeometry

#: the key of the self-collision curve in :func:`clearance_curves`
SELF = "self"


def _joint_columns(geometry: RobotGeometry, Q: Any) -> np.ndarray:
    """``Q`` as an ndof×N float array (a single configuration becomes one column)."""
    from ..exceptions import ShapeError

    ndof = geometry.robot.ndof
    a = np.array(Q, dtype=float)  # casadi.DM converts through __array__
    if a.ndim == 1 and a.size == ndof:
        a = a.reshape(ndof, 1)
    if a.ndim != 2 or a.shape[0] != ndof:
        hint = " — transpose it" if a.ndim == 2 and a.shape[1] == ndof else ""
        raise ShapeError(f"Q must be ndof×N joint positions with ndof={ndof} rows, got shape {a.shape}{hint}")
    return a


def _as_obstacles(obstacles: Any) -> List[Obstacle]:
    """optas.collision obstacles (numbers only) from obstacles, plan shape dicts or ``K×4`` spheres
    (those named ``sphere_<k>``, ``k`` their index in ``obstacles``)."""
    from ..collision import Box, Capsule, Plane, Points, Sphere
    from ..collision.obstacle import check_unique_names
    from .plan import is_obstacle, normalize_obstacles, split_obstacles

    if obstacles is None:
        return []
    if is_obstacle(obstacles) or isinstance(obstacles, Mapping):
        obstacles = [obstacles]
    elif isinstance(obstacles, np.ndarray) or hasattr(obstacles, "__array__"):
        obstacles = list(normalize_obstacles(obstacles))
    out: List[Obstacle] = []
    for k, item in enumerate(obstacles):
        if is_obstacle(item):
            if item.is_symbolic():
                raise ValueError(f"{item.kind} obstacle {item.name!r} depends on builder parameters; pass "
                                 f"{item.name!r}.evaluated(value_of) (numbers in every field) instead")
            out.append(item)
            continue
        spheres, shapes = split_obstacles([item])
        out += [Sphere(f"sphere_{k}", [x, y, z], r) for x, y, z, r in spheres]
        for s in shapes:
            kind, name = s["kind"], s["name"]
            if kind == "sphere":
                out.append(Sphere(name, s["position"], s["radius"]))
            elif kind == "box":
                out.append(Box(name, s["position"], s["half_extents"], s["rotation"]))
            elif kind == "capsule":
                out.append(Capsule(name, s["p0"], s["p1"], s["radius"]))
            elif kind == "plane":
                out.append(Plane(name, s["normal"], s["offset"]))
            else:
                out.append(Points(name, np.asarray(s["points"], dtype=float).reshape(-1, 3), s["radius"]))
    check_unique_names(out)
    return out


def clearance_curves(geometry: RobotGeometry, Q: Any, obstacles: Sequence[Any] = (),
                     self_collision: bool = True) -> Dict[str, np.ndarray]:
    """The robot's smallest signed distance (m) at each column of ``Q``, per obstacle and to itself.

    Args:
        geometry: the robot's collision model (:func:`optas.collision.robot_geometry`).
        Q: ``ndof×N`` joint positions (rad or m; list, NumPy or ``casadi.DM``), rows in the order of
            ``geometry.robot.actuated_joint_names``.
        obstacles: :mod:`optas.collision` obstacles with numbers (root frame), or a plan's shape dicts
            (:attr:`optas.visualize.Plan.shapes`) or ``K×4`` spheres; names must differ.
        self_collision: also the smallest distance between the checked link pairs.

    Returns:
        ``{obstacle name: (N,) distances}`` in the order given, then ``{"self": (N,)}`` when
        ``self_collision`` and the robot has link pairs to check. An empty cloud is ``inf``.
    """
    import casadi as cs

    from ..collision import Points

    Qa = _joint_columns(geometry, Q)
    n = Qa.shape[1]
    obs = _as_obstacles(obstacles)
    if self_collision and any(o.name == SELF for o in obs):
        raise ValueError(f"an obstacle named {SELF!r} would hide the self-collision curve; rename it")
    curves: Dict[str, np.ndarray] = {}
    solid = [o for o in obs if not isinstance(o, Points)]
    if solid:
        D = np.asarray(geometry.distance_function(solid).map(n)(Qa), dtype=float).reshape(-1, n)
        rows = geometry.distance_pairs(solid)  # (link, obstacle) of each row of D
        for o in solid:
            curves[o.name] = D[[i for i, (_, name) in enumerate(rows) if name == o.name]].min(axis=0)
    # a cloud's rows in the builder choose points at solve time; here every point counts, exactly
    clouds = [o for o in obs if isinstance(o, Points)]
    if clouds:
        from scipy.spatial import cKDTree

        q = cs.SX.sym("q", geometry.robot.ndof)
        centers = cs.Function("centers", [q], [geometry.ball_centers(q)]).map(n)
        radii = geometry.ball_radii()
        m = radii.size
        C = np.asarray(centers(Qa), dtype=float).reshape(3, n * m)  # step k's balls: columns k·m … k·m + m − 1
        for o in clouds:
            if not len(o.points):
                curves[o.name] = np.full(n, np.inf)
                continue
            d, _ = cKDTree(o.points).query(C.T)
            curves[o.name] = (np.asarray(d).reshape(n, m) - radii[None, :]).min(axis=1) - o.radius
    if self_collision and geometry.self_pairs():
        D = np.asarray(geometry.self_distance_function().map(n)(Qa), dtype=float).reshape(-1, n)
        curves[SELF] = D.min(axis=0)
    ordered = {o.name: curves[o.name] for o in obs}  # in the order given, clouds and solids mixed
    if SELF in curves:
        ordered[SELF] = curves[SELF]
    return ordered


def clearance_plot(geometry: RobotGeometry, Q: Any, t: Optional[Any] = None, obstacles: Sequence[Any] = (),
                   margin: Optional[float] = None, png: str = "clearance.png", self_collision: bool = True,
                   title: Optional[str] = None) -> str:
    """Plot the robot's clearance along a plan to ``png`` and return its path.

    One line per obstacle (the smallest signed distance over the robot's links, m), one for
    self-collision (the smallest over the checked link pairs), a dashed line at ``margin`` (m) and
    a thin one at 0 (contact); see :func:`clearance_curves` for how each is computed.

    Args:
        geometry: the robot's collision model (:func:`optas.collision.robot_geometry`).
        Q: ``ndof×N`` joint positions (rad or m), one column per time.
        t: ``N`` times (s); default the steps 0 … N−1 (the x axis is then labelled "step").
        obstacles: :mod:`optas.collision` obstacles with numbers, or a plan's shape dicts.
        margin: the clearance asked for (m), drawn dashed.
        png: output image (its folder must exist).
        self_collision: also plot the self-collision curve.
        title: the plot's title (default: the robot's name).
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as e:
        raise ImportError(f"clearance_plot needs matplotlib ({e}); "
                          "install it with: pip install 'optas[plot]'") from None

    folder = os.path.dirname(os.path.abspath(png))
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"cannot save {png!r}: folder {folder!r} does not exist")
    curves = clearance_curves(geometry, Q, obstacles, self_collision)
    n = _joint_columns(geometry, Q).shape[1]
    if t is None:
        x, xlabel = np.arange(n, dtype=float), "step"
    else:
        x, xlabel = np.asarray(t, dtype=float).ravel(), "time (s)"
        if x.size != n:
            raise ValueError(f"t has {x.size} times but Q has {n} columns")

    fig = Figure(figsize=(8.0, 4.5), dpi=110)
    FigureCanvasAgg(fig)  # an Agg canvas of its own: no window, pyplot's backend untouched
    ax = fig.add_subplot()
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    for name, d in curves.items():
        y = np.where(np.isfinite(d), d, np.nan)  # an empty cloud has no line
        if name == SELF:
            ax.plot(x, y, color="0.25", linestyle="-.", linewidth=1.6, label="self-collision")
        else:
            ax.plot(x, y, linewidth=1.6, label=name, marker="." if n < 40 else None)
    if margin is not None:
        ax.axhline(float(margin), color="k", linestyle="--", linewidth=1.2, label=f"margin {float(margin):g} m")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("clearance (m)")
    ax.set_title(title if title is not None else f"clearance of {geometry.robot.get_name()}")
    ax.grid(True, alpha=0.3)
    if curves or margin is not None:
        # beside the axes: with many obstacles a legend inside hides the lines
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)
    fig.tight_layout()
    fig.savefig(png)
    return png
