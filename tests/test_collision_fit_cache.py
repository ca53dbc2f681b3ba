"""Fitted balls kept on disk (optas.collision.fit_cache): found again by content, never from a file others may write."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

import optas
from optas.collision import fit_cache, link_geometry
from optas.collision.sphere_fit import LinkFit


@pytest.fixture
def cache(tmp_path, monkeypatch):
    root = tmp_path / "cache"
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(root))
    link_geometry._fitted_cached.cache_clear()  # this process's memory of earlier fits
    yield root
    link_geometry._fitted_cached.cache_clear()


def _same(a, b) -> None:
    np.testing.assert_array_equal(a.centers, b.centers)
    np.testing.assert_array_equal(a.radii, b.radii)
    np.testing.assert_array_equal(a.exact, b.exact)


def _fits(monkeypatch):
    calls = []
    real = link_geometry._fitted

    def counting(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(link_geometry, "_fitted", counting)
    return calls


def test_a_second_process_finds_the_fit_and_gets_the_same_balls(cache, monkeypatch):
    calls = _fits(monkeypatch)
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    first = optas.collision.RobotGeometry(robot)
    fitted = len(calls)
    assert fitted > 0
    files = sorted(cache.glob("balls-*.npz"))
    assert len(files) == fitted
    assert all(oct(f.stat().st_mode & 0o777) == "0o600" for f in files)
    assert oct(cache.stat().st_mode & 0o777) == "0o700"
    link_geometry._fitted_cached.cache_clear()  # as a new process
    second = optas.collision.RobotGeometry(robot)
    assert len(calls) == fitted  # nothing fitted again
    for link in first.links:
        _same(first.shapes[link], second.shapes[link])


def test_a_planted_fit_others_may_write_is_never_read(cache, monkeypatch):
    calls = _fits(monkeypatch)
    robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
    reference = optas.collision.RobotGeometry(robot)
    fitted = len(calls)
    tiny = LinkFit(np.zeros((1, 3)), np.array([1e-3]), np.array([False]))  # a cover far smaller than the link
    for f in cache.glob("balls-*.npz"):
        with open(f, "wb") as out:
            np.savez(out, centers=tiny.centers, radii=tiny.radii, exact=tiny.exact)
        os.chmod(f, 0o666)  # group- and world-writable: anyone's
    link_geometry._fitted_cached.cache_clear()
    again = optas.collision.RobotGeometry(robot)
    assert len(calls) == 2 * fitted  # every planted file treated as absent: fitted again
    for link in reference.links:
        _same(again.shapes[link], reference.shapes[link])
    assert all(oct(f.stat().st_mode & 0o777) == "0o600" for f in cache.glob("balls-*.npz"))  # replaced


def test_a_changed_mesh_is_a_new_key(tmp_path):
    from robot_paths import pybullet_robot

    copy = tmp_path / "cube.obj"
    shutil.copy(pybullet_robot("cube.obj"), copy)
    solids = (("mesh", (str(copy), (1.0, 1.0, 1.0), 0.0), np.eye(4).tobytes()),)
    key = fit_cache.fit_key(solids, b"", 0.02)
    assert fit_cache.fit_key(solids, b"", 0.02) == key
    assert fit_cache.fit_key(solids, b"", 0.01) != key  # another tolerance
    with open(copy, "ab") as out:
        out.write(b"\n")  # the same name, other content
    assert fit_cache.fit_key(solids, b"", 0.02) != key
