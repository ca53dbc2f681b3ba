"""Compiled code is loaded only from a cache the user owns, as ssh treats its keys.

A library is loaded from ``$OPTAS_CACHE_DIR`` by a name anyone can compute (a hash of the problem):
in a folder others can write, they could plant one that the next solve runs. These tests plant real
shared libraries whose constructor writes a marker file, under exactly the names optas loads.
"""

from __future__ import annotations

import os
import stat
import subprocess
import warnings
from pathlib import Path

import casadi as cs
import pytest

from optas import codegen
from optas.exceptions import UnsafeCacheError, UnsafeCacheWarning
from optas.solvers import _dm

pytestmark = [
    pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler"),
    pytest.mark.skipif(not hasattr(os, "getuid"), reason="ownership checks need POSIX"),
]


def mode(path: Path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def square() -> cs.Function:
    x = cs.SX.sym("x")
    return cs.Function("optas_square", [x], [x ** 2])


def constructor(marker: Path) -> str:
    """C that writes ``marker`` as soon as its library is loaded (before any symbol is looked up)."""
    return ('#include <stdio.h>\n'
            '__attribute__((constructor)) static void optas_planted(void) {\n'
            f'  FILE *f = fopen("{marker}", "w"); if (f) fclose(f);\n'
            '}\n')


def plant(target: Path, marker: Path, work: Path, body: str = "") -> None:
    """A real shared library at ``target``: ``body`` (C) and a constructor that writes ``marker``."""
    work.mkdir(exist_ok=True)
    source = work / "planted.c"
    source.write_text(body + "\n" + constructor(marker))
    subprocess.run([codegen.find_compiler(), "-shared", "-fPIC", str(source), "-o", str(target)], check=True)


def plant_function(target: Path, f: cs.Function, marker: Path, work: Path) -> None:
    """A library CasADi would load as ``f``, computing ``x + 100`` instead of ``f``'s value."""
    x = cs.SX.sym("x")
    wrong = cs.Function(f.name(), [x], [x + 100])
    work.mkdir(exist_ok=True)
    cwd = os.getcwd()
    try:
        os.chdir(work)
        cg = cs.CodeGenerator("wrong.c", {"with_header": False})
        cg.add(wrong)
        cg.generate()
    finally:
        os.chdir(cwd)
    plant(target, marker, work, (work / "wrong.c").read_text())


def test_the_cache_directory_is_0700_and_every_file_0600(tmp_path, monkeypatch):
    cache = tmp_path / "new" / "cache"  # both made by optas
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(cache))
    f = square()
    compiled = codegen.compile_function(f)
    assert compiled is not f
    assert float(compiled(3)) == 9
    assert mode(cache) == 0o700 and mode(cache.parent) == 0o700
    files = list(cache.iterdir())
    assert [p.name for p in files] == [codegen.library_name(f)]  # no temporary left behind
    for path in files:
        assert mode(path) == 0o600, (path, oct(mode(path)))


def test_a_solver_saved_beside_its_library_is_0600_too(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "cache"))
    x = cs.SX.sym("x", 2)
    f = cs.Function("optas_tiny_nlp", [x], [cs.sumsqr(x - 1)])
    nlp = {"x": x, "f": cs.sumsqr(x - 1)}
    library = codegen.compiled_dependencies(f, lambda: nlp, "ipopt", {"ipopt.print_level": 0})
    assert library is not None
    codegen.nlpsol_from_library("ipopt", library, {"ipopt.print_level": 0, "print_time": False})
    files = sorted((tmp_path / "cache").iterdir())
    assert {p.suffix for p in files} == {".so", ".casadi"}
    for path in files:
        assert mode(path) == 0o600, (path, oct(mode(path)))


def test_a_library_planted_in_a_world_writable_cache_is_never_loaded(tmp_path, monkeypatch):
    cache = tmp_path / "shared"
    cache.mkdir()
    cache.chmod(0o777)  # a lab machine's /tmp/optas
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(cache))
    f = square()
    planted, marker = cache / codegen.library_name(f), tmp_path / "planted_was_loaded"
    plant_function(planted, f, marker, tmp_path / "work")

    with pytest.warns(UnsafeCacheWarning) as record:
        compiled = codegen.compile_function(f)
    assert compiled is f  # interpreted: the solve goes on without the cache
    assert float(compiled(3)) == 9
    assert not marker.exists()
    assert len(record) == 1
    message = str(record[0].message)
    assert str(cache) in message and "0o777" in message and f"chmod 700 {cache}" in message
    with pytest.raises(UnsafeCacheError, match="group- or world-writable"):
        codegen.cache_dir()
    assert not marker.exists()

    # the planted library was real: loaded, it runs its constructor and gives the wrong value
    assert float(cs.external(f.name(), str(planted))(3)) == 103
    assert marker.exists()


def test_a_cache_directory_of_another_user_is_not_used(tmp_path, monkeypatch):
    cache = tmp_path / "theirs"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(cache))
    monkeypatch.setattr(os, "getuid", lambda: os.stat(cache).st_uid + 1)  # as if someone else made it
    with pytest.raises(UnsafeCacheError, match="owned by uid") as error:
        codegen.cache_dir()
    assert "OPTAS_CACHE_DIR" in str(error.value)
    assert isinstance(error.value, PermissionError)
    f = square()
    with pytest.warns(UnsafeCacheWarning, match="owned by uid"):
        assert codegen.compile_function(f) is f
    assert list(cache.iterdir()) == []


def test_a_group_writable_library_in_a_private_cache_is_rebuilt_not_loaded(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(cache))
    f = square()
    planted, marker = cache / codegen.library_name(f), tmp_path / "planted_was_loaded"
    plant_function(planted, f, marker, tmp_path / "work")
    planted.chmod(0o664)
    inode = os.stat(planted).st_ino

    with warnings.catch_warnings():
        warnings.simplefilter("error", UnsafeCacheWarning)  # the directory is safe: no warning
        compiled = codegen.compile_function(f)
    assert compiled is not f
    assert float(compiled(3)) == 9
    assert not marker.exists()
    assert os.stat(planted).st_ino != inode and mode(planted) == 0o600  # replaced by a fresh build


def test_a_library_of_ones_own_not_writable_by_others_is_reused(tmp_path, monkeypatch):
    # the control of the test above: the same plant, 0644 (what older optas wrote), is the cache's
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o755)
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(cache))
    f = square()
    planted, marker = cache / codegen.library_name(f), tmp_path / "planted_was_loaded"
    plant_function(planted, f, marker, tmp_path / "work")
    planted.chmod(0o644)
    assert float(codegen.compile_function(f)(3)) == 103
    assert marker.exists()


def _extension_name(tmp_path: Path, monkeypatch) -> str:
    """The file name under which optas caches its DM extension, from a build in a private cache."""
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "private"))
    if _dm._load_extension(_dm._OFFSETS) is None:
        pytest.skip("the DM extension does not build here (Python's headers?)")
    (library,) = (tmp_path / "private").iterdir()
    assert mode(library) == 0o600
    return library.name


def test_the_dm_extension_is_not_loaded_from_a_world_writable_cache(tmp_path, monkeypatch):
    name = _extension_name(tmp_path, monkeypatch)
    cache = tmp_path / "shared"
    cache.mkdir()
    cache.chmod(0o777)
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(cache))
    marker = tmp_path / "planted_was_loaded"
    plant(cache / name, marker, tmp_path / "work")
    with pytest.warns(UnsafeCacheWarning, match="chmod 700"):
        assert _dm._load_extension(_dm._OFFSETS) is None  # the ctypes paths do its work
    assert not marker.exists()


def test_a_group_writable_dm_extension_in_a_private_cache_is_rebuilt(tmp_path, monkeypatch):
    name = _extension_name(tmp_path, monkeypatch)
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(cache))
    marker = tmp_path / "planted_was_loaded"
    plant(cache / name, marker, tmp_path / "work")
    (cache / name).chmod(0o666)
    module = _dm._load_extension(_dm._OFFSETS)
    assert module is not None and hasattr(module, "copy")
    assert not marker.exists()
    assert mode(cache / name) == 0o600
