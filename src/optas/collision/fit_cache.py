"""Fitted balls kept on disk, so a robot's geometry is fitted once per machine, not once per process.

Fitting the balls of a mesh link takes about a second (the LWR: 4–9 s in all, the UR5 15–22 s). The
fit is a pure function of the link's solids (their triangles, transforms and scales), its URDF
spheres, the tolerance and the fitting code itself, so it is cached under a hash of all of them —
mesh files by their content, the code by its source — in the compile cache
(:func:`optas.codegen.cache_dir`), under the same rules as compiled code: written 0600 through a
temporary name, read only from a private directory and file. A planted file could make the cover
smaller than the link (a robot that hits what it was told to avoid), so it is treated as absent.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..codegen import read_private, usable_cache_dir, write_private
from .sphere_fit import LinkFit

#: the modules whose code decides a fit (the solids' triangles, the balls), by file: a change to one
#: is a new key, never a stale fit (read as files: link_geometry imports this module)
FITTING_CODE = ("collision/sphere_fit.py", "collision/link_geometry.py", "collision/triangles.py",
                "models/mesh_files.py")


def _code_digest() -> bytes:
    digest = hashlib.sha256()
    for name in FITTING_CODE:
        digest.update((Path(__file__).parents[1] / name).read_bytes())
    return digest.digest()


def fit_key(solids: tuple, exact_bytes: bytes, tolerance: float) -> str:
    """The cache key of a link's fit (``solids``: ``(kind, spec, transform bytes)``, as
    :func:`~optas.collision.link_geometry.link_balls` gives them; a mesh's spec starts with its path)."""
    digest = hashlib.sha256(_code_digest())
    digest.update(repr(float(tolerance)).encode())
    digest.update(exact_bytes)
    for kind, spec, T_bytes in solids:
        digest.update(kind.encode())
        digest.update(T_bytes)
        if kind == "mesh":
            path, scale = spec[0], spec[1]
            digest.update(hashlib.sha256(Path(path).read_bytes()).digest())
            digest.update(repr(tuple(scale)).encode())
        else:
            digest.update(repr(spec).encode())
    return digest.hexdigest()


def cached_fit(key: str, fit: Callable[[], LinkFit]) -> LinkFit:
    """The fit stored under ``key``, or ``fit()``, stored there (nothing stored where the cache is unsafe)."""
    root = usable_cache_dir()
    path: Optional[Path] = root / f"balls-{key[:32]}.npz" if root is not None else None
    data = read_private(path) if path is not None else None
    if data is not None:
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                return LinkFit(z["centers"], z["radii"], z["exact"].astype(bool))
        except (OSError, ValueError, KeyError):  # a torn or foreign file: fitted again, and replaced
            pass
    result = fit()
    if path is not None:
        out = io.BytesIO()
        np.savez(out, centers=result.centers, radii=result.radii, exact=result.exact)
        try:
            write_private(path, out.getvalue())
        except OSError:  # a full or read-only disk costs the next process a fit, nothing more
            pass
    return result
