"""Compiled evaluation of CasADi functions, cached on disk.

:func:`compile_function` generates C code for a ``casadi.Function``, compiles
it with the system C compiler into a shared library named by a hash of the
function (its serialised expression graph, the CasADi version and the
compiler flags), and loads it with ``casadi.external``. A second run with the
same problem finds the library and does not recompile. Without a compiler
the function is returned as it is (interpreted), with a warning — compiling
is never needed for correctness.

The cache lives in ``$OPTAS_CACHE_DIR`` or ``~/.cache/optas``. Problem functions
are compiled for this CPU (``-march=native`` where the compiler takes it), so
the cache key includes the CPU's identity.

Anyone who can write to the cache could plant a library under a name they
computed, so the cache is treated like ssh's keys: optas makes it (and any
missing parent) with mode 0700 and writes every file 0600, through a temporary
name and an atomic ``os.replace``; it loads nothing from a directory another
user owns or others may write to (:class:`~optas.exceptions.UnsafeCacheError`
from :func:`cache_dir`; the compile paths warn once with
:class:`~optas.exceptions.UnsafeCacheWarning` and run interpreted), and a file
in the cache that is not the user's or that others may write to is treated as
absent (built again and replaced).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import platform
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, Iterator, Optional, Sequence, Set, Tuple

import casadi as cs

from .exceptions import UnsafeCacheError, UnsafeCacheWarning

DEFAULT_FLAGS = ("-O2", "-fPIC", "-shared")
NATIVE_FLAG = "-march=native"
#: names :func:`inline_math_helpers` in every library's cache key (a change to it must get a new name)
GENERATED_SOURCE_PATCH = "optas-inline-math-2"

#: CasADi's generated scalar helpers, which generated expressions and solver loops call for every
#: entry: ``(name, its arguments, exact body)``. fmax and fmin keep C99's NaN rule (a NaN argument
#: gives the other one) without libm's call. ``casadi_sq`` stays a call: inlined, its product fused
#: with the next addition (FMA, under -march=native) and rounded once instead of twice, and real-time
#: steps over HPIPM from a zero seed then drifted 1e-2 from the interpreted plugin's within 15 steps.
_MATH_HELPERS = (
    ("fabs", "casadi_real x", "return fabs(x);"),
    ("fmax", "casadi_real x, casadi_real y", "return (x > y || y != y) ? x : y;"),
    ("fmin", "casadi_real x, casadi_real y", "return (x < y || y != y) ? x : y;"),
)


def inline_math_helpers(source: str) -> str:
    """``source`` (CasADi-generated C) with its scalar helpers ``casadi_fabs``, ``casadi_fmax`` and
    ``casadi_fmin`` defined ``static`` and always inlined.

    CasADi defines them with external linkage, so in a shared library every call stays a call
    (and fmax a second one, into libm), even at -O2: gcc may not inline a function another library
    could interpose. Generated expressions call them for every entry; on the arm MPC's real-time
    loop the calls took 6 % of the cycle, with the same answers. A helper not defined as CasADi
    writes it stays as it is.
    """
    for name, args, body in _MATH_HELPERS:
        # CasADi's definition: its closing brace starts a line
        definition = re.compile(rf"^casadi_real casadi_{name}\({args}\) \{{\n.*?^\}}\n", re.M | re.S)
        source = definition.sub(f"static inline __attribute__((always_inline)) casadi_real casadi_{name}({args}) "
                                f"{{ {body} }}\n", source, count=1)
    return source


def cache_dir() -> Path:
    """Directory of compiled functions, created (mode 0700) on demand.

    Raises :class:`~optas.exceptions.UnsafeCacheError` when another user owns it or its group or
    others may write to it (not checked where there is no ``os.getuid``: Windows).
    """
    root = os.environ.get("OPTAS_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "optas")
    path = Path(root)
    missing = []
    parent = path
    while not parent.exists() and parent != parent.parent:
        missing.append(parent)
        parent = parent.parent
    for directory in reversed(missing):
        try:
            directory.mkdir(mode=0o700)
        except FileExistsError:  # made meanwhile by another process; checked below like any other
            pass
    check_private_dir(path)
    return path


def check_private_dir(path: Path) -> None:
    """Raise :class:`~optas.exceptions.UnsafeCacheError` unless ``path`` is a directory of this user's
    that neither its group nor others may write to."""
    if not hasattr(os, "getuid"):  # Windows: no uid, and its mode bits do not say who may write
        return
    info = os.stat(path)
    uid, mode = os.getuid(), stat.S_IMODE(info.st_mode)
    if not stat.S_ISDIR(info.st_mode):
        raise UnsafeCacheError(f"optas: the compile cache {path} is not a directory; set OPTAS_CACHE_DIR "
                               "to a directory of your own")
    if info.st_uid != uid:
        raise UnsafeCacheError(
            f"optas: the compile cache {path} is owned by uid {info.st_uid}, not by you (uid {uid}), so its "
            "libraries are not loaded; set OPTAS_CACHE_DIR to a directory of your own")
    if mode & 0o022:
        raise UnsafeCacheError(
            f"optas: the compile cache {path} is group- or world-writable (mode {oct(mode)}), so anyone could "
            f"plant a library there and its libraries are not loaded; run `chmod 700 {path}` or set "
            "OPTAS_CACHE_DIR to a private directory")


def _private_dir(path: Path) -> bool:
    try:
        check_private_dir(path)
    except (UnsafeCacheError, FileNotFoundError):
        return False
    return True


def _private_file(path: Path) -> bool:
    """``path`` is a regular file of this user's that neither its group nor others may write to."""
    try:
        info = os.lstat(path)  # a symbolic link is not followed: it counts as absent
    except OSError:
        return False
    if not stat.S_ISREG(info.st_mode):
        return False
    return not hasattr(os, "getuid") or (info.st_uid == os.getuid() and not info.st_mode & 0o022)


def write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` (mode 0600) through a temporary name in its directory, atomically:
    readers see the old file or the whole new one, never a part, and never a file others may write."""
    descriptor, partial = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(descriptor, "wb") as out:
            out.write(data)
        os.replace(partial, path)
    except BaseException:
        Path(partial).unlink(missing_ok=True)
        raise


def read_private(path: Path) -> Optional[bytes]:
    """The bytes of ``path`` when it is a regular file of this user's that neither its group nor others
    may write to, in a directory of the same kind; else ``None`` (treated as absent, never read)."""
    if not (_private_dir(path.parent) and _private_file(path)):
        return None
    try:
        return path.read_bytes()
    except OSError:
        return None


def usable_cache_dir() -> Optional[Path]:
    """:func:`cache_dir`, or ``None`` (with one :class:`~optas.exceptions.UnsafeCacheWarning` per
    message) when it is unsafe: for what is only ever a cache, which its caller then computes."""
    return _usable_cache_dir()


#: the unsafe-cache warnings given in this process (each once: a setup compiles several libraries)
_WARNED: Set[str] = set()


def _usable_cache_dir() -> Optional[Path]:
    """:func:`cache_dir`, or ``None`` (warned once per message) when it is unsafe: compiled code is
    never needed for correctness, so the caller runs interpreted."""
    try:
        return cache_dir()
    except UnsafeCacheError as error:
        if str(error) not in _WARNED:
            _WARNED.add(str(error))
            warnings.warn(f"{error}; running interpreted", UnsafeCacheWarning, stacklevel=4)
        return None


def find_compiler() -> Optional[str]:
    """The C compiler to use (``$CC``, else gcc, cc or clang), or ``None``."""
    for candidate in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


@functools.cache
def _compiler_takes(compiler: str, flag: str) -> bool:
    with tempfile.TemporaryDirectory(prefix="optas_cc_") as tmp:
        source = os.path.join(tmp, "probe.c")
        Path(source).write_text("double f(double x) { return x * x; }\n")
        result = subprocess.run([compiler, flag, "-c", source, "-o", os.path.join(tmp, "probe.o")],
                                capture_output=True)
        return result.returncode == 0


#: above this many instructions in all, problem functions are compiled with ``-O1`` (see :func:`nlp_flags`)
LARGE_CODE = 20_000

#: flags for generated functions thousands of lines long (large problems, mapped step functions).
#: gcc's dominator optimisations rewrite such a function's SSA form again and again, superlinear in its
#: length; without them the code runs as fast and compiles much sooner (measured: the arm MPC's library
#: 11.9 → 7.6 s; mapped step functions, T = 200: 14–18 → 4 s, T = 800: about 600 → 10 s)
LARGE_FUNCTION_FLAGS = ("-O1", "-fno-tree-dominator-opts", "-fPIC", "-shared")


def nlp_flags(instructions: int = 0) -> Tuple[str, ...]:
    """Compiler flags for problem functions of ``instructions`` CasADi instructions in all.

    Small ones: ``-O2``, and ``-march=native`` when the compiler takes it. Measured on the
    manipulability Hessian of the fig-8 benchmark: native code is about 35 % smaller and its
    evaluation inside the solver loop about 30 % faster, because a function that size runs from
    the instruction cache's misses; ``-O3`` adds nothing. Large ones (over :data:`LARGE_CODE`):
    :data:`LARGE_FUNCTION_FLAGS` (``-O1``), which gcc compiles in a quarter of the time of ``-O2`` and
    which runs as fast there: the arm MPC of benchmarks/cases/arm_mpc.py (T = 20, 56k instructions)
    compiles in 8 s instead of 31–34 s, its Lagrangian Hessian evaluates in 160 µs against 204 µs
    (-O2) and 263 µs (-O2 native).
    """
    if instructions > LARGE_CODE:
        return LARGE_FUNCTION_FLAGS
    compiler = find_compiler()
    native = compiler is not None and _compiler_takes(compiler, NATIVE_FLAG)
    return ("-O2", *((NATIVE_FLAG,) if native else ()), "-fPIC", "-shared")


@functools.cache
def _cpu_identity() -> str:
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        wanted = [ln for ln in lines if ln.startswith(("model name", "flags"))]
        return "\n".join(dict.fromkeys(wanted))  # one copy per distinct line (every core repeats them)
    except OSError:
        return platform.processor() or platform.machine()


def machine_id(flags: Sequence[str]) -> str:
    """What besides the source decides the machine code: the CPU, when compiling for it."""
    return _cpu_identity() if NATIVE_FLAG in flags else platform.machine()


def function_hash(f: cs.Function, flags: Sequence[str] = DEFAULT_FLAGS, extra: Sequence[str] = ()) -> str:
    """Hex digest identifying ``f``'s expression graph (and ``extra`` text), CasADi version, flags
    and, for native code, the CPU."""
    h = hashlib.sha256()
    h.update(f.serialize().encode())
    for text in extra:
        h.update(text.encode())
    h.update(cs.__version__.encode())
    h.update(" ".join(flags).encode())
    h.update(machine_id(flags).encode())
    h.update(GENERATED_SOURCE_PATCH.encode())
    return h.hexdigest()[:20]


def library_name(f: cs.Function, flags: Sequence[str] = DEFAULT_FLAGS, extra: Sequence[str] = ()) -> str:
    """File name, in :func:`cache_dir`, of ``f``'s library (what :func:`compile_function` loads)."""
    return f"{f.name()}_{function_hash(f, flags, extra)}.so"


#: a compile that takes longer than this (s) is said on standard error, when it starts and when it ends
SAY_COMPILES_AFTER = 1.0


@contextlib.contextmanager
def _said_if_slow(stem: str, source_bytes: int, directory: Path) -> Iterator[None]:
    """Say a compile that outlasts :data:`SAY_COMPILES_AFTER` (what, where it is cached, how long),
    so that a first run that waits for gcc never looks hung; quick ones (most) are never said.
    ``OPTAS_QUIET=1`` silences it."""
    if os.environ.get("OPTAS_QUIET"):
        yield
        return
    start = time.perf_counter()
    said = threading.Event()

    def say() -> None:
        said.set()
        sys.stderr.write(f"optas: compiling {stem} ({source_bytes / 1e6:.1f} MB of C) for this problem and CPU, "
                         f"once: the library is kept in {directory} ...\n")
        sys.stderr.flush()

    timer = threading.Timer(SAY_COMPILES_AFTER, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if said.is_set():
            sys.stderr.write(f"optas: compiled {stem} in {time.perf_counter() - start:.1f} s\n")
            sys.stderr.flush()


def _build_library(functions: Sequence[cs.Function], key: str, stem: str, flags: Sequence[str],
                   verbose: bool, patch: Optional[Callable[[str], str]] = None,
                   libraries: Sequence[str] = (), write_source: Optional[Callable[[str], None]] = None
                   ) -> Optional[Path]:
    """Generate ``functions`` into one C file and compile it to ``<cache>/<stem>_<key>.so`` (reused when present).

    ``patch`` rewrites the generated source before it is compiled (it raises ``ValueError`` when the
    source is not what it expects; nothing is compiled then); its identity must be part of ``key``.
    ``write_source(filename)``, when given, writes the source instead (in the working directory).
    """
    compiler = find_compiler()
    if compiler is None:
        warnings.warn(f"optas: no C compiler found (set CC or install gcc); running {stem!r} interpreted",
                      RuntimeWarning, stacklevel=3)
        return None
    directory = _usable_cache_dir()
    if directory is None:
        return None
    library = directory / f"{stem}_{key}.so"
    if _private_file(library):
        return library
    # absent, or writable by others (or not this user's): built again and replaced, never loaded
    with tempfile.TemporaryDirectory(prefix="optas_cg_") as tmp:
        source = f"{stem}_{key}.c"
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            if write_source is not None:
                write_source(source)
            else:
                cg = cs.CodeGenerator(source, {"with_header": False})
                for f in functions:
                    cg.add(f)
                cg.generate()
        finally:
            os.chdir(cwd)
        path = Path(tmp) / source
        text = inline_math_helpers(path.read_text())
        path.write_text(patch(text) if patch is not None else text)
        partial = Path(tmp) / f"{stem}_{key}.so"
        cmd = [compiler, *flags, os.path.join(tmp, source), "-o", str(partial), *libraries, "-lm"]
        with _said_if_slow(stem, path.stat().st_size, directory):
            result = subprocess.run(cmd, capture_output=True, text=True)
        if result.returncode != 0:
            warnings.warn(f"optas: compiling {stem!r} failed ({result.stderr.strip()[:300]}); running it "
                          "interpreted", RuntimeWarning, stacklevel=3)
            return None
        write_private(library, partial.read_bytes())
        if verbose:
            print(f"optas: compiled {stem!r} -> {library}")
    return library


def compile_function(f: cs.Function, flags: Sequence[str] = DEFAULT_FLAGS, verbose: bool = False,
                     patch: Optional[Callable[[str], str]] = None, patch_id: str = "",
                     libraries: Sequence[str] = (), plugin_options: Optional[dict] = None) -> cs.Function:
    """Return a compiled twin of ``f`` (same inputs and outputs), from the disk cache when present.

    ``patch`` (named ``patch_id`` in the cache key) rewrites the generated source: see :func:`_build_library`.
    ``libraries``: archives linked after the source (what a plugin's generated calls need:
    :func:`plugin_build_needs`). ``plugin_options``: the options of the plugins ``f`` calls, part
    of the cache key (:func:`options_key`).
    """
    extra = (((patch_id,) if patch else ()) + tuple(libraries)
             + ((options_key(plugin_options),) if plugin_options is not None else ()))
    library = _build_library([f], function_hash(f, flags, extra), f.name(), flags, verbose, patch, libraries)
    return f if library is None else cs.external(f.name(), str(library))


def compiled_c_source(stem: str, source: str, flags: Sequence[str] = ()) -> Optional[Path]:
    """C ``source`` of optas's own (no CasADi function) compiled into a cached library, with ``flags``
    besides the default ones: its path, or ``None`` without a C compiler (quietly: the caller has
    another way) or when the compile failed (quietly too)."""
    if find_compiler() is None:
        return None
    all_flags = (*DEFAULT_FLAGS, *flags)
    h = hashlib.sha256(source.encode())
    h.update(" ".join(all_flags).encode())
    h.update(machine_id(all_flags).encode())

    def write(filename: str) -> None:
        Path(filename).write_text(source)

    with warnings.catch_warnings():
        # "compiling ... failed": the caller falls back (an UnsafeCacheWarning still shows)
        warnings.simplefilter("ignore", RuntimeWarning)
        return _build_library([], h.hexdigest()[:20], stem, all_flags, False, write_source=write)


def _daqp_build_needs() -> Optional[Tuple[Tuple[str, ...], Tuple[str, ...]]]:
    root = Path(cs.__file__).parent
    include, archive = root / "include", root / "libdaqpstat.a"
    if not ((include / "daqp" / "api.h").exists() and archive.exists()):
        return None
    return (f"-I{include}",), (str(archive),)


def _hpipm_build_needs() -> Optional[Tuple[Tuple[str, ...], Tuple[str, ...]]]:
    # linked to the very files CasADi's own HPIPM plugin loads (found again by their path at run time), so
    # that one HPIPM and one BLASFEO serve both in a process
    root = Path(cs.__file__).parent
    include = root / "include"
    needed = (include / "hpipm_d_ocp_qp_ipm.h", include / "blasfeo.h", root / "libhpipm.so", root / "libblasfeo.so")
    if not all(path.exists() for path in needed):
        return None
    return (f"-I{include}",), (f"-L{root}", f"-Wl,-rpath,{root}", "-lhpipm", "-lblasfeo")


#: plugins whose generated code calls a library of their own: ``() → (compiler flags, libraries)``, or
#: ``None`` where it is missing. DAQP's headers and static library, HPIPM's headers and shared
#: libraries (with BLASFEO's) come in CasADi's wheel.
_PLUGIN_BUILD_NEEDS: Dict[str, Callable[[], Optional[Tuple[Tuple[str, ...], Tuple[str, ...]]]]] = {
    "daqp": _daqp_build_needs,
    "hpipm": _hpipm_build_needs,
}


def plugin_build_needs(plugin: str) -> Optional[Tuple[Tuple[str, ...], Tuple[str, ...]]]:
    """Extra compiler flags and libraries for generated code that calls ``plugin`` (``None``: not here)."""
    needs = _PLUGIN_BUILD_NEEDS.get(plugin)
    return ((), ()) if needs is None else needs()


#: NLP plugins that take their derivative functions as options: option → the plugin's own
#: function of that role. Compiling exactly those (derivatives in ``x`` only) is much smaller
#: than compiling a Jacobian of the Jacobian in ``x`` and ``p`` for the plugin to pick from.
_SEPARATE_DERIVATIVES = {"grad_f": "nlp_grad_f", "jac_g": "nlp_jac_g", "hess_lag": "nlp_hess_l"}
PLUGIN_DERIVATIVES: Dict[str, Dict[str, str]] = {
    "sqpmethod": {"jac_fg": "nlp_jac_fg", "hess_lag": "nlp_hess_l"},
    "ipopt": _SEPARATE_DERIVATIVES,
    "bonmin": _SEPARATE_DERIVATIVES,
    "feasiblesqpmethod": _SEPARATE_DERIVATIVES,
}


@dataclass
class CompiledNLP:
    """An NLP whose functions are native code: pass ``nlp`` and ``options`` to ``casadi.nlpsol``."""

    nlp: dict  #: ``{"x", "p", "f", "g"}`` in MX, around the compiled cost and constraints
    options: Dict[str, cs.Function] = field(default_factory=dict)  #: compiled derivative functions


def _plugin_derivatives(plugin: Optional[str], nlp: dict, plugin_options: dict) -> Dict[str, cs.Function]:
    """The derivative functions ``plugin`` would build for ``nlp`` itself, for the options it accepts.

    An interpreted twin of the plugin is created (cheap for SX) and asked for its own
    functions, so signatures and sparsity are exactly what the plugin expects, and options
    such as a quasi-Newton Hessian (no ``nlp_hess_l`` then) are honoured.
    """
    roles = PLUGIN_DERIVATIVES.get(plugin or "", {})
    wanted = {option: fname for option, fname in roles.items() if option not in plugin_options}
    if not wanted:
        return {}
    twin = cs.nlpsol("optas_twin", plugin, nlp, dict(plugin_options))
    found = {}
    for option, fname in wanted.items():
        try:
            found[option] = twin.get_function(fname)
        except RuntimeError:
            continue  # the plugin does not use this function with these options
    return found


def _renamed(f: cs.Function, name: str) -> cs.Function:
    args = f.sx_in()
    return cs.Function(name, args, f.call(args), f.name_in(), f.name_out())


#: flags of a plugin's generated dependencies over mapped step functions: about 2 MB of C at T = 200 and
#: 9 MB at T = 800, mostly a few very long functions (the glue around the maps); fatrop's solve at T = 200
#: is 0.06 s with these flags or with plain -O1
DEPENDENCY_FLAGS = LARGE_FUNCTION_FLAGS


def compiled_dependencies(key_function: cs.Function, make_nlp: Callable[[], dict], plugin: str,
                          plugin_options: dict, tag: str = "", verbose: bool = False) -> Optional[Path]:
    """Every function ``plugin`` builds for the NLP ``make_nlp()`` (CasADi's ``generate_dependencies``),
    compiled into one cached library; its path, for ``casadi.nlpsol(name, plugin, str(path), options)``
    (``None``: no compiler, or the compile failed).

    The library is keyed by ``key_function`` (what the NLP is made from, with ``tag`` naming how),
    the plugin and the options that shape its functions (printing options do not), so that a cached
    library is found without making the NLP. Made for the mapped step functions of
    :mod:`optas.stage_functions`, whose own derivatives are small; any plugin, fatrop included,
    loads them this way.
    """
    shaping = {k: v for k, v in plugin_options.items() if "print" not in k and k not in _RUNTIME_OPTIONS}
    key = function_hash(key_function, DEPENDENCY_FLAGS,
                        ["dependencies", tag, plugin, repr(sorted(shaping.items()))])

    def write(source: str) -> None:
        twin = cs.nlpsol("optas_nlp_twin", plugin, make_nlp(), dict(plugin_options, error_on_fail=False))
        twin.generate_dependencies(source)

    return _build_library([], key, "optas_deps", DEPENDENCY_FLAGS, verbose, write_source=write)


def options_key(options: dict) -> str:
    """``options`` as cache-key text. A plugin call's serialized form, which :func:`function_hash`
    reads, does not hold every option: CasADi's HPIPM call leaves HPIPM's own out (``iter_max``,
    ``mode``, the tolerances), although its generated code sets them."""
    return json.dumps(options, sort_keys=True, default=lambda v: v.tolist() if hasattr(v, "tolist") else repr(v))


def _plain(value: object) -> object:
    """NumPy numbers and arrays as JSON (anything else is not plain data)."""
    import numpy as np

    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not plain data")


def nlpsol_from_library(plugin: str, library: Path, options: dict) -> cs.Function:
    """``casadi.nlpsol`` of ``plugin`` over a :func:`compiled_dependencies` library, kept serialized
    beside it: later calls with the same options load it instead of setting the plugin up again.

    CasADi's fatrop interface sets up in time quadratic in the steps (0.17 s at T = 200, 2.4 s at
    T = 800, from its sparse block assembly); loading the saved solver took 0.02 s at T = 200, with
    bit-identical iterates. Options that are not plain data (a callback, a Function) are not saved;
    a saved file that does not load (damaged, or from another CasADi) is made again.
    """
    try:
        text = json.dumps({"plugin": plugin, "options": options}, sort_keys=True, default=_plain)
    except (TypeError, ValueError):  # not plain data: it could not be keyed, nor saved
        return cs.nlpsol("optas_nlp", plugin, str(library), options)
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    saved = library.with_name(f"{library.stem}_{plugin}_{key}.casadi")
    # a serialized solver names the libraries it loads: read only from a private directory
    if _private_file(saved) and _private_dir(saved.parent):
        try:
            return cs.Function.load(str(saved))
        except RuntimeError:
            pass  # made again below, and saved over
    f = cs.nlpsol("optas_nlp", plugin, str(library), options)
    # CasADi writes the file itself: into a 0600 temporary of ours, moved into place whole
    partial: Optional[Path] = None
    try:
        descriptor, name = tempfile.mkstemp(prefix=f".{saved.name}.", suffix=".partial", dir=saved.parent)
        os.close(descriptor)
        partial = Path(name)
        f.save(str(partial))
        os.replace(partial, saved)
    except (RuntimeError, OSError):
        if partial is not None:
            partial.unlink(missing_ok=True)
    return f


#: an option that changes how a failure is reported, not the functions a plugin builds
_RUNTIME_OPTIONS = ("error_on_fail",)


def compiled_nlp(x: cs.SX, p: cs.SX, f: cs.SX, g: cs.SX, plugin: Optional[str] = None,
                 plugin_options: Optional[dict] = None, verbose: bool = False,
                 replaced: Optional[Dict[str, cs.Function]] = None) -> Optional[CompiledNLP]:
    """The NLP ``(x, p) → (f, g)`` and its derivatives as one compiled library (``None`` if none).

    For a plugin in :data:`PLUGIN_DERIVATIVES` the library holds that plugin's own gradient,
    Jacobian and Lagrangian-Hessian functions (derivatives in ``x`` only), returned as
    options; for any other plugin, the Jacobian of ``(f, g)`` and the Jacobian of that under
    CasADi's ``jac_<name>`` naming, from which the plugin derives what it needs. The
    first-order ``jac_`` is always there (plugins also build multiplier functions from it).
    ``replaced``: SX functions that take the place of the plugin's own for those options (a Hessian
    without some rows' curvature), compiled with the rest.
    """
    plugin_options = dict(plugin_options or {})
    sx_nlp = {"x": x, "p": p, "f": f, "g": g}
    derivatives = _plugin_derivatives(plugin, sx_nlp, plugin_options)
    derivatives.update(replaced or {})
    probe = cs.Function("optas_nlp", [x, p], [f, g], ["x", "p"], ["f", "g"])
    flags = nlp_flags(probe.n_instructions() + sum(fn.n_instructions() for fn in derivatives.values()))
    key = function_hash(probe, flags, [t for o in sorted(derivatives) for t in (o, derivatives[o].serialize())])
    name = f"optas_nlp_{key}"
    F = cs.Function(name, [x, p], [f, g], ["x", "p"], ["f", "g"])
    J = F.jacobian()
    named = {option: _renamed(fn, f"{name}_{option}") for option, fn in derivatives.items()}
    functions = [F, J, *named.values()] if named else [F, J, J.jacobian()]
    library = _build_library(functions, key, "optas_nlp", flags, verbose)
    if library is None:
        return None
    external = cs.external(name, str(library))
    X = cs.MX.sym("x", x.numel())
    P = cs.MX.sym("p", p.numel())
    fe, ge = external(X, P)
    options = {option: cs.external(fn.name(), str(library)) for option, fn in named.items()}
    return CompiledNLP({"x": X, "p": P, "f": fe, "g": ge}, options)
