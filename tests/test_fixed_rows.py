"""Rows fixed by the measurement (issue 31.1): rows that depend only on parameters and on variables the
parameters fix (through fixed bounds and linear equalities such as the integration rows) are left out of
the problem; each solve checks them, and a broken one fails the solve by name while the plan solves the rest.

The reference is analytic: the row's value at the measured state (and at ``x₁ = x₀ + dt·v₀``), computed here
with NumPy, decides which cycles must fail and by how much.
"""

from __future__ import annotations

import numpy as np
import pytest

import optas
from optas.exceptions import MeasurementBrokeRowError

DT, T, RADIUS, VMAX = 0.1, 20, 0.3, 1.0


def point_mass_mpc(solver_name: str = "ipopt", error_on_fail: bool = False, **setup) -> optas.CasADiSolver:
    """T = 20 point mass: start and velocity from the measurement, ‖x_t − o‖² ≥ r² at every step."""
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={1: ([-VMAX] * 2, [VMAX] * 2)})
    b = optas.OptimizationBuilder(T=T, tasks=pm, derivs_align=True)
    x0, v0 = b.add_parameter("x0", 2), b.add_parameter("v0", 2)
    goal, obs = b.add_parameter("goal", 2), b.add_parameter("obs", 2)
    b.initial_configuration("pm", x0)
    b.initial_configuration("pm", v0, time_deriv=1)
    b.integrate_model_states("pm", 1, dt=DT)
    b.enforce_model_limits("pm", 1)
    X = b.get_model_states("pm")
    b.add_geq_inequality_constraint("obs", optas.sum1((X - obs) ** 2), RADIUS ** 2)
    b.add_cost_term("goal", optas.sumsqr(X - goal) + 1e-2 * optas.sumsqr(b.get_model_states("pm", 1)))
    return optas.CasADiSolver(b.build(), error_on_fail=error_on_fail).setup(solver_name, **setup)


def test_the_rows_the_measurement_fixes_are_found_through_the_integration_rows():
    solver = point_mass_mpc()
    fixed = solver.opt.fixed_rows
    # the obstacle row at t = 0 (x₀ measured) and t = 1 (x₁ = x₀ + dt·v₀, both measured); none after
    assert [solver.opt.g_row_name(k) for k in fixed] == ["obs[0]", "obs[1]"]


def test_a_measurement_inside_the_obstacle_fails_by_name_and_the_plan_clears_it_after():
    solver = point_mass_mpc()
    obs = np.zeros(2)
    x0 = np.array([-0.35, 0.0])  # clear by 5 cm; x₁ = x0 + dt·v0 = (-0.25, 0): 5 cm inside
    v0 = np.array([1.0, 0.0])
    solver.reset_parameters({"x0": x0, "v0": v0, "goal": [0.6, 0.0], "obs": obs})
    solver.reset_initial_seed({"pm/y": np.tile([[-0.4], [0.1]], (1, T))})  # not at the obstacle's centre
    plan = solver.solve()["pm/y"].full()
    assert not solver.did_solve()
    st = solver.status
    assert st.failure == "broken by the measurement"
    x1 = x0 + DT * v0
    gap = RADIUS ** 2 - np.sum((x1 - obs) ** 2)  # the analytic shortfall of obs[1]
    assert st.status.startswith(f"broken by the measurement: obs[1] by {gap:.3g}; no decision can change it")
    assert "obs[0]" not in st.status
    assert st.result == "solution of the rest"
    np.testing.assert_allclose(plan[:, 1], x1, atol=1e-7)  # the dynamics still hold
    assert np.all(np.linalg.norm(plan[:, 2:] - obs[:, None], axis=0) >= RADIUS - 1e-6)  # later steps clear


def test_error_on_fail_raises_the_named_error_with_the_rows():
    solver = point_mass_mpc(error_on_fail=True)
    solver.reset_parameters({"x0": [-0.25, 0.0], "v0": [0.0, 0.0], "goal": [0.6, 0.0], "obs": [0.0, 0.0]})
    solver.reset_initial_seed({"pm/y": np.tile([[-0.4], [0.1]], (1, T))})
    with pytest.raises(MeasurementBrokeRowError, match=r"broken by the measurement: obs\[0\] by") as e:
        solver.solve()
    assert [name for name, _ in e.value.rows] == ["obs[0]", "obs[1]"]


@pytest.mark.parametrize("fast, cycles", [(False, 500), (True, 4000)])
def test_a_closed_loop_with_an_obstacle_pushing_in_gives_no_wrong_verdict(fast, cycles):
    """The obstacle sweeps back and forth through the goal at 2 mm a cycle, pushing the point mass:
    every cycle whose measurement (x₀, or x₁ = x₀ + dt·v₀) is inside it fails by name and returns a
    plan clear from step 2 on; every other cycle solves with a clear plan (the issue's loop: 0 wrong
    verdicts in 4,000 cycles)."""
    solver = point_mass_mpc("ipopt", fast=fast)
    x, v = np.array([0.5, 0.02]), np.zeros(2)
    broken_cycles = 0
    for k in range(cycles):
        phase = (0.002 * k) % 1.6
        obs = np.array([-0.3 + (phase if phase < 0.8 else 1.6 - phase), 0.01 * np.sin(k / 50)])
        solver.reset_parameters({"x0": x, "v0": v, "goal": [0.1, 0.0], "obs": obs})
        sol = solver.solve()
        Y, V = sol["pm/y"].full(), sol["pm/dy"].full()
        x1 = x + DT * v
        gaps = RADIUS ** 2 - np.array([np.sum((x - obs) ** 2), np.sum((x1 - obs) ** 2)])
        should_break = gaps > 1e-6 * RADIUS ** 2
        if should_break.any():
            broken_cycles += 1
            assert not solver.did_solve(), (k, solver.status)
            assert solver.status.failure == "broken by the measurement", (k, solver.status)
            for t in np.flatnonzero(should_break):
                assert f"obs[{t}] by" in solver.status.status
        else:
            assert solver.did_solve(), (k, solver.status)
        assert np.all(np.linalg.norm(Y[:, 2:] - obs[:, None], axis=0) >= RADIUS - 1e-5), k
        x, v = Y[:, 1].copy(), V[:, 1].copy()
        solver.reset_initial_seed({"pm/y": np.hstack([Y[:, 1:], Y[:, -1:]]), "pm/dy": np.hstack([V[:, 1:], V[:, -1:]])})
    assert 0 < broken_cycles < cycles  # the loop met both kinds of cycle


@pytest.mark.parametrize("engine", ["serial", "threads"])
def test_a_batch_entry_whose_measurement_breaks_a_row_fails_as_its_solve_fails(engine):
    solver = point_mass_mpc("sqpmethod", solver_options={"qpsol": "qrqp"}) if engine == "threads" else point_mass_mpc()
    starts = np.array([[0.8, 0.0], [-0.28, 0.05], [0.0, 0.9]])  # the second is inside the obstacle
    params = [{"x0": s, "v0": [0.0, 0.0], "goal": s, "obs": [0.0, 0.0]} for s in starts]
    result = solver.solve_batch(params, engine=engine)
    alone = []
    for entry in params:
        solver.reset_parameters(entry)
        solver.reset_initial_seed({})
        solver.solve()
        alone.append((solver.did_solve(), solver.status.status))
    assert result.success.tolist() == [ok for ok, _ in alone] == [True, False, True]
    assert result.status[1] == alone[1][1] and alone[1][1].startswith("broken by the measurement: obs[0] by")
