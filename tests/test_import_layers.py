"""The modules of ``optas`` import one another in one direction: model → builder → problem → solver → batch.

Every source file of the package is parsed (nothing is executed) and each ``import`` found in it, at
module level or inside a function, is an edge of a graph of the package's modules. The tests fail
listing every cycle of that graph, every import against the data path (:data:`MAY_IMPORT`), and every
module that imports the top-level package. There is no list of tolerated edges: an import that breaks
a rule is fixed in the code. How an import becomes an edge:

* ``import optas.a.b`` and ``from optas.a import b`` (``b`` a submodule) are edges to ``optas.a.b``;
  ``from optas.a import name`` (``name`` not a submodule) is an edge to ``optas.a`` itself. Relative
  imports are resolved first, so ``from . import b`` is an edge to the sibling ``b``, while
  ``from . import name`` (a name re-exported by the package's ``__init__``) is an edge to the
  package's ``__init__``, which imports its children: a child that reaches a sibling through its
  parent's re-exports therefore shows as a cycle, and imports the sibling's module instead.
* A package's ``__init__`` importing its own children is the ordinary downward edge.
* The parent packages that Python runs before a submodule (``optas/__init__`` before every module)
  are not edges: each module would otherwise sit on a cycle with ``optas``. In their place, no module
  imports the top-level package ``optas`` itself, and so none depends on what it re-exports.
  ``optas.examples`` is the exception by design: its demo programs are written as a user writes them,
  against ``import optas``; they sit above the library, and only the command line (``optas demo``)
  imports them.
* Imports under ``if TYPE_CHECKING:`` are never executed and are not edges (its ``else:`` branch is).
  Imports by a computed name (``importlib.import_module(f".{name}")``) are not seen; the package
  uses them downwards only: its ``__init__``'s lazy attributes, the examples the command line runs,
  the controller a ROS host is told to load, and optional third-party stacks.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Set, Tuple

import pytest

PACKAGE = "optas"
EXAMPLES = f"{PACKAGE}.examples"  # the demo programs: clients of the published API (see the docstring)


def package_root() -> Path:
    """The directory of the ``optas`` package, found without importing it."""
    spec = importlib.util.find_spec(PACKAGE)
    assert spec is not None and spec.submodule_search_locations, f"{PACKAGE} is not an importable package"
    return Path(list(spec.submodule_search_locations)[0])


def module_files(root: Path) -> Dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__.py``)."""
    modules = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join([PACKAGE, *parts])] = path
    return modules


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _executed_imports(tree: ast.AST) -> Iterable[ast.stmt]:
    """Every ``import``/``from ... import`` in ``tree`` except those under ``if TYPE_CHECKING:``."""
    stack: List[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
            continue
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        stack.extend(ast.iter_child_nodes(node))


def _known_prefix(name: str, modules: Set[str]) -> Optional[str]:
    """The longest dotted prefix of ``name`` that is a module of the package (what Python loads for it)."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in modules:
            return candidate
    return None


def import_edges(module: str, path: Path, modules: Set[str]) -> Set[str]:
    """The package's modules that ``module`` (read from ``path``) imports, by the rules of the docstring."""
    is_package = path.name == "__init__.py"
    # The package that relative imports start from: the module itself for an __init__, else its parent.
    anchor = module.split(".") if is_package else module.split(".")[:-1]
    targets: Set[str] = set()
    for node in _executed_imports(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = _known_prefix(alias.name, modules)
                if target is not None:
                    targets.add(target)
            continue
        assert isinstance(node, ast.ImportFrom)
        if node.level:
            base_parts = anchor[: len(anchor) - (node.level - 1)]
            base = ".".join(base_parts + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        if base != PACKAGE and not base.startswith(PACKAGE + "."):
            continue  # another distribution
        for alias in node.names:
            target = _known_prefix(f"{base}.{alias.name}", modules)
            if target is not None:
                targets.add(target)
    targets.discard(module)
    return targets


def import_graph() -> Dict[str, Set[str]]:
    """The graph of the package: each module with the set of the package's modules it imports."""
    files = module_files(package_root())
    names = set(files)
    return {module: import_edges(module, path, names) for module, path in files.items()}


def strongly_connected(graph: Dict[str, Set[str]]) -> List[List[str]]:
    """Tarjan's strongly connected components of ``graph`` with more than one module, each sorted."""
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    on_stack: Set[str] = set()
    stack: List[str] = []
    components: List[List[str]] = []
    counter = 0

    # Iterative, so the depth of the package never meets Python's recursion limit.
    for start in sorted(graph):
        if start in index:
            continue
        work: List[Tuple[str, Iterable[str]]] = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    return sorted(components)


def _shortest_path(graph: Dict[str, Set[str]], start: str, goal: str, within: Set[str]) -> List[str]:
    """The shortest import path from ``start`` to ``goal`` through the modules ``within`` (breadth first)."""
    previous: Dict[str, str] = {}
    frontier = [start]
    seen = {start}
    while frontier:
        following = []
        for node in frontier:
            for child in sorted(graph[node] & within):
                if child == goal:
                    path = [child, node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return path[::-1]
                if child not in seen:
                    seen.add(child)
                    previous[child] = node
                    following.append(child)
        frontier = following
    raise AssertionError(f"no path {start} -> {goal}")


def cycles(graph: Dict[str, Set[str]]) -> List[str]:
    """One ``a -> b -> a`` path for every import edge that lies on a cycle (shortest cycle through it)."""
    found: Set[str] = set()
    for component in strongly_connected(graph):
        members = set(component)
        for source in component:
            for target in sorted(graph[source] & members):
                path = [source] + _shortest_path(graph, target, source, members)
                # One spelling per cycle: rotated to start at its smallest module.
                ring = path[:-1]
                first = ring.index(min(ring))
                ring = ring[first:] + ring[:first]
                found.add(" -> ".join(ring + [ring[0]]))
    return sorted(found)


def test_the_graph_sees_the_package() -> None:
    """The parser finds the modules and the edges the package is known to have (a sanity check on it)."""
    graph = import_graph()
    assert {"optas", "optas.builder", "optas.solvers.base", "optas.batch"} <= set(graph)
    assert "optas.models" in graph["optas"]  # ``from . import ... models`` in the top-level __init__
    assert "optas.optimization" in graph["optas.builder"]


def test_cycle_finder_on_a_known_graph() -> None:
    """Tarjan's components and the listed paths on a small graph with two cycles and a tail."""
    graph = {"a": {"b"}, "b": {"a", "c"}, "c": {"d"}, "d": {"c"}, "e": {"a"}}
    assert strongly_connected(graph) == [["a", "b"], ["c", "d"]]
    assert cycles(graph) == ["a -> b -> a", "c -> d -> c"]


def test_no_import_cycles() -> None:
    """No module of the package imports, directly or through others, a module that imports it."""
    found = cycles(import_graph())
    assert not found, "import cycles in the package:\n  " + "\n  ".join(found)


#: the steps of the data path (model → builder → problem → solver → batch), by module prefix
STEPS = {
    "model": ("optas.models",),
    "builder": ("optas.builder",),
    "problem": ("optas.optimization",),
    "solver": ("optas.solver", "optas.solvers"),
    "batch": ("optas.batch",),
}
#: the other steps each step may import: what it takes in and, for the builder, the problem it makes;
#: a step never imports one further along the path (a solver never imports optas.batch)
MAY_IMPORT = {
    "model": set(),
    "builder": {"model", "problem"},
    "problem": set(),
    "solver": {"problem"},
    "batch": {"problem", "solver"},
}


def _step_of(module: str) -> Optional[str]:
    for step, prefixes in STEPS.items():
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return step
    return None


def test_the_data_path_points_one_way() -> None:
    """Each step of model → builder → problem → solver → batch imports only the steps it takes in
    (:data:`MAY_IMPORT`); ``solver.solve_batch`` reaches the batch through
    :mod:`optas.solvers.batch_hook`, not by an import."""
    graph = import_graph()
    against = sorted(
        f"{module} ({here}) -> {target} ({there})"
        for module, targets in graph.items()
        for target in targets
        for here, there in [(_step_of(module), _step_of(target))]
        if here is not None and there is not None and there != here and there not in MAY_IMPORT[here]
    )
    assert not against, "imports against the data path:\n  " + "\n  ".join(against)


def test_no_module_imports_the_top_level_package() -> None:
    """Modules import what they need from the module that defines it, never from ``optas``'s re-exports."""
    graph = import_graph()
    offenders = sorted(
        module
        for module, targets in graph.items()
        if PACKAGE in targets and module != PACKAGE and not (module == EXAMPLES or module.startswith(EXAMPLES + "."))
    )
    assert not offenders, "modules importing the top-level package: " + ", ".join(offenders)


def test_the_library_does_not_import_the_examples() -> None:
    """The demo programs stay above the library: only the command line (which runs them) imports them."""
    graph = import_graph()
    offenders = sorted(
        f"{module} -> {target}"
        for module, targets in graph.items()
        for target in targets
        if (target == EXAMPLES or target.startswith(EXAMPLES + "."))
        and not (module == EXAMPLES or module.startswith(EXAMPLES + "."))
        and module != f"{PACKAGE}.cli"
    )
    assert not offenders, "library modules importing the examples: " + ", ".join(offenders)


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from . import b", {"p.sub.b"}),
        ("from . import name", {"p.sub"}),
        ("from .b import name", {"p.sub.b"}),
        ("from .. import c", {"p.c"}),
        ("from .. import name", {"p"}),
        ("import p.sub.b", {"p.sub.b"}),
        ("from p.sub import b as bee, name", {"p.sub", "p.sub.b"}),
        ("def f():\n    from .b import name", {"p.sub.b"}),
        ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import name", set()),
        ("import typing\nif typing.TYPE_CHECKING:\n    pass\nelse:\n    from . import b", {"p.sub.b"}),
        ("import numpy\nfrom numpy import linalg", set()),
    ],
)
def test_edges_of_one_module(tmp_path: Path, source: str, expected: Set[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """The rules of the module docstring, on a module ``p.sub.a`` of a package ``p``."""
    monkeypatch.setattr(f"{__name__}.PACKAGE", "p")
    path = tmp_path / "a.py"
    path.write_text(source, encoding="utf-8")
    assert import_edges("p.sub.a", path, {"p", "p.c", "p.sub", "p.sub.a", "p.sub.b"}) == expected


def test_edges_of_a_package_init(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Relative imports in an ``__init__`` start from the package itself: its children are edges."""
    monkeypatch.setattr(f"{__name__}.PACKAGE", "p")
    path = tmp_path / "__init__.py"
    path.write_text("from . import a\nfrom .b import name\nfrom .. import c", encoding="utf-8")
    assert import_edges("p.sub", path, {"p", "p.c", "p.sub", "p.sub.a", "p.sub.b"}) == {"p.sub.a", "p.sub.b", "p.c"}
