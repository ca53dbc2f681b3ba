"""optas.ros.allowlist: what the ROS host may load, decided on names and resolved paths before anything runs.

The host's behaviour on a real roscore is in tests/test_ros.py; here the
policy itself, case by case, in this process (no ROS graph needed). Every
module or file a refused request names writes a marker file when executed;
the markers must stay absent.
"""

import os
import sys

import pytest

from optas.exceptions import NotAllowedError
from optas.ros.allowlist import (
    EXAMPLE_MODULES,
    MAX_SPEC_LEN,
    Allowlist,
    Target,
    check_module_location,
    split_entries,
    unsafe_directory,
)
from optas.ros.host import resolve_manager_class

FIG8 = "optas.ros.figure_eight:FigureEightController"

CONTROLLER = '''
import pathlib
pathlib.Path({marker!r}).write_text("ran")
from optas.templates import ROSController


class Tiny(ROSController):
    def setup_solver(self):
        return None


class Other(Tiny):
    pass
'''


ONE_CONTROLLER = '''
from optas.templates import ROSController


class Only(ROSController):
    def setup_solver(self):
        return None

    def reset(self):
        pass

    def get_target(self):
        return [0.0]
'''


def write_module(path, marker):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(CONTROLLER.format(marker=str(marker)))
    return path


@pytest.fixture
def tree(tmp_path):
    """allowed/ and outside/ side by side, a package dir on sys.path, markers/ for what ran."""
    t = type("Tree", (), {})()
    t.allowed, t.outside, t.pkgs, t.markers = (tmp_path / n for n in ("allowed", "outside", "pkgs", "markers"))
    for d in (t.allowed, t.outside, t.pkgs, t.markers):
        d.mkdir()
    sys.path.insert(0, str(t.pkgs))
    yield t
    sys.path.remove(str(t.pkgs))
    for name in [m for m in sys.modules if m.startswith("ual_")]:
        del sys.modules[name]


def refused(allowlist, spec):
    with pytest.raises(NotAllowedError) as e:
        allowlist.admit(spec)
    return str(e.value)


def test_module_prefix_matches_whole_dotted_components():
    a = Allowlist(["optas.ros"], examples=False)
    assert a.admit("optas.ros.figure_eight:FigureEightController") == [
        Target(module="optas.ros.figure_eight", class_name="FigureEightController")]
    assert a.admit("optas.ros") == [Target(module="optas.ros")]
    for spec in ("optas.rosevil:X", "optas.ros_evil:X", "optas:X", "optas.ro:X", "optas.rosevil.sub:X", "os:system"):
        refused(a, spec)


def test_default_is_the_shipped_examples_only():
    assert Allowlist().admit(FIG8)[0].module == "optas.ros.figure_eight" and EXAMPLE_MODULES
    text = refused(Allowlist(examples=False), FIG8)
    assert "no directories" in text
    refused(Allowlist(), "optas.templates:ROSController")
    refused(Allowlist(), "optas.ros.host:HostNode")


def test_refusal_says_what_is_allowed_and_how_to_extend(tree):
    text = refused(Allowlist(["my_pkg.ctrl:Ctrl"], [tree.allowed]), "evil.mod:X")
    assert "'evil.mod:X' is not allowed" in text
    for part in ("optas.ros.figure_eight", "my_pkg.ctrl:Ctrl", str(tree.allowed.resolve()), "--allow MODULE[:Class]",
                 "--allow-dir DIR", "~allowed", "~allowed_dirs"):
        assert part in text, (part, text)


def test_class_entries_admit_only_that_class():
    a = Allowlist(["pkg.mod:C"], examples=False)
    assert a.admit("pkg.mod:C") == [Target(module="pkg.mod", class_name="C")]
    # pkg.mod.C: only the reading "class C of pkg.mod"; the submodule pkg.mod.C is not importable
    assert a.admit("pkg.mod.C") == [Target(module="pkg.mod", class_name="C")]
    assert a.admit("pkg.mod") == [Target(module="pkg.mod")]  # the class it defines is checked once found
    assert a.class_allowed(Target(module="pkg.mod"), "C") and not a.class_allowed(Target(module="pkg.mod"), "D")
    for spec in ("pkg.mod:D", "pkg.mod.sub:C", "pkg.mod.C.x", "pkg:C", "pkg.mod.D"):
        refused(a, spec)


def test_dotted_name_without_class_is_read_both_ways_when_both_are_allowed():
    a = Allowlist(["pkg"], examples=False)
    assert a.admit("pkg.mod.C") == [Target(module="pkg.mod.C"), Target(module="pkg.mod", class_name="C")]


@pytest.mark.parametrize("spec, why", [("", "empty"), ("   ", "empty"), ("a\0b:C", "NUL"),
                                       ("x" * (MAX_SPEC_LEN + 1), "characters"), ("a..b:C", "neither"),
                                       ("1abc:C", "neither"), ("optas.ros.figure_eight:not-a-class", "class name")])
def test_malformed_requests_are_errors_before_anything_runs(spec, why):
    with pytest.raises(ValueError, match=why):
        Allowlist().admit(spec)


def test_paths_are_resolved_before_they_are_checked(tree):
    good = write_module(tree.allowed / "sub" / "good.py", tree.markers / "good")
    evil = write_module(tree.outside / "evil.py", tree.markers / "evil")
    (tree.allowed / "link.py").symlink_to(evil)
    (tree.allowed / "linkdir").symlink_to(tree.outside, target_is_directory=True)
    (tree.allowed / "inner.py").symlink_to(good)
    a = Allowlist(dirs=[tree.allowed])
    assert a.admit(f"{good}:Tiny") == [Target(path=str(good.resolve()), class_name="Tiny")]
    assert a.admit(f"{tree.allowed}/inner.py:Tiny")[0].path == str(good.resolve())  # symlink inside to inside
    for spec in (f"{evil}:Tiny", f"{tree.allowed}/../outside/evil.py:Tiny", f"{tree.allowed}/link.py:Tiny",
                 f"{tree.allowed}/linkdir/evil.py:Tiny", f"{tree.allowed}/sub/../../outside/evil.py",
                 "/etc/passwd:X"):
        assert "after resolving symlinks and '..'" in refused(a, spec)
    # a refusal does not tell a caller whether a file exists
    assert refused(a, f"{tree.outside}/evil.py:Tiny").replace("evil", "none") == \
        refused(a, f"{tree.outside}/none.py:Tiny")
    with pytest.raises(ValueError, match=r"only Python source files \(.py\)"):
        a.admit(f"{tree.allowed}/data.txt/x:Tiny")
    assert not any(tree.markers.iterdir())


def test_file_entries(tree):
    one = write_module(tree.outside / "one.py", tree.markers / "one")
    a = Allowlist([f"{one}:Tiny"], examples=False)
    assert a.admit(f"{one}:Tiny") == [Target(path=str(one), class_name="Tiny")]
    assert "only other classes" in refused(a, f"{one}:Other")
    assert not a.class_allowed(Target(path=str(one)), "Other")
    b = Allowlist([str(one)], examples=False)
    assert b.class_allowed(Target(path=str(one)), "Other")
    with pytest.raises(ValueError, match="no such Python file"):
        Allowlist([str(tree.outside / "missing.py")])
    with pytest.raises(ValueError, match="neither a module name"):
        Allowlist(["not a module"])


def test_directories_others_can_write_to_are_refused(tree):
    with pytest.raises(ValueError, match="no such|not found"):
        Allowlist(dirs=[tree.outside / "missing"])
    shared = tree.outside / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    with pytest.raises(ValueError, match="writable by every user"):
        Allowlist(dirs=[shared])
    (shared / "mine").mkdir(mode=0o755)
    with pytest.raises(ValueError, match=r"parent .*shared is writable by every user \(and not sticky\)"):
        Allowlist(dirs=[shared / "mine"])
    shared.chmod(0o1777)  # sticky, as /tmp: others cannot rename mine away
    assert Allowlist(dirs=[shared / "mine"]).dirs == [str((shared / "mine").resolve())]
    assert unsafe_directory(str(tree.allowed)) == ""
    if os.stat("/tmp").st_mode & 0o002:
        with pytest.raises(ValueError, match="/tmp is writable by every user"):
            Allowlist(dirs=["/tmp"])


def test_config_files_only_inside_allowed_directories(tree):
    ok = tree.allowed / "c.yaml"
    ok.write_text("hz: 10\n")
    out = tree.outside / "c.yaml"
    out.write_text("hz: 10\n")
    (tree.allowed / "link.yaml").symlink_to(out)
    a = Allowlist(dirs=[tree.allowed], config_files=[str(tree.outside / "c.yaml")])
    assert a.admit_config(str(ok)) == str(ok.resolve())
    assert a.admit_config(str(out)) == str(out.resolve())  # named at start-up
    b = Allowlist(dirs=[tree.allowed])
    for path in (out, f"{tree.allowed}/../outside/c.yaml", tree.allowed / "link.yaml", "/etc/hostname"):
        with pytest.raises(NotAllowedError, match="not in an allowed directory"):
            b.admit_config(str(path))


def test_entries_from_parameters():
    assert split_entries("a.b, c.d:E,,f") == ["a.b", "c.d:E", "f"]
    assert split_entries(["a.b", "c, d"]) == ["a.b", "c", "d"]
    assert split_entries(None) == []
    with pytest.raises(ValueError, match="strings"):
        split_entries([3])


def test_module_location_is_checked_without_running_it(tree):
    shared = tree.outside / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    write_module(shared / "ual_shared.py", tree.markers / "shared")
    write_module(shared / "ual_pkg" / "__init__.py", tree.markers / "pkg_init")
    write_module(tree.pkgs / "ual_fine.py", tree.markers / "fine")
    sys.path.insert(0, str(shared))
    try:
        with pytest.raises(NotAllowedError, match="writable by every user"):
            check_module_location("ual_shared")
        with pytest.raises(NotAllowedError, match="writable by every user"):
            check_module_location("ual_pkg.sub")  # refused at the package, before its __init__ runs
        check_module_location("ual_fine")
        with pytest.raises(ModuleNotFoundError):
            check_module_location("ual_missing")
    finally:
        sys.path.remove(str(shared))
    assert not any(tree.markers.iterdir())


def test_resolve_runs_only_admitted_code(tree):
    """resolve_manager_class in this process: refused names never run; allowed ones do (the markers can appear)."""
    write_module(tree.pkgs / "ual_evil.py", tree.markers / "evil")
    write_module(tree.pkgs / "ual_okevil.py", tree.markers / "okevil")
    write_module(tree.pkgs / "ual_ok" / "__init__.py", tree.markers / "ok")
    write_module(tree.pkgs / "ual_ok" / "Tiny.py", tree.markers / "ok_Tiny_submodule")
    a = Allowlist(["ual_ok:Tiny"], examples=False)
    for spec in ("ual_evil:Tiny", "ual_okevil:Tiny", "ual_ok:Other", "ual_ok.Other"):
        with pytest.raises(NotAllowedError):
            resolve_manager_class(spec, a)
    assert not any(tree.markers.iterdir())
    assert resolve_manager_class("ual_ok.Tiny", a).__name__ == "Tiny"
    assert sorted(p.name for p in tree.markers.iterdir()) == ["ok"]  # the package ran, its submodule Tiny did not
    # the three spellings of the shipped example
    for spec in (FIG8, "optas.ros.figure_eight.FigureEightController", "optas.ros.figure_eight"):
        assert resolve_manager_class(spec, Allowlist()).__name__ == "FigureEightController"
    # a module the list names a class of may be imported, but the one class it defines must be that class
    (tree.pkgs / "ual_one.py").write_text(ONE_CONTROLLER)
    with pytest.raises(NotAllowedError, match="Only is not a class the list names"):
        resolve_manager_class("ual_one", Allowlist(["ual_one:Another"], examples=False))
    assert resolve_manager_class("ual_one", Allowlist(["ual_one:Only"], examples=False)).__name__ == "Only"
