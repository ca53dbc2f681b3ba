"""A robot's collision geometry: balls fitted to every link's ``<collision>`` elements, their
distances to obstacles and to each other as CasADi expressions of the joint vector.

All positions are in the robot's root frame (the frame of the ``get_global_link_*`` functions);
distances are signed, in metres, and never above the exact distance between the URDF geometry and the
obstacle (see :mod:`optas.collision.sphere_fit`): a row ``d ≥ margin`` that holds for the balls holds
for the robot.

A row is the smallest distance between one link's balls and one obstacle (or one other link),
taken as a smooth minimum (:func:`~optas.collision.distance_math.soft_min`, at most
``smoothing · log n`` below the exact minimum) so that SQP and interior-point solvers see a
differentiable constraint.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Sequence, Tuple, cast

import casadi as cs
import numpy as np

from ..exceptions import unknown_name
from .distance_math import safe_norm, soft_min
from .link_geometry import LinkBalls, MissingGeometryError, link_balls
from .obstacle import Obstacle, check_unique_names
from .self_pairs import Pair, adjacent_pairs, all_pairs, always_touching, check_pairs, rigid_groups, srdf_disabled_pairs

if TYPE_CHECKING:
    from ..models import RobotModel

#: default largest reach of a ball outside the link's geometry (m)
DEFAULT_TOLERANCE = 0.02
#: default smoothing length of the minimum over a link's balls (m)
DEFAULT_SMOOTHING = 0.002


class RobotGeometry:
    """The collision model of a :class:`~optas.models.RobotModel`.

    Args:
        robot: the robot; its URDF's ``<collision>`` elements are read (meshes through trimesh).
        srdf: an SRDF file or XML string whose ``<disable_collisions>`` pairs are not checked.
        tolerance: how far a fitted ball may reach outside a link's mesh, box or cylinder (m; URDF
            spheres are exact). Smaller is tighter and uses more balls.
        smoothing: smoothing length of the minimum over balls (m; 0 for the exact, non-smooth minimum).
        links: the links to model (default: every link with collision geometry). A link named here
            without geometry is an error.
        ignore_pairs: further link pairs never checked against each other.
        samples: random configurations for the "always touching" filter.
        always_fraction: a pair touching in more than this fraction of samples is not checked.
        seed: of the random configurations.
    """

    def __init__(self, robot: "RobotModel", srdf: Optional[str] = None, tolerance: float = DEFAULT_TOLERANCE,
                 smoothing: float = DEFAULT_SMOOTHING, links: Optional[Sequence[str]] = None,
                 ignore_pairs: Sequence[Sequence[str]] = (), samples: int = 1000, always_fraction: float = 0.95,
                 seed: int = 0):
        if not tolerance > 0:
            raise ValueError(f"tolerance must be > 0 (metres), got {tolerance!r}")
        if not smoothing >= 0:
            raise ValueError(f"smoothing must be ≥ 0 (metres), got {smoothing!r}")
        self.robot = robot
        self.tolerance = float(tolerance)
        self.smoothing = float(smoothing)
        urdf = robot.get_urdf()
        urdf_dirname = robot.get_urdf_dirname()
        dirname = None if urdf_dirname is None else str(urdf_dirname)
        tree = robot._tree
        wanted = None if links is None else list(links)
        if wanted is not None:
            for name in wanted:
                if name not in tree.link_names:
                    raise unknown_name("link", name, robot.link_names)
        by_name = {link.name: link for link in urdf.links}
        balls: Dict[str, LinkBalls] = {}
        for name in tree.link_names:
            if wanted is not None and name not in wanted:
                continue
            b = link_balls(by_name[name], dirname, self.tolerance) if name in by_name else None
            if b is None or not len(b.radii):
                if wanted is not None:
                    raise MissingGeometryError(f"link {name!r} of robot {robot.get_name()!r} has no <collision> "
                                               f"geometry; links that have some: {self._geometry_links(urdf)}")
                continue
            balls[name] = b
        self._balls = balls
        #: links with geometry, in the tree's order
        self.links: List[str] = list(balls)
        self._offsets = np.cumsum([0] + [len(b.radii) for b in balls.values()])
        self._radii = np.concatenate([b.radii for b in balls.values()]) if balls else np.zeros(0)
        k = robot._kin()
        cols = []
        for name, b in balls.items():
            R, p = k.rotation[name], k.position[name]
            cols.append(cs.repmat(p, 1, len(b.radii)) + R @ cs.DM(b.centers.T))
        centers = cs.horzcat(*cols) if cols else cs.SX(3, 0)
        self._centers_function = cs.Function("ball_centers", [k.q], [centers], ["q"], ["centers"])

        # self-collision pairs
        disabled: Dict[Pair, str] = {}
        groups = rigid_groups(tree)
        for p in adjacent_pairs(tree, set(self.links)):
            disabled.setdefault(p, "adjacent")
        for p in all_pairs(self.links):
            if groups[p[0]] == groups[p[1]]:
                disabled.setdefault(p, "rigid")
        if srdf is not None:
            for p in srdf_disabled_pairs(srdf, robot.link_names):
                if p[0] in balls and p[1] in balls:
                    disabled.setdefault(p, "srdf")
        for p in check_pairs(ignore_pairs, self.links, "ignore_pairs"):
            disabled.setdefault(p, "user")
        candidates = [p for p in all_pairs(self.links) if p not in disabled]
        if candidates and samples > 0:
            d = self._sampled_pair_distances(candidates, samples, seed)
            for p in always_touching(d, candidates, always_fraction):
                disabled[p] = "always"
        self.disabled_pairs: Dict[Pair, str] = dict(sorted(disabled.items()))
        self._self_pairs = [p for p in candidates if p not in self.disabled_pairs]

    @staticmethod
    def _geometry_links(urdf: Any) -> List[str]:
        from .link_geometry import collision_elements

        return [link.name for link in urdf.links if collision_elements(link)]

    # ------------------------------------------------------------------ the model

    @property
    def shapes(self) -> Dict[str, LinkBalls]:
        """Per link, its balls in the link frame (:class:`~optas.collision.link_geometry.LinkBalls`)."""
        return dict(self._balls)

    @property
    def num_balls(self) -> int:
        """Number of balls in all."""
        return int(self._radii.size)

    def ball_radii(self) -> np.ndarray:
        """(N,) radii of every ball (m), link by link in :attr:`links` order."""
        return cast(np.ndarray, self._radii.copy())

    def ball_links(self) -> List[str]:
        """(N,) the link of each ball."""
        return [name for name, b in self._balls.items() for _ in range(len(b.radii))]

    def ball_centers(self, q: Any) -> cs.SX:
        """World (root-frame) centres (3×N, m) of every ball at the joint vector ``q`` (ndof×1: SX or numbers)."""
        q = self.robot._as_joint_array(q)
        return self._centers_function(q)

    def _link_slice(self, link: str) -> slice:
        i = self.links.index(link)
        return slice(int(self._offsets[i]), int(self._offsets[i + 1]))

    def _check_links(self, links: Optional[Sequence[str]]) -> List[str]:
        if links is None:
            return list(self.links)
        out = []
        for name in links:
            if name not in self._balls:
                if name in self.robot.link_names:
                    raise MissingGeometryError(f"link {name!r} has no collision geometry; links that have some: "
                                               f"{self.links}")
                raise unknown_name("link", name, self.robot.link_names)
            out.append(name)
        return out

    # ------------------------------------------------------------------ obstacles

    def distance_pairs(self, obstacles: Sequence[Obstacle], links: Optional[Sequence[str]] = None) -> List[Pair]:
        """The ``(link, obstacle name)`` of each row of :meth:`distances` (links in :attr:`links` order,
        then obstacles in the order given)."""
        check_unique_names(obstacles)
        return [(link, o.name) for link in self._check_links(links) for o in obstacles]

    def distances(self, q: Any, obstacles: Sequence[Obstacle], links: Optional[Sequence[str]] = None,
                  centers: Optional[cs.SX] = None) -> cs.SX:
        """Signed distances (m) of each link to each obstacle at ``q``: a column in the order of
        :meth:`distance_pairs` (SX where ``q`` or an obstacle is symbolic).

        Args:
            q: joint vector (ndof×1).
            obstacles: the obstacles (their names must differ).
            links: the links (default: all with geometry).
            centers: the ball centres at ``q`` when the caller has them already (3×N).
        """
        pairs = self.distance_pairs(obstacles, links)
        C = self.ball_centers(q) if centers is None else centers
        rows = []
        for link, name in pairs:
            o = next(o for o in obstacles if o.name == name)
            s = self._link_slice(link)
            rows.append(soft_min(o.sphere_distance(C[:, s], cs.DM(self._radii[s]).T), self.smoothing))
        return cs.vertcat(*rows) if rows else cs.SX(0, 1)

    def distance_function(self, obstacles: Sequence[Obstacle], links: Optional[Sequence[str]] = None) -> cs.Function:
        """``q → d``: a CasADi Function of the joint vector (ndof×1) giving the column of signed
        distances (m) of :meth:`distance_pairs`. An obstacle with parameter fields makes it a
        function ``(q, p) → d`` of those symbols too, ``p`` stacked in the order of
        :meth:`symbols`."""
        q = cs.SX.sym("q", self.robot.ndof)
        d = self.distances(q, obstacles, links)
        syms = self.symbols(obstacles)
        if syms:
            return cs.Function("obstacle_distances", [q, cs.vertcat(*syms)], [d], ["q", "p"], ["d"])
        return cs.Function("obstacle_distances", [q], [d], ["q"], ["d"])

    @staticmethod
    def symbols(obstacles: Sequence[Obstacle]) -> List[cs.SX]:
        """The scalar symbols the obstacles' fields depend on (the ``p`` input of :meth:`distance_function`)."""
        seen: Dict[str, cs.SX] = {}
        for o in obstacles:
            for s in o.symbols():
                seen.setdefault(s.name(), s)
        return list(seen.values())

    # ------------------------------------------------------------------ self-collision

    def self_pairs(self) -> List[Pair]:
        """The link pairs checked against each other (see :mod:`optas.collision.self_pairs` for the
        filters; :attr:`disabled_pairs` has the others with their reasons)."""
        return list(self._self_pairs)

    def _pair_distance_terms(self, C: cs.SX, a: str, b: str) -> cs.SX:
        """Every ball of ``a`` against every ball of ``b`` (a row of signed distances)."""
        sa, sb = self._link_slice(a), self._link_slice(b)
        na, nb = sa.stop - sa.start, sb.stop - sb.start
        Ca = cs.repmat(C[:, sa], 1, nb)  # a's balls, repeated for each of b's
        Cb = cs.kron(C[:, sb], cs.DM.ones(1, na))
        ra = np.tile(self._radii[sa], nb)
        rb = np.repeat(self._radii[sb], na)
        return safe_norm(Ca - Cb) - cs.DM(ra + rb).T

    def self_distances(self, q: Any, pairs: Optional[Sequence[Pair]] = None, centers: Optional[cs.SX] = None) -> cs.SX:
        """Signed distances (m) between the links of each pair of :meth:`self_pairs` at ``q``, a column."""
        pairs = self._self_pairs if pairs is None else pairs
        C = self.ball_centers(q) if centers is None else centers
        rows = [soft_min(self._pair_distance_terms(C, a, b), self.smoothing) for a, b in pairs]
        return cs.vertcat(*rows) if rows else cs.SX(0, 1)

    def self_distance_function(self) -> cs.Function:
        """``q → d``: signed distances (m) of the pairs of :meth:`self_pairs`."""
        q = cs.SX.sym("q", self.robot.ndof)
        return cs.Function("self_distances", [q], [self.self_distances(q)], ["q"], ["d"])

    def _sampled_pair_distances(self, pairs: Sequence[Pair], samples: int, seed: int) -> np.ndarray:
        """Exact ball-model distances (samples × pairs, m) at random configurations within the limits."""
        q = cs.SX.sym("q", self.robot.ndof)
        C = self._centers_function(q)
        d = cs.vertcat(*[cs.mmin(self._pair_distance_terms(C, a, b)) for a, b in pairs])
        f = cs.Function("pair_min", [q], [d]).map(samples)
        lo = np.asarray(self.robot.lower_actuated_joint_limits.full()).ravel()
        hi = np.asarray(self.robot.upper_actuated_joint_limits.full()).ravel()
        lo = np.where(np.isfinite(lo), lo, -np.pi)
        hi = np.where(np.isfinite(hi), hi, np.pi)
        Q = np.random.default_rng(seed).uniform(lo, hi, size=(samples, lo.size)).T
        return cast(np.ndarray, np.asarray(f(Q)).T)

    def __repr__(self) -> str:
        return (f"RobotGeometry({self.robot.get_name()!r}: {len(self.links)} links, {self.num_balls} balls, "
                f"{len(self._self_pairs)} self pairs, tolerance {self.tolerance:g} m)")


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def robot_geometry(robot: "RobotModel", **options: Any) -> RobotGeometry:
    """The :class:`RobotGeometry` of ``robot`` with these options, made once per robot and options."""
    key: Tuple = tuple(sorted((k, repr(v)) for k, v in options.items()))
    per_robot = _CACHE.setdefault(robot, {})
    if key not in per_robot:
        per_robot[key] = RobotGeometry(robot, **options)
    geometry: RobotGeometry = per_robot[key]
    return geometry
