"""Generated C: the scalar helpers every compiled function calls are inlined, with the same answers."""

from __future__ import annotations

import itertools

import casadi as cs
import numpy as np
import pytest

from optas import codegen

SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.5, -2.25, 1e-300, -3e300]


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "cache"))


def helpers_function() -> cs.Function:
    x, y = cs.SX.sym("x"), cs.SX.sym("y")
    out = cs.vertcat(cs.fmax(x, y), cs.fmin(x, y), cs.fabs(x), x ** 2, cs.fmax(cs.fabs(x - y), cs.fmin(x, 0)))
    return cs.Function("helpers", [x, y], [out])


def test_casadis_scalar_helpers_become_static_and_always_inlined(tmp_path, monkeypatch):
    f = helpers_function()
    monkeypatch.chdir(tmp_path)
    cg = cs.CodeGenerator("helpers.c", {"with_header": False})
    cg.add(f)
    cg.generate()
    source = (tmp_path / "helpers.c").read_text()
    patched = codegen.inline_math_helpers(source)
    for name in ("fabs", "fmax", "fmin"):
        assert f"casadi_real casadi_{name}(" in source  # CasADi generates each of them here
        assert f"\ncasadi_real casadi_{name}(" not in patched, name
        assert f"static inline __attribute__((always_inline)) casadi_real casadi_{name}(" in patched, name
    assert codegen.inline_math_helpers("int f(void) { return 0; }") == "int f(void) { return 0; }"


def test_compiled_helpers_give_the_interpreted_answers_nan_and_infinities_included():
    # C99's rule, which CasADi's interpreter follows: fmax or fmin of a NaN and a number is the number
    f = helpers_function()
    compiled = codegen.compile_function(f)
    assert compiled is not f  # compiled, not the interpreted fallback
    for x, y in itertools.product(SPECIAL, SPECIAL):
        expected = np.asarray(f(x, y)).ravel()
        got = np.asarray(compiled(x, y)).ravel()
        np.testing.assert_array_equal(np.isnan(got), np.isnan(expected), err_msg=f"x={x}, y={y}")
        np.testing.assert_array_equal(got[~np.isnan(got)], expected[~np.isnan(expected)], err_msg=f"x={x}, y={y}")


def test_a_slow_compile_is_said_on_stderr_once_and_a_quick_one_never(tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "cache"))
    x = cs.SX.sym("x", 3)
    f = cs.Function("optas_said_probe", [x], [cs.sin(x) * cs.exp(x)])
    monkeypatch.setattr(codegen, "SAY_COMPILES_AFTER", 0.0)  # every compile counts as slow
    compiled = codegen.compile_function(f)
    err = capfd.readouterr().err
    assert "optas: compiling optas_said_probe" in err and str(tmp_path / "cache") in err
    assert "optas: compiled optas_said_probe in" in err
    np.testing.assert_allclose(np.asarray(compiled([0.1, 0.2, 0.3])), np.asarray(f([0.1, 0.2, 0.3])), rtol=1e-14)
    codegen.compile_function(f)  # found in the cache: nothing compiled, nothing said
    assert capfd.readouterr().err == ""
    monkeypatch.setattr(codegen, "SAY_COMPILES_AFTER", 60.0)
    g = cs.Function("optas_quiet_probe", [x], [cs.cos(x)])
    codegen.compile_function(g)  # compiled, quickly: never said
    assert "optas_quiet_probe" not in capfd.readouterr().err
