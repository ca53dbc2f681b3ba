"""A link's ``<collision>`` elements as balls in the link frame.

URDF spheres are kept exactly. Boxes, cylinders and meshes (STL, OBJ, DAE, ``package://`` paths
resolved as the 3-D view resolves them) become triangle meshes — a box exactly, a cylinder as the
prism *around* it, a mesh with its URDF ``scale`` — covered by balls with
:func:`~optas.collision.sphere_fit.fit_spheres`; triangles already inside one of the link's URDF
spheres need no ball of their own.
"""

from __future__ import annotations

import functools
import os
from typing import Any, List, NamedTuple, Optional, Tuple

import numpy as np

from ..exceptions import OptasError
from ..models.kinematic_tree import origin_matrix
from ..models.mesh_files import mesh_triangles, resolve_mesh_filename
from .sphere_fit import LinkFit, SphereSet, fit_link

#: sides of the prism that stands in for a URDF cylinder (it holds the cylinder: its faces touch it)
CYLINDER_SIDES = 24


class MeshFileNotFoundError(OptasError, FileNotFoundError):
    """A collision mesh file that cannot be found or read.

    Attributes:
        link: the URDF link.
        filename: the file as the URDF names it.
        tried: the paths looked at.
    """

    def __init__(self, message: str, link: str, filename: str, tried: List[str]):
        super().__init__(message)
        self.link, self.filename, self.tried = link, filename, list(tried)


class MissingGeometryError(OptasError, ValueError):
    """A link asked for by name that has no ``<collision>`` geometry."""


class LinkBalls(NamedTuple):
    """The balls of one link, in the link frame.

    Attributes:
        centers: (n, 3) centres (m, link frame).
        radii: (n,) radii (m).
        exact: (n,) True for a ball that is a URDF sphere itself.
        sources: what the link's geometry came from (mesh files, ``"box"``, ``"cylinder"``, ``"sphere"``).
    """

    centers: np.ndarray
    radii: np.ndarray
    exact: np.ndarray
    sources: Tuple[str, ...]


def collision_elements(link: Any) -> list:
    """The ``<collision>`` elements of a ``urdf_parser_py`` link that have a geometry."""
    elements = list(getattr(link, "collisions", None) or [])
    if not elements and getattr(link, "collision", None) is not None:
        elements = [link.collision]
    return [c for c in elements if c is not None and c.geometry is not None]


def _origin(element: Any) -> np.ndarray:
    o = element.origin
    return origin_matrix(None if o is None else o.xyz, None if o is None else o.rpy)


def _prism(radius: float, length: float, sides: int = CYLINDER_SIDES) -> Tuple[np.ndarray, np.ndarray]:
    """A closed prism along z around the cylinder of ``radius`` and ``length`` (its faces touch it)."""
    R = radius / np.cos(np.pi / sides)
    a = 2 * np.pi * (np.arange(sides) + 0.5) / sides
    ring = np.c_[R * np.cos(a), R * np.sin(a)]
    V = np.vstack([np.c_[ring, np.full(sides, -length / 2)], np.c_[ring, np.full(sides, length / 2)],
                   [[0, 0, -length / 2], [0, 0, length / 2]]])
    F = []
    for i in range(sides):
        j = (i + 1) % sides
        F += [[i, j, sides + j], [i, sides + j, sides + i], [2 * sides, j, i], [2 * sides + 1, sides + i, sides + j]]
    return V, np.asarray(F, dtype=np.int64)


def _box(size: Any) -> Tuple[np.ndarray, np.ndarray]:
    h = np.asarray(size, dtype=float) / 2
    V = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * h
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], dtype=np.int64)
    return V, F


def _fitted(solids: tuple, exact_bytes: bytes, tolerance: float) -> LinkFit:
    """Balls of a link's solids, fitted."""
    meshes = []
    for kind, spec, T_bytes in solids:
        T = np.frombuffer(T_bytes).reshape(4, 4)
        if kind == "mesh":
            path, scale, _mtime = spec
            V, F = mesh_triangles(path)
            V = V * np.asarray(scale)
        elif kind == "box":
            V, F = _box(spec)
        else:
            V, F = _prism(*spec)
        meshes.append((V @ T[:3, :3].T + T[:3, 3], F))
    e = np.frombuffer(exact_bytes).reshape(-1, 4)
    convex = [kind != "mesh" or None for kind, _, _ in solids]  # boxes and prisms are
    return fit_link(meshes, tolerance, SphereSet(e[:, :3], e[:, 3]) if len(e) else None, convex=convex)


@functools.lru_cache(maxsize=256)
def _fitted_cached(solids: tuple, exact_bytes: bytes, tolerance: float) -> LinkFit:
    """:func:`_fitted`, kept on disk across processes (:mod:`optas.collision.fit_cache`)."""
    from .fit_cache import cached_fit, fit_key

    return cached_fit(fit_key(solids, exact_bytes, tolerance), lambda: _fitted(solids, exact_bytes, tolerance))


def link_balls(link: Any, urdf_dirname: Optional[str], tolerance: float) -> Optional[LinkBalls]:
    """The balls of a ``urdf_parser_py`` link (``None`` when it has no collision geometry).

    Raises:
        MeshFileNotFoundError: a mesh file that is missing or unreadable (with the paths tried).
    """
    elements = collision_elements(link)
    if not elements:
        return None
    spheres, sources = [], []
    others: List[Tuple[str, Any, np.ndarray]] = []
    for element in elements:
        g, T = element.geometry, _origin(element)
        kind = type(g).__name__.lower()
        if kind == "sphere":
            spheres.append(np.r_[T[:3, 3], float(g.radius)])
            sources.append("sphere")
        elif kind == "box":
            others.append(("box", tuple(float(s) for s in g.size), T))
            sources.append("box")
        elif kind == "cylinder":
            others.append(("cylinder", (float(g.radius), float(g.length)), T))
            sources.append("cylinder")
        elif kind == "mesh":
            path, tried = resolve_mesh_filename(g.filename, urdf_dirname)
            if path is None:
                raise MeshFileNotFoundError(
                    f"link {link.name!r}: collision mesh {g.filename!r} not found; looked in: {', '.join(tried)}",
                    link.name, g.filename, tried)
            scale = np.asarray(g.scale if g.scale is not None else (1.0, 1.0, 1.0), dtype=float)
            scale = np.repeat(scale, 3) if scale.size == 1 else scale
            others.append(("mesh", (path, tuple(scale.tolist()), os.path.getmtime(path)), T))
            sources.append(path)
        else:
            raise MissingGeometryError(f"link {link.name!r}: collision geometry {type(g).__name__} is not supported "
                                       "(expected sphere, box, cylinder or mesh)")
    for s in spheres:
        if not s[3] >= 0:
            raise ValueError(f"link {link.name!r}: collision sphere radius must be ≥ 0, got {s[3]}")
    exact = np.asarray(spheres, dtype=float).reshape(-1, 4)
    if not others:
        return LinkBalls(exact[:, :3], exact[:, 3], np.ones(len(exact), bool), tuple(sources))
    try:
        fit = _fitted_cached(tuple((k, spec, T.tobytes()) for k, spec, T in others), exact.tobytes(),
                             float(tolerance))
    except (OSError, ValueError) as e:
        meshes = [str(spec[0]) for k, spec, _ in others if k == "mesh"]
        if not meshes:
            raise
        raise MeshFileNotFoundError(f"link {link.name!r}: cannot read collision mesh {meshes[0]!r}: {e}",
                                    link.name, meshes[0], meshes) from None
    return LinkBalls(fit.centers, fit.radii, fit.exact, tuple(sources))
