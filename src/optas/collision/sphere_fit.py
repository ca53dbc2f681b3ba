"""Balls that cover a link's triangle meshes: conservative by construction, tight to a tolerance.

The robot's links are modelled as sets of balls, because the distance of a ball to any obstacle (a
box, a capsule, a plane, a point) is its centre's distance minus its radius: exact, cheap and smooth
enough for SQP and interior-point solvers.

**Conservative.** Every triangle of the meshes lies inside one ball, which holds exactly when its
three corners do (a ball is convex). So every point of the surface is inside the set, and the
distance from any outside point to the set is at most its distance to the meshes.

**Tight.** A candidate centre ``c`` has depth ``d(c)`` inside the link (its distance to the surface
of the solid it lies in, or the depth in one of the link's exact URDF spheres, whichever is larger:
the link is the union of them all); its ball has radius ``d(c) + tolerance``, so no point of the
ball is more than ``tolerance`` outside the link. Candidates lie along the inward normals of surface
points, at fractions of the chord to the far side (its middle is near the medial axis, where balls
are largest) and at small absolute depths (corners). A greedy set cover, by area, picks balls until
every triangle is covered — triangles are split where no candidate holds one whole, down to edges of
``1.6·tolerance``, where a triangle's own centroid ball (radius below the tolerance) holds it — and
each ball then shrinks to the farthest corner of the triangles it is kept for.

A mesh that is not closed has no inside; its convex hull stands in for the solid, the cover still
being of the mesh's own triangles.
"""

from __future__ import annotations

from typing import List, NamedTuple, Optional, Sequence, Tuple, cast

import numpy as np

from .triangles import distance_lower_bound, inside, ray_exit_distance

_MAX_CANDIDATES = 4000
#: how finely depths are measured, in tolerances (they come out at most this much too shallow)
_DEPTH_RESOLUTION = 0.25
#: longest edge of the triangles the cover must hold, in tolerances
_TARGET_EDGE = 1.6
_MAX_STARTS = 1200
_MAX_MEDIAL = 3000
#: depths of candidates as fractions of the chord through the solid
_CHORD_FRACTIONS = np.array([0.08, 0.16, 0.25, 0.35, 0.5])
#: and as multiples of the tolerance (near corners and edges)
_TOLERANCE_DEPTHS = np.array([0.5, 1.0, 2.0, 4.0])


class SphereSet(NamedTuple):
    """Balls in a link's frame.

    Attributes:
        centers: (n, 3) centres (m).
        radii: (n,) radii (m).
    """

    centers: np.ndarray
    radii: np.ndarray


Mesh = Tuple[np.ndarray, np.ndarray]


def _subdivide(V: np.ndarray, F: np.ndarray, max_edge: float) -> Mesh:
    """Triangles split until no edge is longer than ``max_edge``: the same surface, finer."""
    import trimesh

    Vs, Fs = trimesh.remesh.subdivide_to_size(V, F, max_edge=max_edge, max_iter=30)
    return np.asarray(Vs, dtype=float), np.asarray(Fs, dtype=np.int64)


class _Solid(NamedTuple):
    """A closed piece of a link: its surface, and its faces' planes when it is convex (for exact
    containment tests)."""

    V: np.ndarray
    F: np.ndarray
    planes: Optional[np.ndarray]  # (k, 4) outward normals and offsets, convex solids only


def _solid(V: np.ndarray, F: np.ndarray, convex: Optional[bool] = None) -> _Solid:
    """The closed mesh whose inside candidate centres come from: the mesh itself when it is closed,
    else its convex hull. ``convex=None`` tells convexity from the volumes of mesh and hull."""
    import trimesh

    mesh = trimesh.Trimesh(V, F, process=True)
    hull = mesh.convex_hull
    if not mesh.is_watertight:
        mesh, convex = hull, True
    elif convex is None:
        convex = bool(abs(mesh.volume) >= 0.999 * hull.volume)
    planes = None
    if convex:
        n = np.asarray(hull.face_normals, dtype=float)
        planes = np.c_[n, -(n * np.asarray(hull.triangles_center)).sum(1)]
    return _Solid(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), planes)


def _icosphere(center: np.ndarray, radius: float) -> Tuple[np.ndarray, np.ndarray]:
    """A sphere's inscribed icosphere (its corners on the sphere, its faces inside it)."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    return np.asarray(m.vertices, float) + center, np.asarray(m.faces, np.int64)


def _inside_convex(P: np.ndarray, planes: np.ndarray) -> np.ndarray:
    return cast(np.ndarray, np.all(P @ planes[:, :3].T + planes[:, 3] <= 1e-12, axis=1))


def _inside_any(P: np.ndarray, solids: Sequence[_Solid], exact: Optional[SphereSet]) -> np.ndarray:
    out = np.zeros(len(P), dtype=bool)
    for sol in solids:
        rest = ~out
        if rest.any():
            out[rest] = _inside_convex(P[rest], sol.planes) if sol.planes is not None else inside(P[rest], sol.V, sol.F)
    if exact is not None and len(exact.radii):
        out |= np.any(np.linalg.norm(P[:, None] - exact.centers[None], axis=-1) < exact.radii[None], axis=1)
    return out


def _exposed(tri: np.ndarray, own: int, solids: Sequence[_Solid], exact: Optional[SphereSet]) -> np.ndarray:
    """Bool per triangle of solid ``own``: not wholly inside another convex piece of the link (an
    exact sphere or a convex solid), so part of it may be on the link's outer surface."""
    covered = _in_balls(tri, exact)
    for j, sol in enumerate(solids):
        if j != own and sol.planes is not None:
            corners = tri.reshape(-1, 3)
            covered |= _inside_convex(corners, sol.planes).reshape(-1, 3).all(axis=1)
    return ~covered


def _triangles(V: np.ndarray, F: np.ndarray, max_edge: float) -> np.ndarray:
    Vs, Fs = _subdivide(V, F, max_edge)
    return Vs[Fs]


def _area(tri: np.ndarray) -> np.ndarray:
    return cast(np.ndarray, 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1))


def _in_balls(tri: np.ndarray, balls: Optional[SphereSet]) -> np.ndarray:
    """Bool per triangle: inside one of the balls."""
    if balls is None or not len(balls.radii):
        return np.zeros(len(tri), dtype=bool)
    d = np.linalg.norm(tri[:, :, None, :] - balls.centers[None, None], axis=-1)  # m×3×k
    return cast(np.ndarray, np.any(np.all(d <= balls.radii[None, None] + 1e-12, axis=1), axis=1))


def fit_spheres(V: np.ndarray, F: np.ndarray, tolerance: float, seed: int = 0) -> SphereSet:
    """Balls covering every triangle of one mesh ``(V, F)`` (see :func:`fit_link`)."""
    fit = fit_link([(V, F)], tolerance, seed=seed)
    return SphereSet(fit.centers, fit.radii)


class LinkFit(NamedTuple):
    """Balls of a link, in its frame.

    Attributes:
        centers: (n, 3) centres (m).
        radii: (n,) radii (m).
        exact: (n,) True for a ball that is one of the link's URDF spheres itself.
    """

    centers: np.ndarray
    radii: np.ndarray
    exact: np.ndarray


def _circumscribed_icosphere(center: np.ndarray, radius: float) -> Tuple[np.ndarray, np.ndarray]:
    """An icosphere whose faces all lie outside the sphere (its surface holds the sphere)."""
    V, F = _icosphere(np.zeros(3), radius)
    tri = V[F]
    reach = np.linalg.norm(tri - tri.mean(axis=1, keepdims=True), axis=-1).max()
    return V * radius / np.sqrt(radius ** 2 - reach ** 2) + center, F


def fit_link(meshes: Sequence[Mesh], tolerance: float, exact: Optional[SphereSet] = None,
             seed: int = 0, convex: Optional[Sequence[Optional[bool]]] = None) -> LinkFit:
    """Balls covering a link's outer surface, none more than ``tolerance`` outside the link.

    Args:
        meshes: the link's solids as ``(vertices n×3 (m), triangles m×3)``, in the link frame.
        tolerance: how far a ball may reach outside the link (m, > 0): the largest amount by which a
            distance to the balls is below the exact one.
        exact: the link's URDF spheres: part of the link; each is kept as it is (an exact ball) or
            held whole by a larger ball, whichever the cover prefers.
        seed: for the subsampling of candidates on large meshes (the fit is deterministic).
        convex: per mesh, whether it is convex (``None``: told from its volume and its hull's).

    Returns:
        the :class:`LinkFit`.
    """
    if not tolerance > 0:
        raise ValueError(f"tolerance must be > 0 (metres), got {tolerance!r}")
    rng = np.random.default_rng(seed)
    convex = list(convex) if convex is not None else [None] * len(meshes)
    solids = [_solid(np.asarray(V, dtype=float), np.asarray(F, dtype=np.int64), c) for (V, F), c in zip(meshes, convex)]
    spheres = exact if exact is not None else SphereSet(np.zeros((0, 3)), np.zeros(0))
    n_solid = len(solids)
    # every piece of the link: its solids, then its spheres (inscribed icospheres for the depth
    # surface, circumscribed ones for the cover)
    inner = [(sol.V, sol.F) for sol in solids] + [_icosphere(c, float(r)) for c, r in zip(*spheres)]
    outer = [(sol.V, sol.F) for sol in solids] + [_circumscribed_icosphere(c, float(r)) for c, r in zip(*spheres)]
    surface, targets, owner = [], [], []
    for i in range(len(inner)):
        others = spheres if i < n_solid else _other_balls(spheres, i - n_solid)
        # the surface depths are measured to: what no other convex piece holds whole, finely split
        t = _triangles(*inner[i], tolerance)
        surface.append(t[_exposed(t, i, solids, others)])
        t = _triangles(*outer[i], _TARGET_EDGE * tolerance)
        t = t[_exposed(t, i, solids, others)]
        targets.append(t)
        owner.append(np.full(len(t), i - n_solid if i >= n_solid else -1))
    tri = np.concatenate(targets)
    owner_sphere = np.concatenate(owner)
    if not len(tri):  # one sphere, or pieces each inside another
        keep = np.arange(len(spheres.radii))
        return LinkFit(spheres.centers[keep], spheres.radii[keep], np.ones(len(keep), bool))
    cand_c, cand_r = _candidates(solids, spheres, np.concatenate(surface), tolerance, rng)
    # the URDF spheres themselves are candidates too: exact, and holding their own surface
    n_free = len(cand_c)
    cand_c = np.vstack([cand_c, spheres.centers])
    cand_r = np.concatenate([cand_r, spheres.radii])
    cover = _cover_matrix(cand_c, cand_r, tri)
    for k in range(len(spheres.radii)):
        cover[n_free + k] |= owner_sphere == k
    # at the finest split a triangle's own centroid ball (radius ≤ 0.93·tol) holds it
    orphans = ~cover.any(axis=0)
    if orphans.any():
        centroids = tri[orphans].mean(axis=1)
        radii = np.maximum(np.linalg.norm(tri[orphans] - centroids[:, None], axis=-1).max(axis=1), 1e-9)
        extra = np.zeros((len(centroids), len(tri)), dtype=bool)
        extra[np.arange(len(centroids)), np.flatnonzero(orphans)] = True
        cand_c = np.vstack([cand_c, centroids])
        cand_r = np.concatenate([cand_r, radii])
        cover = np.vstack([cover, extra])
    is_exact = np.zeros(len(cand_c), dtype=bool)
    is_exact[n_free:n_free + len(spheres.radii)] = True
    chosen = _prune(cover, _greedy_cover(cover, _area(tri)))
    return _shrink(cand_c[chosen], cand_r[chosen], is_exact[chosen], cover[chosen], tri)


def _other_balls(exact: SphereSet, skip: int) -> SphereSet:
    keep = np.arange(len(exact.radii)) != skip
    return SphereSet(exact.centers[keep], exact.radii[keep])


def _candidates(solids: Sequence[_Solid], exact: SphereSet, surface: np.ndarray, tolerance: float,
                rng: np.random.Generator) -> Tuple[np.ndarray, np.ndarray]:
    """Candidate centres inside the link and their radii: depth (the distance to the link's outer
    ``surface`` triangles) + tolerance.

    Centres: the link's medial points (Voronoi vertices of points spread over its surface, the
    centres of balls that touch the surface in four places), points along the inward normals at
    fractions of the chord to the far side and at small depths (corners), and the URDF spheres'
    centres.
    """
    from scipy.spatial import Voronoi

    rays: List[np.ndarray] = []  # inside by construction
    medial = np.zeros((0, 3))  # to be tested
    samples = np.concatenate([surface.mean(axis=1), surface.reshape(-1, 3)])
    samples = np.unique(np.round(samples, 9), axis=0)
    if len(samples) > _MAX_STARTS * 4:
        samples = samples[rng.choice(len(samples), _MAX_STARTS * 4, replace=False)]
    lo, hi = surface.reshape(-1, 3).min(axis=0), surface.reshape(-1, 3).max(axis=0)
    if len(samples) >= 5:
        jitter = rng.normal(scale=1e-6 * tolerance, size=samples.shape)  # a grid's cospherical points
        medial = Voronoi(samples + jitter, qhull_options="Qbb Qc Qz").vertices
        medial = medial[np.all((medial >= lo) & (medial <= hi), axis=1)]  # far outside: no centre
        if len(medial) > _MAX_MEDIAL:
            medial = medial[rng.choice(len(medial), _MAX_MEDIAL, replace=False)]
        medial = medial[_inside_any(medial, solids, exact)]
    for sol in solids:
        starts, normals = _surface_points(sol.V, sol.F, 2.5 * tolerance)
        if len(starts) > _MAX_STARTS:
            pick = rng.choice(len(starts), _MAX_STARTS, replace=False)
            starts, normals = starts[pick], normals[pick]
        normals = np.where(inside(starts - 1e-4 * normals, sol.V, sol.F)[:, None], -normals, normals)  # inwards
        chord = ray_exit_distance(starts + 1e-7 * normals, normals, sol.V, sol.F)
        chord = np.where(np.isfinite(chord), chord, 0.0)
        # before the ray's first exit: inside this solid
        depths = np.concatenate([_CHORD_FRACTIONS[None, :] * chord[:, None],
                                 np.minimum(tolerance * _TOLERANCE_DEPTHS[None, :], 0.5 * chord[:, None])], axis=1)
        pts = (starts[:, None, :] + depths[:, :, None] * normals[:, None, :]).reshape(-1, 3)
        rays.append(pts[depths.ravel() > 0])
    if len(exact.radii):
        rays.append(exact.centers)
    P = np.vstack(rays + [medial]) if rays else medial
    if len(P) > _MAX_CANDIDATES:
        P = P[rng.choice(len(P), _MAX_CANDIDATES, replace=False)]
    # a lower bound on the depth is all the guarantee needs (the ball then reaches less far out)
    depth = distance_lower_bound(P, surface, _DEPTH_RESOLUTION * tolerance)
    keep = depth > 0
    return P[keep], depth[keep] + tolerance


def _surface_points(V: np.ndarray, F: np.ndarray, spacing: float) -> Tuple[np.ndarray, np.ndarray]:
    """Points spread over the surface about ``spacing`` apart (centroids of the mesh subdivided to
    that edge length), with the normal of the face each came from."""
    tri = _triangles(V, F, spacing)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return tri.mean(axis=1), n


def _cover_matrix(centers: np.ndarray, radii: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Bool (candidates × triangles): the ball holds all three corners of the triangle.

    For choosing balls only (squared distances through one matrix product, so a corner on a ball's
    surface may count as held by a relative 1e-9); the radii that are kept are measured again
    directly (:func:`_shrink`).
    """
    corners, index = np.unique(tri.reshape(-1, 3), axis=0, return_inverse=True)
    index = index.reshape(-1, 3)
    origin = corners.mean(axis=0)  # small coordinates: the expanded squared distance stays accurate
    c64, v64 = centers - origin, corners - origin
    vv = (v64 * v64).sum(1)
    out = np.empty((len(centers), len(tri)), dtype=bool)
    step = max(1, 20_000_000 // max(1, len(corners)))
    for i in range(0, len(centers), step):
        c = c64[i:i + step]
        d2 = (c * c).sum(1)[:, None] + vv[None, :] - 2.0 * (c @ v64.T)
        held = d2 <= radii[i:i + step, None] ** 2 * (1 + 1e-9) + 1e-15
        out[i:i + step] = held[:, index[:, 0]] & held[:, index[:, 1]] & held[:, index[:, 2]]
    return out


def _greedy_cover(cover: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Indexes of candidates that together cover every column (greedy: most new area first)."""
    uncovered = np.ones(cover.shape[1], dtype=bool)
    gain = cover.astype(np.float64) @ weight
    chosen = []
    while uncovered.any():
        best = int(np.argmax(gain))
        if gain[best] <= 0:  # cannot happen: every triangle's centroid ball covers it
            raise RuntimeError("sphere fit: a triangle that no candidate ball covers")
        newly = cover[best] & uncovered
        uncovered &= ~newly
        gain -= cover[:, newly].astype(np.float64) @ weight[newly]
        gain[best] = 0.0
        chosen.append(best)
    return np.asarray(chosen, dtype=np.int64)


def _prune(cover: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    """``chosen`` without the balls whose every triangle another kept ball holds (smallest first)."""
    keep = list(chosen)
    counts = cover[keep].sum(axis=0)  # how many kept balls hold each triangle
    for b in sorted(chosen, key=lambda i: int(cover[i].sum())):
        mine = cover[b]
        if np.all(counts[mine] >= 2):
            keep.remove(b)
            counts -= mine
    return np.asarray(keep, dtype=np.int64)


def _shrink(centers: np.ndarray, radii: np.ndarray, exact: np.ndarray, cover: np.ndarray,
            tri: np.ndarray) -> LinkFit:
    """Each triangle kept by the ball that holds it with the most room to spare; each ball (but an
    exact one) shrunk to its farthest kept corner; a ball that keeps nothing is dropped."""
    reach = np.linalg.norm(tri[None] - centers[:, None, None], axis=-1).max(axis=2)  # balls × triangles
    slack = np.where(cover, radii[:, None] - reach, -np.inf)
    slack[exact] = np.where(cover[exact], np.inf, -np.inf)  # an exact ball keeps what it holds
    owner = np.argmax(slack, axis=0)
    new_r = np.zeros(len(centers))
    np.maximum.at(new_r, owner, reach[owner, np.arange(tri.shape[0])])
    new_r = np.where(exact, radii, new_r * (1 + 1e-12) + 1e-12)
    keep = np.unique(owner)
    return LinkFit(centers[keep], new_r[keep], exact[keep])
