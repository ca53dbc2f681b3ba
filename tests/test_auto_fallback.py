"""``setup("auto")``: a pick that fails does not fail the cycle. What the picked plugin fails (a
backend error, not converged, its point outside the constraints) is solved again within the same
``solve()`` by the next plugin of its fall-back chain (IPOPT last); the status names them, with the
time each took, and a cycle the pick solves pays nothing for it."""

from __future__ import annotations

import numpy as np
import pytest

import optas
import optas.solvers.auto as auto
from optas.solvers.auto import RULES, Choice, choose

T, NDOF = 40, 7
GOAL = np.linspace(-1.0, 1.0, NDOF)


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "cache"))


def joint_plan() -> optas.Optimization:
    """The joint-space plan QP of issue 30: 7 joints, T = 40 (553 variables), from rest at zero to the
    parameter ``goal`` at the last step, joint positions within ±2.5 rad and velocities within ±1 rad/s,
    the smoothest velocities."""
    arm = optas.TaskModel("arm", NDOF, time_derivs=[0, 1],
                          dlim={0: (-2.5 * np.ones(NDOF), 2.5 * np.ones(NDOF)), 1: (-np.ones(NDOF), np.ones(NDOF))})
    b = optas.OptimizationBuilder(T=T, tasks=arm)
    goal = b.add_parameter("goal", NDOF)
    b.initial_configuration("arm", np.zeros(NDOF))
    b.integrate_model_states("arm", 1, dt=0.1)
    b.add_equality_constraint("goal", b.get_model_states("arm")[:, -1], goal)
    b.add_cost_term("smooth", optas.sumsqr(b.get_model_states("arm", 1)))
    b.enforce_model_limits("arm", 0)
    b.enforce_model_limits("arm", 1)
    return b.build()


@pytest.fixture(scope="module")
def plan_cache(tmp_path_factory):
    """One compile cache for the tests of the joint plan (DAQP's compiled QP data takes seconds)."""
    return str(tmp_path_factory.mktemp("joint_plan_cache"))


@pytest.fixture
def daqp_picked(monkeypatch, plan_cache):
    """``setup("auto")`` picks DAQP (compiled fast path) for any QP: the 400-variable row, for every size."""
    monkeypatch.setenv("OPTAS_CACHE_DIR", plan_cache)
    row = next(choice for test, choice in RULES if choice.plugin == "daqp")
    monkeypatch.setattr(auto, "RULES", ((lambda s: s.kind == "qp", row),) + RULES)


def saddle_cubic() -> optas.Optimization:
    """min ½‖x‖² + p x₀x₁x₂ over the box [-2, 2]³: its Hessian is indefinite with off-diagonal
    entries away from 0 (sqpmethod's eigen-reflect convexification then has work to do)."""
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 3)
    p = b.add_parameter("p")
    b.add_cost_term("c", 0.5 * optas.sumsqr(x) + p * x[0] * x[1] * x[2])
    b.add_bound_inequality_constraint("box", -2.0, x, 2.0)
    return b.build()


#: one Jacobi sweep for eigen-reflect: sqpmethod stops without a status ("eigenvalue decomposition did
#: not converge") from any seed where the Hessian is not diagonal
BROKEN_CONVEXIFICATION = {"max_iter_eig": 1}
BAD_SEED, GOOD_SEED = [0.5, -0.4, 0.3], [0.0, 0.0, 0.0]  # GOOD_SEED is the optimum: solved at iteration 0


def _counting(solver, name: str) -> list:
    """Count calls of ``solver.<name>`` (a list that grows by one per call)."""
    calls: list = []
    method = getattr(solver, name)

    def counted(*args, **kw):
        calls.append(1)
        return method(*args, **kw)
    setattr(solver, name, counted)
    return calls


# ---------------------------------------------------------------------------------------- the chain

def test_every_pick_gets_a_chain_ending_in_ipopt_unless_it_is_ipopt_or_integer():
    from test_auto import chain, point_mass_plan

    qp = choose(chain(5, False))
    assert qp.plugin == "daqp" and qp.fallback == (auto.QP_FALLBACK, "ipopt"), qp
    assert choose(chain(500, False)).fallback == (auto.QP_FALLBACK, "ipopt")
    assert choose(chain(5, True)).fallback == ("ipopt",)  # SQP over DAQP
    assert choose(chain(700, True)).plugin == "ipopt" and choose(chain(700, True)).fallback == ()
    assert choose(chain(3, True, True)).fallback == ()  # bonmin: IPOPT would drop the integer variables
    assert choose(point_mass_plan(200, True)).fallback == ("ipopt",)  # fatrop: the rule's own rescue
    assert "then qrqp, then ipopt if daqp fails" in str(qp).replace(auto.QP_FALLBACK, "qrqp")


def test_a_user_chain_may_hold_qp_plugins_on_a_qp_and_only_nlp_plugins_on_an_nlp():
    from test_auto import point_mass_plan

    solver = optas.CasADiSolver(joint_plan()).setup("daqp", rescue=("qrqp", "ipopt"))
    assert solver.fallback == ("qrqp", "ipopt") and solver.rescue == "qrqp"
    assert "then qrqp, then ipopt if daqp fails" in repr(solver)
    with pytest.raises(optas.exceptions.UnknownSolverError, match="rescue='osqp' is not an NLP plugin"):
        optas.CasADiSolver(point_mass_plan(10, True)).setup("sqpmethod", rescue=["ipopt", "osqp"])
    with pytest.raises(optas.exceptions.UnknownSolverError, match="rescue='nosuch' is neither"):
        optas.CasADiSolver(joint_plan()).setup("daqp", rescue="nosuch")


# ----------------------------------------------------------------------- the joint plan QP of issue 30

def test_daqp_alone_does_not_converge_on_the_joint_plan():
    opt = joint_plan()
    assert opt.nx == 553
    solver = optas.CasADiSolver(opt).setup("daqp")
    solver.reset_parameters({"goal": GOAL})
    solver.solve()
    assert not solver.did_solve()
    assert solver.status.status.startswith("not converged (backend: 0)"), solver.status


def test_auto_picking_daqp_on_the_joint_plan_is_solved_by_its_fallback(daqp_picked):
    opt = joint_plan()
    solver = optas.CasADiSolver(opt).setup("auto")
    assert solver.picked.plugin == "daqp" and solver.fallback == (auto.QP_FALLBACK, "ipopt")
    solver.reset_parameters({"goal": GOAL})
    Y = solver.solve()["arm/y"].full()
    assert solver.did_solve(), solver.status
    for name in ("qrqp", "ipopt"):  # the optimum, solved independently
        ref = optas.CasADiSolver(opt).setup(name)
        ref.reset_parameters({"goal": GOAL})
        np.testing.assert_allclose(Y, ref.solve()["arm/y"].full(), atol=1e-6, err_msg=name)
    words = solver.status.status
    # DAQP's compiled loop says "not converged (backend: 0)", or on some calls "solved" at a point that
    # breaks the goal rows: either way a failure, in its words
    assert f"({auto.QP_FALLBACK}, after daqp: " in words and ("not converged (backend: 0)" in words or
                                                              "constraints violated" in words), words
    assert words.endswith(" ms)") and " ms + " in words, words
    first, second = solver.status.fallback
    assert (first.plugin, first.solved, second.plugin, second.solved) == ("daqp", False, auto.QP_FALLBACK, True)
    assert first.seconds > 0 and second.seconds > 0 and second.start == "seed"
    assert solver.stats()["fallback"] == solver.status.fallback


def test_auto_without_its_fallback_keeps_the_picks_failure(daqp_picked):
    solver = optas.CasADiSolver(joint_plan()).setup("auto", rescue=False)
    assert solver.picked.fallback and solver.fallback == () and "then" not in repr(solver)
    solver.reset_parameters({"goal": GOAL})
    solver.solve()
    assert not solver.did_solve() and "osqp" not in solver.status.status, solver.status
    assert solver._rescue is None and solver.status.fallback == ()


def test_when_every_plugin_of_the_chain_fails_the_status_gives_each_reason():
    solver = optas.CasADiSolver(joint_plan()).setup("daqp", rescue=("daqp", "ipopt"))  # daqp again: fails too
    solver._fallbacks[1] = optas.CasADiSolver(joint_plan()).setup("ipopt", {"ipopt.max_iter": 1})
    solver.reset_parameters({"goal": GOAL})
    solver.solve()
    assert not solver.did_solve()
    words = solver.status.status
    assert words.startswith("not converged (backend: 0; daqp from the same seed: not converged (backend: 0); "
                            "ipopt from the same seed: maximum iterations "
                            "(backend: Maximum_Iterations_Exceeded); "), words
    assert solver.status.failure == "not converged"  # the pick's failure, whatever the others said
    assert [a.plugin for a in solver.status.fallback] == ["daqp", "daqp", "ipopt"]
    assert not any(a.solved for a in solver.status.fallback)


# ------------------------------------------------------------------------------ a forced backend error

@pytest.mark.parametrize("fast", [True, False])
def test_a_backend_error_of_the_pick_is_solved_by_ipopt_and_the_next_cycle_by_the_pick(fast):
    opt = saddle_cubic()
    if fast:
        solver = optas.CasADiSolver(opt).setup("auto", BROKEN_CONVEXIFICATION)
        assert solver.picked.plugin == "sqpmethod" and solver.fallback == ("ipopt",)
    else:
        solver = optas.CasADiSolver(opt).setup("sqpmethod", {"convexify_strategy": "eigen-reflect",
                                                             **BROKEN_CONVEXIFICATION}, rescue="ipopt")
    solver.reset_parameters({"p": 1.0})
    solver.reset_initial_seed({"x": BAD_SEED})
    x = solver.solve()["x"].full().ravel()
    assert solver.did_solve(), solver.status
    ref = optas.CasADiSolver(opt).setup("ipopt")
    ref.reset_parameters({"p": 1.0})
    ref.reset_initial_seed({"x": BAD_SEED})
    np.testing.assert_allclose(x, ref.solve()["x"].full().ravel(), atol=1e-8)
    words = solver.status.status
    assert words.startswith("Solve_Succeeded (ipopt, after sqpmethod: backend error (backend: sqpmethod stopped "
                            "without a status"), words
    assert "max_iter_eig" in words and words.endswith(" ms)")
    assert [a.plugin for a in solver.status.fallback] == ["sqpmethod", "ipopt"]

    calls = _counting(solver._rescue, "_solve")
    solver.reset_initial_seed({"x": GOOD_SEED})
    solver.solve()
    assert solver.did_solve() and "ipopt" not in solver.status.status, solver.status
    assert calls == [] and solver.status.fallback == ()


def test_a_pick_that_raises_is_solved_by_its_fallback():
    solver = optas.CasADiSolver(saddle_cubic()).setup("auto")
    solver.reset_parameters({"p": 1.0})
    solver.reset_initial_seed({"x": BAD_SEED})
    plugin = solver._solve_with_plugin

    def raises_once():
        solver._solve_with_plugin = plugin
        raise RuntimeError("the plugin's memory is gone")
    solver._solve_with_plugin = raises_once
    solver.solve()
    assert solver.did_solve(), solver.status
    words = solver.status.status
    assert "(ipopt, after sqpmethod: backend error: RuntimeError: the plugin's memory is gone; " in words, words
    solver.solve()  # the pick again
    assert solver.did_solve() and solver.status.fallback == ()


# ------------------------------------------------------------------------------ no cost on success

def test_cycles_the_pick_solves_never_build_the_fallback_or_measure_anything_more():
    from test_auto import chain

    opt = chain(5, True)  # SQP over DAQP, compiled fast path: the fast path measures the violation itself
    solver = optas.CasADiSolver(opt).setup("auto")
    assert solver.fallback == ("ipopt",)
    measured = _counting(solver, "_violation")
    rng = np.random.default_rng(0)
    for _ in range(50):
        solver.reset_initial_seed({"m/y": rng.uniform(-1, 1, 5)})
        solver.solve()
        assert solver.did_solve(), solver.status
        assert solver.status.fallback == ()
    assert solver._rescue is None and solver._fallbacks == [None]
    assert measured == []


# -------------------------------------------------------------------------------------------- batch

def test_a_batch_map_confirms_only_what_the_pick_solved_and_the_rest_falls_back():
    from optas.batch.native import thread_safety

    opt = saddle_cubic()
    solver = optas.CasADiSolver(opt).setup("auto", BROKEN_CONVEXIFICATION)
    assert thread_safety(solver) is None  # SQP over DAQP: the serial engine maps the whole solve
    seeds = {"x": np.array([GOOD_SEED, BAD_SEED, GOOD_SEED, BAD_SEED])}
    params = {"p": np.ones(4)}
    solved_alone = _counting(solver, "_solve_once")
    result = solver.solve_batch(params, seeds, engine="serial")
    assert list(result.success) == [True] * 4, result.status
    assert len(solved_alone) == 2  # the map confirmed the two the pick solved
    assert all("(ipopt, after sqpmethod: backend error" in result.status[i] for i in (1, 3)), result.status
    assert not any("ipopt" in result.status[i] for i in (0, 2)), result.status
    ref = optas.CasADiSolver(opt).setup("ipopt")
    ref.reset_parameters({"p": 1.0})
    ref.reset_initial_seed({"x": BAD_SEED})
    x_ref = ref.solve()["x"].full().ravel()
    np.testing.assert_allclose(result.stack("x")[1].ravel(), x_ref, atol=1e-8)


def test_a_batch_of_joint_plans_daqp_fails_is_solved_by_the_fallback(daqp_picked):
    solver = optas.CasADiSolver(joint_plan()).setup("auto")
    goals = np.array([GOAL, -GOAL, 0.5 * GOAL])
    result = solver.solve_batch({"goal": goals}, engine="serial")
    assert list(result.success) == [True] * 3, result.status
    assert all(f"({auto.QP_FALLBACK}, after daqp" in s for s in result.status), result.status


def test_choice_fields_and_words():
    c = Choice("daqp", {}, True, True, "a QP", fallback=("piqp", "ipopt"))
    assert str(c) == "daqp, fast path, compiled: a QP; then piqp, then ipopt if daqp fails"
