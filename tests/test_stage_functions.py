"""Mapped step functions: the same NLP as the flat one, compiled per kind of step.

The mapped NLP is checked against the flat SX problem it comes from (cost, rows, gradient,
Jacobian and Lagrangian Hessian at random points, as CasADi differentiates each); compiled through
the public API, against IPOPT's answer on the flat problem.
"""

from __future__ import annotations

import casadi as cs
import numpy as np
import pytest

import optas
from optas.solvers.staged import reordered_nlp
from optas.stage_functions import MIN_STEPS, staged_nlp

OBSTACLE, RADIUS = np.array([1.0, 0.1]), 0.3


def point_mass(T: int, middle_weight: float = 1.0):
    """A 2-D point mass to (2, 0) past a disc, tracking a line. The last step (no velocity) is a kind
    of its own; ``middle_weight`` ≠ 1 on the tracking of step T // 2 makes another."""
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={1: ([-3.0, -3.0], [3.0, 3.0])})
    b = optas.OptimizationBuilder(T, tasks=pm)
    X, V = b.get_model_states("pm"), b.get_model_states("pm", 1)
    x0, o, ref = b.add_parameter("x0", 2), b.add_parameter("o", 2), b.add_parameter("ref", 2, T)
    b.add_equality_constraint("start", X[:, 0], x0)
    b.integrate_model_states("pm", 1, dt=2.0 / T)
    b.enforce_model_limits("pm", 1)
    for t in range(T):
        w = middle_weight if t == T // 2 else 1.0
        b.add_cost_term(f"track_{t}", w * optas.sumsqr(X[:, t] - ref[:, t]) + 0.1 * optas.sumsqr(optas.sin(X[:, t])))
        b.add_geq_inequality_constraint(f"clear_{t}", optas.sumsqr(X[:, t] - o), RADIUS**2)
    b.add_cost_term("effort", 0.01 * optas.sumsqr(V))
    return b.build()


def _functions(nlp):
    x, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
    lam = type(x).sym("lam", g.numel())
    lag = f + cs.dot(lam, g)
    return cs.Function("d", [x, p, lam], [f, g, cs.gradient(f, x), cs.jacobian(g, x), cs.hessian(lag, x)[0]])


@pytest.mark.parametrize("in_step_order", [False, True], ids=["problem order", "step order"])
@pytest.mark.parametrize("middle_weight, kinds", [(1.0, 2), (10.0, 3)], ids=["two kinds", "a middle step apart"])
def test_the_mapped_nlp_is_the_flat_one_with_its_derivatives(middle_weight, kinds, in_step_order):
    opt = point_mass(12, middle_weight)
    layout = opt.stage_layout()
    staged = staged_nlp(opt, layout, in_step_order=in_step_order)
    assert (staged.kinds, staged.steps) == (kinds, 12)
    flat = {"x": opt.x, "p": opt.p, "f": opt.cost, "g": opt.g}
    reference = _functions(reordered_nlp(flat, layout) if in_step_order else flat)
    mapped = _functions(staged.nlp)
    rng = np.random.default_rng(3)
    for _ in range(3):
        args = (rng.standard_normal(opt.nx), rng.standard_normal(opt.np), rng.standard_normal(opt.ng))
        for a, b in zip(reference(*args), mapped(*args)):
            np.testing.assert_allclose(np.asarray(cs.DM(b).full()), np.asarray(cs.DM(a).full()), rtol=1e-12,
                                       atol=1e-12)


def _solve(solver, T):
    solver.reset_initial_seed({"pm/y/x": np.vstack([np.linspace(0, 2, T), -0.4 * np.sin(np.linspace(0, np.pi, T))])})
    solver.reset_parameters({"x0": np.zeros(2), "o": OBSTACLE,
                             "ref": np.vstack([np.linspace(0, 2, T), np.zeros(T)])})
    out = solver.solve()
    assert solver.did_solve(), solver.status
    return np.asarray(out["pm/y"])


def test_compiled_long_plans_are_mapped_step_functions_and_give_ipopts_answer(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path))
    T = MIN_STEPS
    opt = point_mass(T, middle_weight=10.0)
    reference = _solve(optas.CasADiSolver(opt).setup("ipopt"), T)
    solver = optas.CasADiSolver(opt).setup("ipopt", fast=True, compile=True)
    assert solver.mapped_steps == f"3 step functions mapped over {T} steps"
    assert "compiled as 3 step functions" in repr(solver)
    np.testing.assert_allclose(_solve(solver, T), reference, atol=1e-7)
    assert len(list(tmp_path.glob("optas_deps_*.so"))) == 1  # every function IPOPT builds, one library
    again = optas.CasADiSolver(opt).setup("ipopt", fast=True, compile=True)  # from the cache: found, not made
    assert again.mapped_steps == solver.mapped_steps
    np.testing.assert_allclose(_solve(again, T), reference, atol=1e-7)
    assert len(list(tmp_path.glob("optas_deps_*.so"))) == 1


def test_fatrop_compiled_in_step_order_gives_ipopts_answer(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path))
    T = MIN_STEPS
    opt = point_mass(T, middle_weight=10.0)
    reference = _solve(optas.CasADiSolver(opt).setup("ipopt"), T)
    for fast in (True, False):  # compiled on the fast path, and interpreted on the plain one
        solver = optas.CasADiSolver(opt).setup("fatrop", fast=fast, compile=fast)
        assert solver.stage_structure.startswith(f"{T} steps")
        assert solver.mapped_steps == (f"3 step functions mapped over {T} steps" if fast else "")
        np.testing.assert_allclose(_solve(solver, T), reference, atol=1e-6)
    assert len(list(tmp_path.glob("optas_deps_*.so"))) == 1


def test_short_plans_compile_the_flat_problem(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path))
    solver = optas.CasADiSolver(point_mass(MIN_STEPS - 1)).setup("ipopt", fast=True, compile=True)
    assert solver.mapped_steps == ""
