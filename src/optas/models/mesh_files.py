"""Mesh files named by a URDF: where ``package://``, ``file://`` and relative paths lead, and their triangles.

Used by the collision geometry (:mod:`optas.collision`) and the 3-D views (:mod:`optas.visualize`), so
both find the same file for the same ``<mesh filename=...>``. ``package://pkg/...`` is resolved through
``ROS_PACKAGE_PATH``, ``AMENT_PREFIX_PATH``/``CMAKE_PREFIX_PATH``, the ``share`` directories of installed
Python packages (e.g. ``example-robot-data``'s ``cmeel.prefix/share``) and the folders above the URDF file.
"""

from __future__ import annotations

import functools
import os
import re
import sys
from typing import List, Optional, Tuple, cast

import numpy as np


def _package_xml_name(directory: str) -> Optional[str]:
    path = os.path.join(directory, "package.xml")
    if not os.path.isfile(path):
        return None
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            m = re.search(r"<name>\s*([^<\s]+)\s*</name>", f.read())
    except OSError:
        return None
    return m.group(1) if m else None


def _ros_package_path_dirs(package: str) -> List[str]:
    found = []
    for root in filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)):
        if not os.path.isdir(root):
            continue
        # A ROS_PACKAGE_PATH entry is a package itself or a tree of packages.
        base_depth = root.rstrip(os.sep).count(os.sep)
        for d, subdirs, _ in os.walk(root):
            if os.path.basename(d) == package or _package_xml_name(d) == package:
                found.append(d)
                subdirs[:] = []
            elif d.count(os.sep) - base_depth >= 3:
                subdirs[:] = []
    return found


def _python_share_dirs() -> List[str]:
    """``share`` folders of installed Python packages (cmeel wheels, data_files) and prefixes."""
    roots = []
    for p in sys.path:
        if p and os.path.isdir(p):
            roots.append(os.path.join(p, "cmeel.prefix", "share"))
    for prefix in {sys.prefix, sys.base_prefix, getattr(sys, "exec_prefix", sys.prefix)}:
        roots.append(os.path.join(prefix, "share"))
    for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH"):
        for prefix in filter(None, os.environ.get(var, "").split(os.pathsep)):
            roots.append(os.path.join(prefix, "share"))
    return [r for r in dict.fromkeys(roots) if os.path.isdir(r)]


def package_dirs(package: str, urdf_dirname: Optional[str] = None) -> List[str]:
    """Candidate folders of a ROS package named ``package``, most specific first."""
    dirs = _ros_package_path_dirs(package)
    for share in _python_share_dirs():
        dirs.append(os.path.join(share, package))
    # A Python package of that name (e.g. meshes shipped inside a module).
    import importlib.util

    try:
        spec = importlib.util.find_spec(package.replace("-", "_"))
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        dirs.extend(spec.submodule_search_locations)
    # The folders above the URDF: the package may simply be the tree the URDF lives in.
    if urdf_dirname:
        d = os.path.abspath(urdf_dirname)
        while True:
            if os.path.basename(d) == package or _package_xml_name(d) == package:
                dirs.append(d)
            dirs.append(os.path.join(d, package))
            parent = os.path.dirname(d)
            if parent == d:
                break
            d = parent
    return [d for d in dict.fromkeys(dirs) if os.path.isdir(d)]


def resolve_mesh_filename(filename: str, urdf_dirname: Optional[str] = None) -> Tuple[Optional[str], List[str]]:
    """Find the file a URDF mesh ``filename`` names.

    Returns:
        ``(path, tried)``: the existing path or ``None``, and the places looked at.
    """
    tried: List[str] = []
    if filename.startswith("package://"):
        package, _, rel = filename[len("package://"):].partition("/")
        for d in package_dirs(package, urdf_dirname):
            candidate = os.path.join(d, rel)
            tried.append(candidate)
            if os.path.isfile(candidate):
                return candidate, tried
        if not tried:
            tried.append(f"no folder for package {package!r} (ROS_PACKAGE_PATH, Python share dirs, above the URDF)")
        return None, tried
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    filename = os.path.expanduser(filename)
    candidates = [filename] if os.path.isabs(filename) else []
    if not os.path.isabs(filename):
        if urdf_dirname:
            candidates.append(os.path.join(urdf_dirname, filename))
        candidates.append(os.path.abspath(filename))
    for c in candidates:
        tried.append(c)
        if os.path.isfile(c):
            return c, tried
    return None, tried


@functools.lru_cache(maxsize=256)
def mesh_triangles(path: str) -> Tuple[np.ndarray, np.ndarray]:
    """All triangles of a mesh file as one mesh, in the file's frame (node transforms applied).

    Returns:
        ``(vertices n×3, faces m×3)``, in the file's units (a URDF ``scale`` is not applied).

    Raises:
        ImportError: trimesh is not installed (with the command that installs it).
        ValueError: the file has no triangles, or trimesh cannot read it.
    """
    try:
        import trimesh
    except ImportError:
        raise ImportError(f"reading the mesh file {path!r} needs trimesh: pip install trimesh "
                          "(or pip install 'optas[collision]')") from None
    loaded = cast(trimesh.Scene, trimesh.load(path, force="scene", process=False))
    Vs, Fs, n = [], [], 0
    for node in loaded.graph.nodes_geometry:
        T, geom_name = loaded.graph[node]
        geom = loaded.geometry[geom_name]
        faces = np.asarray(getattr(geom, "faces", np.zeros((0, 3))), dtype=np.int64)
        if faces.size == 0:
            continue  # point clouds and paths in a mesh file hold no surface
        Vs.append(np.asarray(geom.vertices, dtype=float) @ T[:3, :3].T + T[:3, 3])
        Fs.append(faces + n)
        n += len(Vs[-1])
    if not Fs:
        raise ValueError(f"{path}: no triangles in the file")
    return np.vstack(Vs), np.vstack(Fs)
