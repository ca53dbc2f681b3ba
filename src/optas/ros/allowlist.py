"""What the ROS host may load: module names, ``module:Class`` names, files and directories its operator names.

ROS 1 has no authentication: whoever reaches the master can call the host's
``~load`` service. So the list is fixed when the host starts (its command
line and private parameters, read once), never by a request, and a request
is checked against it on its *text* — a module name, matched on whole dotted
components — or on its *resolved path* (symlinks and ``..`` resolved) before
anything is imported or executed. Importing a module runs its top-level code,
so a name is never imported to find out whether it may be.

Entries:

- ``pkg.mod`` — that module and its submodules (``pkg.mod.sub``), any class in them;
  ``optas.ros`` admits ``optas.ros.x`` but not ``optas.rosevil``;
- ``pkg.mod:Class`` — only that class of that module (importing ``pkg.mod`` is then allowed);
- ``path/to/file.py`` or ``path/to/file.py:Class`` — that one file (or class);
- a directory (``--allow-dir``) — every ``.py`` file below it, and the
  configuration files the requests name.

Code is never taken from a directory that every user may write to (such as
``/tmp``): a directory given so is refused at start-up, and a module or file
found in one is refused at load time.
"""

from __future__ import annotations

import importlib.util
import os
import stat
import sys
from dataclasses import dataclass
from typing import Dict, FrozenSet, Iterable, List, Optional, Tuple, Union

from ..exceptions import NotAllowedError

#: The example controllers shipped in :mod:`optas.ros`; every host may load them unless told otherwise.
EXAMPLE_MODULES: Tuple[str, ...] = ("optas.ros.figure_eight",)

#: How the operator extends the list; every refusal says it.
HOW_TO_EXTEND = ("The host's operator extends the list when starting the host: --allow MODULE[:Class], "
                 "--allow FILE.py[:Class], --allow-dir DIR, or the private parameters ~allowed and "
                 "~allowed_dirs (read once at start-up).")

#: Longest module name or path a request may send (Linux's PATH_MAX).
MAX_SPEC_LEN = 4096


@dataclass(frozen=True)
class Target:
    """One way to read a request: a module by name or a Python file by resolved path, and a class name.

    ``class_name`` ``None`` means the one ROSController/ROSPlanner subclass the module defines.
    """

    module: str = ""
    path: str = ""
    class_name: Optional[str] = None

    @property
    def is_file(self) -> bool:
        """True for a file target."""
        return bool(self.path)

    def label(self) -> str:
        """The target as the operator would write it."""
        base = self.path or self.module
        return f"{base}:{self.class_name}" if self.class_name else base


def is_module_name(name: str) -> bool:
    """True for a dotted Python module name (``a.b.c``, every component an identifier)."""
    return bool(name) and all(part.isidentifier() for part in name.split("."))


def looks_like_path(name: str) -> bool:
    """True when ``name`` (without its ``:Class``) is meant as a file path, not a module name."""
    return name.endswith(".py") or "/" in name or os.sep in name


def split_spec(spec: str) -> Tuple[str, Optional[str]]:
    """``("module or path", "Class" or None)`` from ``module:Class``, ``file.py:Class`` or a bare name.

    Raises:
        ValueError: empty, too long, a NUL character, or a class that is not an identifier.
    """
    if not isinstance(spec, str):
        raise ValueError(f"a module name must be a string, got {type(spec).__name__}")
    spec = spec.strip()
    if not spec:
        raise ValueError("empty module name")
    if len(spec) > MAX_SPEC_LEN:
        raise ValueError(f"module name of {len(spec)} characters; at most {MAX_SPEC_LEN}")
    if "\0" in spec:
        raise ValueError("module name contains a NUL character")
    if ":" not in spec:
        return spec, None
    name, class_name = spec.rsplit(":", 1)
    if not class_name.isidentifier():
        raise ValueError(f"{class_name!r} (after the ':') is not a class name")
    return name, class_name


def is_within(path: str, directory: str) -> bool:
    """True when ``path`` is ``directory`` or below it; both already resolved (whole components)."""
    try:
        return os.path.commonpath([path, directory]) == directory
    except ValueError:  # different drives, or one relative
        return False


def unsafe_directory(directory: str) -> str:
    """Why code from ``directory`` could be someone else's (``""``: it is safe).

    A directory every user may write to lets anyone add files to it; a parent
    every user may write to without the sticky bit lets anyone rename it away
    and put their own in its place.
    """
    directory = os.path.realpath(directory)
    try:
        mode = os.stat(directory).st_mode
    except OSError as e:
        return f"{directory} cannot be read ({e.strerror})"
    if mode & stat.S_IWOTH:
        return f"{directory} is writable by every user"
    current = directory
    while True:
        parent = os.path.dirname(current)
        if parent == current:
            return ""
        try:
            mode = os.stat(parent).st_mode
        except OSError as e:
            return f"its parent {parent} cannot be read ({e.strerror})"
        if mode & stat.S_IWOTH and not mode & stat.S_ISVTX:
            return f"its parent {parent} is writable by every user (and not sticky)"
        current = parent


def split_entries(values: Union[None, str, "os.PathLike[str]", Iterable[Union[str, "os.PathLike[str]"]]]) -> List[str]:
    """Entries from a list of strings or one string, each holding comma-separated entries (a ROS parameter).

    ``os.PathLike`` items (``pathlib.Path``) are one entry each.
    """
    if values is None:
        return []
    if isinstance(values, (str, os.PathLike)):
        values = [values]
    out = []
    for v in values:
        if isinstance(v, os.PathLike):
            out.append(os.fspath(v))
        elif isinstance(v, str):
            out += [p.strip() for p in v.split(",") if p.strip()]
        else:
            raise ValueError(f"allowlist entries must be strings, got {v!r}")
    return out


class Allowlist:
    """What a host may load (see the module docstring).

    Args:
        entries: modules, ``module:Class`` names and ``file.py[:Class]`` paths
            (relative paths are taken from the current directory).
        dirs: directories whose ``.py`` files and configuration files requests may name.
        config_files: single configuration files requests may name (e.g. the command line's ``--config``).
        examples: also admit :data:`EXAMPLE_MODULES`.

    Raises:
        ValueError: an entry that is neither a module name nor an existing ``.py`` file, or a
            directory that does not exist or that every user may write to.
    """

    def __init__(self, entries: Union[None, str, Iterable[str]] = (), dirs: Union[None, str, Iterable[str]] = (),
                 config_files: Iterable[str] = (), examples: bool = True):
        self.prefixes: List[str] = []
        self.classes: Dict[str, FrozenSet[str]] = {}
        self.files: Dict[str, Optional[FrozenSet[str]]] = {}
        self.dirs: List[str] = []
        self.config_files: List[str] = []
        for entry in (list(EXAMPLE_MODULES) if examples else []) + split_entries(entries):
            self._add_entry(entry)
        for d in split_entries(dirs):
            self._add_dir(d)
        for f in config_files:
            if f:
                real = os.path.realpath(f)
                if not os.path.isfile(real):
                    raise ValueError(f"configuration file not found: {f}")
                self.config_files.append(real)

    def _add_entry(self, entry: str) -> None:
        name, class_name = split_spec(entry)
        if looks_like_path(name):
            real = os.path.realpath(name)
            if not name.endswith(".py") or not os.path.isfile(real):
                raise ValueError(f"allowlist entry {entry!r}: no such Python file ({real})")
            why = unsafe_directory(os.path.dirname(real))
            if why:
                raise ValueError(f"allowlist entry {entry!r}: refusing code from a directory others can change: {why}")
            old = self.files.get(real, frozenset())
            self.files[real] = None if class_name is None or old is None else old | {class_name}
        elif is_module_name(name):
            if class_name is None:
                if name not in self.prefixes:
                    self.prefixes.append(name)
            else:
                self.classes[name] = self.classes.get(name, frozenset()) | {class_name}
        else:
            raise ValueError(f"allowlist entry {entry!r} is neither a module name (pkg.mod[:Class]) "
                             "nor a file (path/file.py[:Class])")

    def _add_dir(self, directory: str) -> None:
        real = os.path.realpath(directory)
        if not os.path.isdir(real):
            raise ValueError(f"allowed directory not found: {directory}")
        why = unsafe_directory(real)
        if why:
            raise ValueError(f"refusing to allow directory {directory}: {why}, so anyone on this machine "
                             "could place code there; use a directory only you can write to")
        if real not in self.dirs:
            self.dirs.append(real)

    # ------------------------------------------------------------- queries

    def module_prefix_allows(self, module: str) -> bool:
        """True when a module entry admits ``module`` (itself or a submodule, whole dotted components)."""
        return any(module == p or module.startswith(p + ".") for p in self.prefixes)

    def may_import(self, module: str) -> bool:
        """True when ``module`` may be imported: a module entry admits it, or a ``module:Class`` entry names it."""
        return self.module_prefix_allows(module) or module in self.classes

    def in_dirs(self, real_path: str) -> bool:
        """True when the resolved ``real_path`` lies in an allowed directory."""
        return any(is_within(real_path, d) for d in self.dirs)

    def class_allowed(self, target: Target, class_name: str) -> bool:
        """True when ``class_name`` of ``target`` (a module or file the list admits) may be loaded."""
        if target.is_file:
            if self.in_dirs(target.path):
                return True
            classes = self.files.get(target.path, frozenset())
            return classes is None or class_name in classes
        return self.module_prefix_allows(target.module) or class_name in self.classes.get(target.module, ())

    def describe(self) -> str:
        """The list in one line, as refusals and ``~status`` give it."""
        parts = []
        if self.prefixes:
            parts.append("modules " + ", ".join(self.prefixes) + " (and their submodules)")
        if self.classes:
            parts.append("classes " + ", ".join(f"{m}:{c}" for m, cs in self.classes.items() for c in sorted(cs)))
        if self.files:
            parts.append("files " + ", ".join(p + ("" if cs is None else ":" + "|".join(sorted(cs)))
                                              for p, cs in self.files.items()))
        parts.append("directories " + ", ".join(self.dirs) if self.dirs else "no directories")
        return "; ".join(parts)

    def _refuse(self, what: str) -> NotAllowedError:
        return NotAllowedError(f"{what}. Allowed here: {self.describe()}. {HOW_TO_EXTEND}")

    # ----------------------------------------------------------- admission

    def admit(self, spec: str) -> List[Target]:
        """The readings of ``spec`` the list admits, in the order to try them; nothing is imported.

        ``pkg.mod.Name`` without a ``:`` may be a module or a class of ``pkg.mod``;
        each reading is checked on its own and only admitted ones are returned.

        Raises:
            ValueError: ``spec`` is not a module name or path.
            NotAllowedError: no reading of ``spec`` is admitted; the message says what is and
                how the operator extends it.
        """
        name, class_name = split_spec(spec)
        if looks_like_path(name):
            real = os.path.realpath(name)
            # The refusal does not say whether the file exists: callers need not learn the host's files.
            if not (self.in_dirs(real) or real in self.files):
                raise self._refuse(f"{spec!r} is not allowed: the file (after resolving symlinks and '..') "
                                   "is not in an allowed directory nor an allowed file")
            target = Target(path=real, class_name=class_name)
            if not real.endswith(".py"):
                raise ValueError(f"{spec!r}: only Python source files (.py) are loaded")
            if class_name is not None and not self.class_allowed(target, class_name):
                raise self._refuse(f"{spec!r} is not allowed: only other classes of this file are")
            return [target]
        if not is_module_name(name):
            raise ValueError(f"{name!r} is neither a module name (pkg.mod[:Class]) nor a file (path/file.py[:Class])")
        readings = [Target(module=name, class_name=class_name)]
        if class_name is None and "." in name:
            module, attr = name.rsplit(".", 1)
            readings.append(Target(module=module, class_name=attr))
        admitted = [t for t in readings if self.may_import(t.module)
                    and (t.class_name is None or self.class_allowed(t, t.class_name))]
        if not admitted:
            raise self._refuse(f"{spec!r} is not allowed: no entry of the list names it")
        return admitted

    def admit_config(self, path: str) -> str:
        """The resolved path of the configuration file ``path``, if it lies in an allowed directory.

        Raises:
            ValueError: ``path`` is too long or holds a NUL character.
            NotAllowedError: the resolved file is outside the allowed directories and files.
        """
        if len(path) > MAX_SPEC_LEN or "\0" in path:
            raise ValueError(f"configuration path of {len(path)} characters or with a NUL character")
        real = os.path.realpath(path)
        if not (self.in_dirs(real) or real in self.config_files):
            raise self._refuse(f"configuration {path!r} is not allowed: the file (after resolving symlinks "
                               "and '..') is not in an allowed directory")
        return real


def check_module_location(module: str) -> None:
    """Refuse ``module`` when it, or a package above it, would be imported from a directory others can change.

    Found with :func:`importlib.util.find_spec`, one dotted component at a
    time, so the only code this runs is that of the packages above ``module``
    once they have passed the same check (finding a submodule imports its
    package, which importing ``module`` would do anyway).

    Raises:
        ModuleNotFoundError: no such module.
        NotAllowedError: the module's file lies in a directory every user may write to.
    """
    parts = module.split(".")
    for i in range(1, len(parts) + 1):
        name = ".".join(parts[:i])
        loaded = sys.modules.get(name)
        spec = getattr(loaded, "__spec__", None) if loaded is not None else importlib.util.find_spec(name)
        if spec is None:
            if loaded is not None:
                continue  # already imported by other means (e.g. __main__): its code has run
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        if spec.has_location and spec.origin:
            why = unsafe_directory(os.path.dirname(os.path.realpath(spec.origin)))
            if why:
                raise NotAllowedError(f"module {name!r} would be imported from {spec.origin}, but {why}; "
                                      "move it to a directory only its owner can write to")


def check_file_location(real_path: str) -> None:
    """Refuse the Python file ``real_path`` (resolved) when its directory could be someone else's.

    Raises:
        NotAllowedError: its directory, or a parent, is writable by every user.
    """
    why = unsafe_directory(os.path.dirname(real_path))
    if why:
        raise NotAllowedError(f"refusing to execute {real_path}: {why}")

