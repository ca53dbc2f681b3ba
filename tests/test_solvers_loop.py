"""The control-loop contract: set up once, reset and re-solve many times; failure paths; labels; robots."""

from __future__ import annotations

import inspect

import casadi
import numpy as np
import pytest

import optas
from optas.exceptions import NonFiniteValueError, ShapeError, UnknownNameError
from robot_paths import kuka_lwr

# ----------------------------------------------------------------------------- helpers


def quiet_casadi(name):
    return {"ipopt": {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10},
            "qpoases": {"printLevel": "none"}}.get(name, {})


MAKERS = {
    "osqp": lambda opt, **kw: optas.OSQPSolver(opt, **kw).setup(),
    "cvxopt": lambda opt, **kw: optas.CVXOPTSolver(opt, **kw).setup(),
    "slsqp": lambda opt, **kw: optas.ScipyMinimizeSolver(opt, **kw).setup("SLSQP", tol=1e-10),
    "casadi-ipopt": lambda opt, **kw: optas.CasADiSolver(opt, **kw).setup("ipopt", quiet_casadi("ipopt")),
    "casadi-qpoases": lambda opt, **kw: optas.CasADiSolver(opt, **kw).setup(
        "qpoases", quiet_casadi("qpoases"), warm_start_duals=True),
    "casadi-osqp": lambda opt, **kw: optas.CasADiSolver(opt, **kw).setup(
        "osqp", {"osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8, "polishing": True}}),
}


class Counter:
    """Wraps a constructor and counts calls (to prove no backend object is rebuilt in the loop)."""

    def __init__(self, fn):
        self.fn, self.calls = fn, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.fn(*args, **kwargs)


@pytest.fixture
def counters(monkeypatch):
    import osqp

    out = {"nlpsol": Counter(casadi.nlpsol), "conic": Counter(casadi.conic), "OSQP": Counter(osqp.OSQP),
           "Function": Counter(casadi.Function)}
    monkeypatch.setattr(casadi, "nlpsol", out["nlpsol"])
    monkeypatch.setattr(casadi, "conic", out["conic"])
    monkeypatch.setattr(osqp, "OSQP", out["OSQP"])
    monkeypatch.setattr(casadi, "Function", out["Function"])
    return out


def controller_problem():
    """A QP whose Hessian, constraint matrix, vectors and bounds all move with the parameters."""
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 3)
    w = b.add_parameter("w")
    c = b.add_parameter("c", 3)
    a = b.add_parameter("a", 3)
    ub = b.add_parameter("ub")
    b.add_cost_term("track", w * optas.sumsqr(x - c))
    b.add_cost_term("reg", 0.1 * optas.sumsqr(x))
    b.add_leq_inequality_constraint("plane", a.T @ x, ub)
    b.add_equality_constraint("sum", x[0] + x[1] + x[2], 0.5)
    b.add_bound_inequality_constraint("box", -2.0, x, 2.0)
    return b.build()


def controller_params(k: int) -> dict:
    t = 0.05 * k
    return {"w": 1.0 + 0.5 * np.sin(t), "c": [1.5 * np.cos(t), 1.5 * np.sin(t), 0.3],
            "a": [1.0, 0.5 + 0.3 * np.cos(2 * t), -0.2], "ub": 0.4 + 0.2 * np.sin(3 * t)}


# ----------------------------------------------------------------------------- the control loop


@pytest.mark.parametrize("name", list(MAKERS))
def test_controller_loop_matches_fresh_solves_without_rebuilding(name, counters):
    opt = controller_problem()
    solver = MAKERS[name](opt)
    built = {k: c.calls for k, c in counters.items()}
    answers = []
    x_prev = np.zeros(3)
    for k in range(200):
        solver.reset_initial_seed({"x": x_prev})  # MPC style: warm start from the last answer
        solver.reset_parameters(controller_params(k))
        out = solver.solve()
        assert solver.did_solve(), f"{name} step {k}: {solver.stats().get('return_status')}"
        x_prev = np.asarray(out["x"]).flatten()
        answers.append(x_prev)
    # nothing was built in the loop: no solver object, not even a casadi.Function
    assert {k: c.calls for k, c in counters.items()} == built

    # each answer equals a fresh solve from scratch (sampled, for time) and IPOPT's answer
    for k in range(0, 200, 20):
        for ref_name in (name, "casadi-ipopt"):
            fresh = MAKERS[ref_name](opt)
            fresh.reset_parameters(controller_params(k))
            ref = np.asarray(fresh.solve()["x"]).flatten()
            np.testing.assert_allclose(answers[k], ref, atol=2e-5, err_msg=f"step {k} vs fresh {ref_name}")


def test_osqp_updates_matrices_in_place_only_when_they_change(monkeypatch):
    opt = controller_problem()
    solver = optas.OSQPSolver(opt).setup()
    calls = []
    real = solver._osqp.update
    monkeypatch.setattr(solver._osqp, "update", lambda **kw: (calls.append(sorted(kw)), real(**kw))[1])
    p = controller_params(0)
    solver.reset_parameters(p)
    solver.solve()
    solver.solve()  # same parameters: vectors only
    p2 = dict(p, c=[0.0, 0.0, 0.0])
    solver.reset_parameters(p2)
    solver.solve()  # only q moved
    p3 = dict(p2, w=3.0)
    solver.reset_parameters(p3)
    solver.solve()  # P moved
    assert "Px" not in calls[1] and "Ax" not in calls[1]
    assert "Px" not in calls[2] and "Ax" not in calls[2]
    assert "Px" in calls[3] and "Ax" not in calls[3]


def test_osqp_settings_are_honoured_and_defaults_are_tight():
    opt = controller_problem()
    s = optas.OSQPSolver(opt).setup()
    assert s._osqp.settings.verbose is False or s._osqp.settings.verbose == 0
    assert s._osqp.settings.eps_abs == pytest.approx(1e-7) and not s._osqp.settings.polishing
    s = optas.OSQPSolver(opt).setup(use_warm_start=False, settings={"eps_abs": 1e-3, "max_iter": 7, "polish": True})
    assert s._osqp.settings.eps_abs == pytest.approx(1e-3)
    assert s._osqp.settings.max_iter == 7 and s._osqp.settings.polishing
    assert not s._osqp.settings.warm_starting
    with pytest.raises(ValueError, match="not_a_setting"):
        optas.OSQPSolver(opt).setup(settings={"not_a_setting": 1})


def test_no_mutable_defaults_carry_state():
    for cls in (optas.CasADiSolver, optas.OSQPSolver, optas.CVXOPTSolver, optas.ScipyMinimizeSolver):
        for p in inspect.signature(cls.setup).parameters.values():
            assert not isinstance(p.default, (dict, list, set)), f"{cls.__name__}.setup({p.name}=...)"
    opt = controller_problem()
    settings = {"max_iter": 5}
    optas.OSQPSolver(opt).setup(settings=settings)
    assert settings == {"max_iter": 5}  # the caller's dict is not modified


# ----------------------------------------------------------------------------- failure paths


def infeasible_problem():
    # x0 + x1 ≥ 2 and x0 + x1 ≤ ub: infeasible for ub = 0; for ub = 3 the optimum of ‖x − (2, 2)‖² is (1.5, 1.5)
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    ub = b.add_parameter("ub")
    b.add_cost_term("dist", optas.sumsqr(x - 2.0))
    b.add_geq_inequality_constraint("lower", x[0] + x[1], 2.0)
    b.add_leq_inequality_constraint("upper", x[0] + x[1], ub)
    return b.build()


EXPECTED_STATUS = {"osqp": "infeasible", "casadi-ipopt": "Infeasible", "cvxopt": "", "slsqp": "",
                   "casadi-qpoases": "", "casadi-osqp": ""}


@pytest.mark.parametrize("name", list(MAKERS))
def test_infeasible_problem_reports_failure_then_recovers(name):
    opt = infeasible_problem()
    solver = MAKERS[name](opt)
    solver.reset_parameters({"ub": 0.0})
    solver.solve()
    assert solver.did_solve() is False
    status = str(solver.stats()["return_status"])
    assert status and EXPECTED_STATUS[name] in status
    assert name != "cvxopt" or solver.stats()["status"] != "optimal"

    strict = MAKERS[name](opt, error_on_fail=True)
    strict.reset_parameters({"ub": 0.0})
    with pytest.raises(RuntimeError) as e:
        strict.solve()
    assert str(strict.stats()["return_status"]) in str(e.value)

    for s in (solver, strict):  # the next solve after a failure works
        s.reset_parameters({"ub": 3.0})
        out = s.solve()
        assert s.did_solve(), s.stats().get("return_status")
        np.testing.assert_allclose(np.asarray(out["x"]).flatten(), [1.5, 1.5], atol=1e-5)


@pytest.mark.parametrize("name", ["osqp", "slsqp", "casadi-ipopt"])
def test_non_finite_parameters_and_seeds_name_the_entry(name):
    solver = MAKERS[name](controller_problem())
    with pytest.warns(RuntimeWarning, match=r"'c'.*entry \[1,0\] is nan"):
        solver.reset_parameters({"c": [0.0, np.nan, 0.0]})
    solver.solve()  # a failed solve that names the entry, whatever the backend
    assert not solver.did_solve() and "'c': entry [1,0] is nan" in solver.status.status
    with pytest.raises(NonFiniteValueError, match=r"'x'.*entry \[0,0\] is inf"):
        solver.reset_initial_seed({"x": [np.inf, 0.0, 0.0]})
    solver.reset_parameters(controller_params(0))  # still usable
    solver.solve()
    assert solver.did_solve()


# ----------------------------------------------------------------------------- labels


def test_reset_by_label_errors_and_before_setup():
    opt = controller_problem()
    solver = optas.OSQPSolver(opt)
    solver.reset_parameters(controller_params(3))  # before setup
    solver.reset_initial_seed({"x": [0.1, 0.2, 0.2]})
    solver.setup()
    a = np.asarray(solver.solve()["x"]).flatten()
    ref = MAKERS["casadi-ipopt"](opt)
    ref.reset_parameters(controller_params(3))
    np.testing.assert_allclose(a, np.asarray(ref.solve()["x"]).flatten(), atol=1e-5)

    with pytest.raises(UnknownNameError, match=r"unknown parameter 'goal'.*'a'|unknown parameter 'goal'"):
        solver.reset_parameters({"goal": [1, 2, 3]})
    with pytest.raises(KeyError, match="reset_initial_seed"):
        solver.reset_parameters({"x": [1, 2, 3]})
    with pytest.raises(UnknownNameError, match="unknown decision variable 'y'"):
        solver.reset_initial_seed({"y": 1.0})
    with pytest.raises(ShapeError, match=r"'c': expected shape 3×1"):
        solver.reset_parameters({"c": [1.0, 2.0]})
    # missing entries are zero: only w given → c = a = 0, ub = 0
    solver.reset_parameters({"w": 1.0})
    x = np.asarray(solver.solve()["x"]).flatten()
    # min ‖x‖²·1.1 s.t. Σx = 0.5 (plane row 0 ≤ 0 holds for a = 0) → x = 1/6 each
    np.testing.assert_allclose(x, [1 / 6] * 3, atol=1e-5)


def test_task_model_state_names_are_accepted_and_returned():
    pm = optas.TaskModel("point_mass", 2, time_derivs=[0, 1])
    b = optas.OptimizationBuilder(3, tasks=pm)
    Y = b.get_model_states("point_mass")
    goal = b.add_parameter("goal", 2)
    b.add_cost_term("goal", optas.sumsqr(Y[:, -1] - goal))
    b.add_cost_term("smooth", 1e-2 * optas.sumsqr(b.get_model_states("point_mass", 1)))
    b.integrate_model_states("point_mass", 1, dt=0.1)
    b.initial_configuration("point_mass", [0.0, 0.0])
    opt = b.build()
    s = optas.CVXOPTSolver(opt).setup()
    s.reset_initial_seed({"point_mass/y": np.ones((2, 3))})  # the state name, as its /x label
    s.reset_parameters({"goal": [1.0, -1.0]})
    out = s.solve()
    assert set(out) >= {"point_mass/y/x", "point_mass/dy/x", "point_mass/y", "point_mass/dy"}
    np.testing.assert_allclose(np.asarray(out["point_mass/y"]), np.asarray(out["point_mass/y/x"]))
    assert out["point_mass/y"].shape == (2, 3)
    # symmetric by construction: the last state heads for the goal
    y_end = np.asarray(out["point_mass/y"])[:, -1]
    assert y_end[0] > 0.5 and y_end[1] < -0.5 and abs(y_end[0] + y_end[1]) < 1e-6


# ----------------------------------------------------------------------------- evaluation helpers


def violations(group):
    return [v for check in group for v in check.violations]


def test_violated_constraints_checks_every_block_and_names_the_violated_rows_with_amounts():
    from test_solvers import qp_eq_ineq

    opt = qp_eq_ineq()
    s = optas.CasADiSolver(opt).setup("qpoases", {"printLevel": "none"})
    lin_eq, nl_eq, lin_ineq, nl_ineq = s.violated_constraints({"x": [0.0, 0.0, 0.0]}, {"c": [2, 1, 0]})
    # one check per block of each kind, as the published package lists them
    assert [c.label for c in lin_eq] == ["sum"] and [c.ctype for c in lin_ineq] == ["lin_ineq"] * len(lin_ineq)
    assert [(v.label, round(v.amount, 9)) for v in violations(lin_eq)] == [("sum", 1.0)]
    assert [(v.label, round(v.amount, 9)) for v in violations(lin_ineq)] == [("x2_lo", 0.1)]
    assert nl_eq == [] and nl_ineq == []
    sum_check = lin_eq[0]
    np.testing.assert_allclose(sum_check.diff.full().ravel(), [-1.0])  # g − b = 0 − 1
    # an equality is measured by |residual| from either side; a tolerance hides round-off
    lin_eq, _, lin_ineq, _ = s.violated_constraints({"x": [1.0, 0.2, 0.1 - 1e-9]}, {"c": [2, 1, 0]})
    assert [v.label for v in violations(lin_eq)] == ["sum"] and violations(lin_eq)[0].amount == pytest.approx(0.3)
    assert [v.label for v in violations(lin_ineq)] == ["diff"]  # 1 − 0.2 = 0.8 > 0.2; x2 within tolerance
    assert violations(lin_ineq)[0].amount == pytest.approx(0.6)
    assert [c.label for c in lin_ineq if c.violated] == ["diff"]


def test_evaluate_cost_and_terms_by_name():
    from test_solvers import unconstrained_qp

    s = optas.OSQPSolver(unconstrained_qp()).setup()
    p = {"c": [1.0, -2.0, 0.5]}
    terms = s.evaluate_cost_terms({"x": [2.0, -2.0, 0.5]}, p)
    assert [float(t) for t in terms] == [pytest.approx(4.0), pytest.approx(3.0)]  # in order, as DMs
    assert terms.as_dict() == {"quad": pytest.approx(4.0), "const": pytest.approx(3.0)}  # Q[0,0]·1² = 4
    assert float(terms["const"]) == pytest.approx(3.0) and isinstance(terms[0], casadi.DM)
    cost = s.evaluate_cost(np.array([2.0, -2.0, 0.5]), p)
    assert isinstance(cost, casadi.DM) and float(cost) == pytest.approx(7.0)
    with pytest.raises(UnknownNameError):
        s.evaluate_cost({"nope": 1.0}, p)


def test_interpolate_is_linear_in_time_by_default():
    traj = np.array([[0.0, 1.0, 4.0], [0.0, -1.0, -2.0]])
    f = optas.CasADiSolver.interpolate(traj, 2.0)
    np.testing.assert_allclose(f(1.0), [1.0, -1.0])
    np.testing.assert_allclose(f(0.5), [0.5, -0.5])
    g = optas.solver.Solver.interpolate(optas.DM(traj), 2.0, kind="quadratic")
    np.testing.assert_allclose(g(1.5), [2.25, -1.5], atol=1e-12)  # the parabola through the points


def test_stats_and_iterations_are_reported():
    from test_solvers import qp_eq_ineq

    for name in ("osqp", "cvxopt", "slsqp", "casadi-ipopt"):
        s = MAKERS[name](qp_eq_ineq())
        s.reset_parameters({"c": [2, 1, 0]})
        s.solve()
        assert s.did_solve() and s.number_of_iterations() > 0, name
        assert s.stats()["return_status"], name


# ----------------------------------------------------------------------------- a robot with parameter joints


def kuka_ik():
    robot = optas.RobotModel(urdf_filename=kuka_lwr(), name="kuka", time_derivs=[0],
                             param_joints=["lwr_arm_2_joint"])
    b = optas.OptimizationBuilder(1, robots=robot)
    q = b.get_robot_states_and_parameters("kuka")
    target = b.add_parameter("target", 3)
    q_nom = b.add_parameter("q_nom", robot.num_opt_joints)
    pos = robot.get_global_link_position("end_effector", q)
    b.add_cost_term("nominal", optas.sumsqr(b.get_model_states("kuka") - q_nom))
    b.add_equality_constraint("reach", pos, target)
    b.enforce_model_limits("kuka")
    return robot, b.build()


@pytest.mark.parametrize("name", ["casadi-ipopt", "slsqp"])
def test_robot_param_joints_are_filled_in(name):
    robot, opt = kuka_ik()
    q_true = np.array([0.3, 0.6, -0.4, -1.1, 0.2, 0.5, 0.0])
    target = np.asarray(robot.get_global_link_position("end_effector", q_true)).flatten()
    s = MAKERS[name](opt)
    s.reset_parameters({"kuka/q/p": [q_true[2]], "target": target, "q_nom": np.delete(q_true, 2) + 0.1})
    s.reset_initial_seed({"kuka/q": q_true + 0.05})  # full ndof rows accepted for the state name
    out = s.solve()
    assert s.did_solve(), s.stats().get("return_status")
    q = np.asarray(out["kuka/q"]).flatten()
    assert q.shape == (robot.ndof,) and q[2] == q_true[2]  # the parameter joint, exactly
    np.testing.assert_allclose(np.delete(q, 2), np.asarray(out["kuka/q/x"]).flatten())
    reached = np.asarray(robot.get_global_link_position("end_effector", q)).flatten()
    np.testing.assert_allclose(reached, target, atol=1e-6)


def test_docs_example_backend_works():
    """The 'Adding a backend' example of docs/solvers.md runs and agrees with OSQP."""
    import pathlib
    import re

    text = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "solvers.md").read_text()
    code = [c for c in re.findall(r"```python\n(.*?)```", text, re.S) if "class ProjectedGradientSolver" in c][0]
    ns: dict = {}
    exec(code, ns)
    b = optas.OptimizationBuilder(1)
    x = b.add_decision_variables("x", 2)
    c = b.add_parameter("c", 2)
    b.add_cost_term("dist", optas.sumsqr(x - c))
    b.add_bound_inequality_constraint("box", -1.0, x, 1.0)
    opt = b.build()
    mine = ns["ProjectedGradientSolver"](opt).setup()
    mine.reset_parameters({"c": [3.0, 0.25]})
    out = mine.solve()
    assert mine.did_solve()
    np.testing.assert_allclose(np.asarray(out["x"]).flatten(), [1.0, 0.25], atol=1e-8)  # projection of c on the box
    with pytest.raises(optas.exceptions.ProblemTypeError):
        ns["ProjectedGradientSolver"](controller_problem())


def test_robot_without_position_states_solves():
    # Published differential-IK scripts optimise joint velocities only (time_derivs=[1]).
    import os

    import pybullet_data
    robot = optas.RobotModel(os.path.join(pybullet_data.getDataPath(), "kuka_iiwa", "model.urdf"), time_derivs=[1])
    builder = optas.OptimizationBuilder(T=1, robots=robot, derivs_align=True)
    dq = builder.get_model_state(robot.get_name(), 0, time_deriv=1)
    builder.add_cost_term("c", optas.sumsqr(dq - 0.1))
    solver = optas.CasADiSolver(builder.build()).setup("qpoases", {"printLevel": "none"})
    solution = solver.solve()
    np.testing.assert_allclose(solution[f"{robot.get_name()}/dq"].full().ravel(), 0.1, atol=1e-9)
