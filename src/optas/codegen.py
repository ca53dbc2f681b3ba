"""Compiled evaluation of CasADi functions, cached on disk.

:func:`compile_function` generates C code for a ``casadi.Function``, compiles
it with the system C compiler into a shared library named by a hash of the
function (its serialised expression graph, the CasADi version and the
compiler flags), and loads it with ``casadi.external``. A second run with the
same problem finds the library and does not recompile. Without a compiler
the function is returned as it is (interpreted), with a warning — compiling
is never needed for correctness.

The cache lives in ``$OPTAS_CACHE_DIR`` or ``~/.cache/optas``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path
from typing import Optional, Sequence

import casadi as cs

DEFAULT_FLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Directory of compiled functions (created on demand)."""
    root = os.environ.get("OPTAS_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "optas")
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def find_compiler() -> Optional[str]:
    """The C compiler to use (``$CC``, else gcc, cc or clang), or ``None``."""
    for candidate in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def function_hash(f: cs.Function, flags: Sequence[str] = DEFAULT_FLAGS) -> str:
    """Hex digest identifying ``f``'s expression graph, CasADi version and flags."""
    h = hashlib.sha256()
    h.update(f.serialize().encode())
    h.update(cs.__version__.encode())
    h.update(" ".join(flags).encode())
    return h.hexdigest()[:20]


def _build_library(functions: Sequence[cs.Function], key: str, stem: str, flags: Sequence[str],
                   verbose: bool) -> Optional[Path]:
    """Generate ``functions`` into one C file and compile it to ``<cache>/<stem>_<key>.so`` (reused when present)."""
    compiler = find_compiler()
    if compiler is None:
        warnings.warn(f"optas: no C compiler found (set CC or install gcc); running {stem!r} interpreted",
                      RuntimeWarning, stacklevel=3)
        return None
    library = cache_dir() / f"{stem}_{key}.so"
    if library.exists():
        return library
    with tempfile.TemporaryDirectory(prefix="optas_cg_") as tmp:
        source = f"{stem}_{key}.c"
        cg = cs.CodeGenerator(source, {"with_header": False})
        for f in functions:
            cg.add(f)
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            cg.generate()
        finally:
            os.chdir(cwd)
        partial = Path(tmp) / f"{stem}_{key}.so"
        cmd = [compiler, *flags, os.path.join(tmp, source), "-o", str(partial), "-lm"]
        result = subprocess.run(cmd, capture_output=True, text=True)
        if result.returncode != 0:
            warnings.warn(f"optas: compiling {stem!r} failed ({result.stderr.strip()[:300]}); running it "
                          "interpreted", RuntimeWarning, stacklevel=3)
            return None
        # Atomic publish so two processes compiling the same function never see half a file.
        tmp_target = library.with_suffix(f".{os.getpid()}.tmp")
        shutil.copyfile(partial, tmp_target)
        os.replace(tmp_target, library)
        if verbose:
            print(f"optas: compiled {stem!r} -> {library}")
    return library


def compile_function(f: cs.Function, flags: Sequence[str] = DEFAULT_FLAGS, verbose: bool = False) -> cs.Function:
    """Return a compiled twin of ``f`` (same inputs and outputs), from the disk cache when present."""
    library = _build_library([f], function_hash(f, flags), f.name(), flags, verbose)
    return f if library is None else cs.external(f.name(), str(library))


def compiled_nlp(x: cs.SX, p: cs.SX, f: cs.SX, g: cs.SX, flags: Sequence[str] = ("-O1", "-fPIC", "-shared"),
                 verbose: bool = False) -> Optional[dict]:
    """An NLP ``{"x", "p", "f", "g"}`` (MX) whose cost and constraints are one compiled function.

    The library also holds that function's Jacobian and the Jacobian of its
    Jacobian under CasADi's ``jac_<name>`` naming, so an NLP plugin's
    gradients, constraint Jacobians and exact Lagrangian Hessians are all
    evaluated as native code. ``None`` when nothing could be compiled.
    ``-O1``: the second derivatives of e.g. a manipulability term are large C
    files, and ``-O2`` costs minutes of compile time for a few percent.
    """
    probe = cs.Function("optas_nlp", [x, p], [f, g], ["x", "p"], ["f", "g"])
    key = function_hash(probe, flags)
    name = f"optas_nlp_{key}"
    F = cs.Function(name, [x, p], [f, g], ["x", "p"], ["f", "g"])
    J = F.jacobian()
    H = J.jacobian()
    library = _build_library([F, J, H], key, "optas_nlp", flags, verbose)
    if library is None:
        return None
    external = cs.external(name, str(library))
    X = cs.MX.sym("x", x.numel())
    P = cs.MX.sym("p", p.numel())
    fe, ge = external(X, P)
    return {"x": X, "p": P, "f": fe, "g": ge}
