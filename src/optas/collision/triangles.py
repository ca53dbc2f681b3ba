"""Distances and inside tests of points against triangle meshes, vectorised in NumPy.

What the sphere fitting (:mod:`optas.collision.sphere_fit`) measures: how deep a candidate centre lies
inside a link's mesh, and which triangles a ball contains. Exact, without a spatial index (the meshes
of robot links have hundreds to a few thousand triangles); work is done in chunks so memory stays
bounded.
"""

from __future__ import annotations

from typing import cast

import numpy as np

_CHUNK = 2_000_000  # point-triangle pairs per chunk


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return cast(np.ndarray, np.sum(x * y, axis=-1))


def point_triangle_distance(p: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Distance of points to triangles, broadcast over the leading axes (``…×3`` each): the closest
    point by the Voronoi regions of the triangle's corners, edges and face (Ericson, *Real-Time
    Collision Detection*, 5.1.5)."""
    ab, ac, ap = B - A, C - A, p - A
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - B
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - C
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        q = A + v[..., None] * ab + w[..., None] * ac  # the face; edges and corners override below
        t_ab = np.clip(np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0), 0, 1)
        q = np.where(((vc <= 0) & (d1 >= 0) & (d3 <= 0))[..., None], A + t_ab[..., None] * ab, q)
        t_ac = np.clip(np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0), 0, 1)
        q = np.where(((vb <= 0) & (d2 >= 0) & (d6 <= 0))[..., None], A + t_ac[..., None] * ac, q)
        e = (d4 - d3) + (d5 - d6)
        t_bc = np.clip(np.where(e != 0, (d4 - d3) / e, 0.0), 0, 1)
        q = np.where(((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0))[..., None], B + t_bc[..., None] * (C - B), q)
    q = np.where(((d1 <= 0) & (d2 <= 0))[..., None], A, q)
    q = np.where(((d3 >= 0) & (d4 <= d3))[..., None], B, q)
    q = np.where(((d6 >= 0) & (d5 <= d6))[..., None], C, q)
    return cast(np.ndarray, np.linalg.norm(p - q, axis=-1))


def _closest_point_distances(P: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Distance of each point (n×3) to each triangle (m×3 corners A, B, C): n×m."""
    return point_triangle_distance(P[:, None, :], A[None], B[None], C[None])


def surface_distance(P: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unsigned distance (n,) of each point of ``P`` (n×3) to the surface of the mesh ``(V, F)``."""
    P = np.asarray(P, dtype=float).reshape(-1, 3)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    out = np.empty(len(P))
    step = max(1, _CHUNK // max(1, len(F)))
    for i in range(0, len(P), step):
        out[i:i + step] = _closest_point_distances(P[i:i + step], A, B, C).min(axis=1)
    return out


def winding_number(P: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Generalised winding number (n,) of each point about the mesh: 1 inside a closed, outward-facing
    mesh, 0 outside (the solid angles of the triangles, van Oosterom and Strackee)."""
    P = np.asarray(P, dtype=float).reshape(-1, 3)
    out = np.empty(len(P))
    step = max(1, _CHUNK // max(1, len(F)))
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    for i in range(0, len(P), step):
        p = P[i:i + step, None, :]
        a, b, c = A[None] - p, B[None] - p, C[None] - p
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("nmk,nmk->nm", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nmk,nmk->nm", a, b) * lc + np.einsum("nmk,nmk->nm", b, c) * la
               + np.einsum("nmk,nmk->nm", c, a) * lb)
        out[i:i + step] = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out


def inside(P: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Bool (n,): the point is inside the closed mesh (|winding number| > ½; either orientation)."""
    return cast(np.ndarray, np.abs(winding_number(P, V, F)) > 0.5)


def ray_exit_distance(origins: np.ndarray, directions: np.ndarray, V: np.ndarray, F: np.ndarray,
                      min_distance: float = 1e-9) -> np.ndarray:
    """Distance (n,) along each ray to its first hit of a triangle beyond ``min_distance``
    (``inf`` where it hits nothing): Möller and Trumbore's test, vectorised."""
    origin = np.asarray(origins, dtype=float).reshape(-1, 3)
    D = np.asarray(directions, dtype=float).reshape(-1, 3)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = B - A, C - A
    out = np.full(len(origin), np.inf)
    step = max(1, _CHUNK // max(1, len(F)))
    for i in range(0, len(origin), step):
        o, d = origin[i:i + step, None, :], D[i:i + step, None, :]
        h = np.cross(d, e2[None])
        a = np.einsum("mk,nmk->nm", e1, h)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = 1.0 / a
            s = o - A[None]
            u = f * np.einsum("nmk,nmk->nm", s, h)
            q = np.cross(s, e1[None])
            v = f * np.einsum("nmk,nmk->nm", np.broadcast_to(d, q.shape), q)
            t = f * np.einsum("mk,nmk->nm", e2, q)
            hit = (np.abs(a) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > min_distance)
        out[i:i + step] = np.where(hit, t, np.inf).min(axis=1)
    return out


def surface_distance_pruned(P: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """:func:`surface_distance` (exact), for many points and triangles: each point is measured
    exactly only against the triangles whose bounding balls come within its distance to the
    triangle of nearest centre (a k-d tree over the centres finds them)."""
    from scipy.spatial import cKDTree

    P = np.asarray(P, dtype=float).reshape(-1, 3)
    if not len(P):
        return np.zeros(0)
    tri = V[F]
    centres = tri.mean(axis=1)
    reach = np.linalg.norm(tri - centres[:, None], axis=-1).max(axis=1)
    typical = float(np.median(reach))
    if reach.max() > 4 * typical > 0:  # long triangles would widen every search: split them
        import trimesh

        Vs, Fs = trimesh.remesh.subdivide_to_size(V, F, max_edge=2 * typical, max_iter=30)
        tri = np.asarray(Vs, dtype=float)[np.asarray(Fs)]
        centres = tri.mean(axis=1)
        reach = np.linalg.norm(tri - centres[:, None], axis=-1).max(axis=1)
    tree = cKDTree(centres)
    _, first = tree.query(P)
    upper = point_triangle_distance(P, tri[first, 0], tri[first, 1], tri[first, 2])
    near = tree.query_ball_point(P, upper + reach.max() + 1e-12)
    rows = np.repeat(np.arange(len(P)), [len(n) for n in near])
    cols = np.concatenate([np.asarray(n, dtype=np.int64) for n in near])
    best = upper.copy()
    step = 2_000_000
    for i in range(0, len(rows), step):
        r, c = rows[i:i + step], cols[i:i + step]
        np.minimum.at(best, r, point_triangle_distance(P[r], tri[c, 0], tri[c, 1], tri[c, 2]))
    return cast(np.ndarray, best)


def distance_lower_bound(P: np.ndarray, tri: np.ndarray, resolution: float) -> np.ndarray:
    """A lower bound (n,) on each point's distance to the triangles ``tri`` (m×3×3), at most about
    ``resolution`` below the exact one: the triangles are split to edges of ``resolution`` and each
    counts as its centre's distance minus its largest corner distance from the centre (one k-d
    tree query per point)."""
    import trimesh
    from scipy.spatial import cKDTree

    P = np.asarray(P, dtype=float).reshape(-1, 3)
    if not len(P):
        return np.zeros(0)
    Vs, Fs = trimesh.remesh.subdivide_to_size(tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3),
                                              max_edge=resolution, max_iter=40)
    fine = np.asarray(Vs, dtype=float)[np.asarray(Fs)]
    centres = fine.mean(axis=1)
    reach = float(np.linalg.norm(fine - centres[:, None], axis=-1).max())
    d, _ = cKDTree(centres).query(P)
    return cast(np.ndarray, np.maximum(d - reach, 0.0))
