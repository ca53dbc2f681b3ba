"""The control-loop fast path (``CasADiSolver.setup(..., fast=True[, compile=True])``) gives the
same answers as the plain path, reports failures truthfully and compiles once per problem."""

import numpy as np
import pytest

import optas
from optas import codegen
from robot_paths import kuka_lwr

DT, TOL = 0.01, 1e-3
EE = "end_effector_ball"
SQP_QUIET = {"qpsol": "qrqp", "print_time": 0, "print_iteration": False, "print_header": False,
             "print_status": False, "qpsol_options": {"print_iter": False, "print_header": False}}
# the benchmark's fast configuration for the nonconvex (manipulability) step
SQP_OVER_DAQP = {**SQP_QUIET, "qpsol": "daqp", "qpsol_options": {"error_on_fail": False},
                 "convexify_strategy": "regularize", "tol_du": 1e-5}


def fig8_ik_problem(manipulability: bool = False):
    """The paper's differential IK step (experiment 2), written as published scripts write it."""
    robot = optas.RobotModel(urdf_filename=str(kuka_lwr()), time_derivs=[0])
    name = robot.get_name()
    builder = optas.OptimizationBuilder(T=1, robots=[robot])
    qc = builder.add_parameter("qc", robot.ndof)
    pg = builder.add_parameter("pg", 3)
    q = builder.get_model_state(name, t=0)
    qd = (q - qc) / DT
    p = robot.get_global_link_position(EE, qc) + DT * robot.get_global_link_linear_jacobian(EE, qc) @ qd
    w = robot.get_global_link_angular_geometric_jacobian(EE, qc) @ qd
    builder.add_cost_term("min_qd", optas.sumsqr(qc - q))
    if manipulability:
        J = robot.get_global_link_geometric_jacobian(EE, q)
        builder.add_cost_term("manipulability", -optas.sqrt(optas.det(J @ J.T)))
    for i in range(3):
        builder.add_leq_inequality_constraint(f"pos_{i}", optas.sumsqr(p[i] - pg[i]), TOL**2)
        builder.add_leq_inequality_constraint(f"ang_{i}", optas.sumsqr(w[i]), TOL**2)
    builder.add_leq_inequality_constraint("lower", robot.lower_actuated_joint_limits, q)
    builder.add_leq_inequality_constraint("upper", q, robot.upper_actuated_joint_limits)
    return robot, builder.build()


def track(solver, robot, steps=60):
    name = robot.get_name()
    pos = robot.get_global_link_position_function(EE)
    q = np.deg2rad([0, 30, 0, -90, 0, -30, 0])
    p0 = pos(q).full().ravel()
    out = []
    for k in range(steps):
        t = k * DT
        solver.reset_initial_seed({f"{name}/q/x": q})
        solver.reset_parameters({"qc": q, "pg": p0 + 0.2 * np.array([0.0, np.sin(t), np.sin(0.5 * t)])})
        q = solver.solve()[f"{name}/q"].full().ravel()
        assert solver.did_solve(), solver.stats()
        out.append(q)
    return np.array(out)


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "cache"))


@pytest.mark.parametrize("plugin,options", [("daqp", {}), ("qpoases", {"printLevel": "none"})])
@pytest.mark.parametrize("compile", [False, True])
def test_fast_path_tracks_like_the_plain_path(plugin, options, compile):
    robot, opt = fig8_ik_problem()
    plain = optas.CasADiSolver(opt).setup(plugin, options)
    fast = optas.CasADiSolver(opt).setup(plugin, options, fast=True, compile=compile)
    q_fast = track(fast, robot)
    np.testing.assert_allclose(q_fast, track(plain, robot), atol=1e-9)
    # An interior-point solver of the untransformed problem agrees to its own accuracy.
    ipopt = optas.CasADiSolver(opt).setup("ipopt", {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes"})
    np.testing.assert_allclose(q_fast, track(ipopt, robot), atol=1e-4)
    if compile:
        assert fast._fast.compiled != "no"


def test_compiled_loop_matches_and_is_cached(tmp_path):
    # qrqp's loop has C code generation: the whole solve becomes one library, built once.
    robot, opt = fig8_ik_problem()
    plain = optas.CasADiSolver(opt).setup("qrqp", {"print_iter": False, "print_header": False})
    fast = optas.CasADiSolver(opt).setup("qrqp", {"print_iter": False, "print_header": False}, fast=True, compile=True)
    assert fast._fast.compiled == "solver loop and problem functions"
    np.testing.assert_allclose(track(fast, robot, 20), track(plain, robot, 20), atol=1e-7)
    libraries = sorted(codegen.cache_dir().glob("*.so"))
    stamps = [lib.stat().st_mtime_ns for lib in libraries]
    optas.CasADiSolver(opt).setup("qrqp", {"print_iter": False, "print_header": False}, fast=True, compile=True)
    assert sorted(codegen.cache_dir().glob("*.so")) == libraries  # same hash, nothing new
    assert [lib.stat().st_mtime_ns for lib in libraries] == stamps  # and nothing recompiled


def infeasible_switch_problem():
    from test_truthful_solves import qp_switch  # 1 ≤ y₀ + y₁ ≤ lim: infeasible for lim < 1

    return qp_switch()


@pytest.mark.parametrize("plugin,options", [("daqp", {}), ("qpoases", {"printLevel": "none"}), ("osqp", {}),
                                            ("sqpmethod", SQP_OVER_DAQP)])
def test_fast_path_failure_is_reported_then_recovers(plugin, options, capfd):
    solver = optas.CasADiSolver(infeasible_switch_problem()).setup(plugin, options, fast=True)
    for lim, feasible in [(3.0, True), (0.0, False), (3.0, True)]:
        solver.reset_parameters({"lim": lim})
        y = solver.solve()["m/y"].full().ravel()
        assert solver.did_solve() is feasible
        if feasible:
            np.testing.assert_allclose(y, [1.0, 1.0], atol=1e-6)  # analytic optimum (constraint inactive)
        else:
            assert "fast path" not in str(solver.stats().get("return_status"))
    # A failed cycle is reported through did_solve and stats, not by CasADi dumping the plugin's inputs.
    printed = capfd.readouterr()
    assert "Input 0" not in printed.out + printed.err
    with pytest.raises(RuntimeError):
        strict = optas.CasADiSolver(infeasible_switch_problem(), error_on_fail=True).setup(plugin, options, fast=True)
        strict.reset_parameters({"lim": 0.0})
        strict.solve()


def test_nlp_fast_path_matches(tmp_path):
    # Rosenbrock with a parameter: minimum at (a, a²).
    builder = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = builder.get_model_state("m", 0)
    a = builder.add_parameter("a")
    builder.add_cost_term("rosenbrock", (a - y[0]) ** 2 + 100 * (y[1] - y[0] ** 2) ** 2)
    builder.add_leq_inequality_constraint("box", y[0], 5.0)
    opt = builder.build()
    solver = optas.CasADiSolver(opt).setup("ipopt", {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes"},
                                           fast=True, warm_start_duals=True)
    for value in (1.0, 1.5, 0.5):
        solver.reset_parameters({"a": value})
        solver.reset_initial_seed({"m/y": [0.0, 0.0]})
        np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), [value, value**2], atol=1e-6)
        assert solver.did_solve()


def test_without_a_compiler_it_runs_interpreted_with_a_warning(monkeypatch):
    monkeypatch.setattr(codegen, "find_compiler", lambda: None)
    from optas.solvers import fast_path

    monkeypatch.setattr(fast_path, "find_compiler", lambda: None)
    robot, opt = fig8_ik_problem()
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        solver = optas.CasADiSolver(opt).setup("daqp", fast=True, compile=True)
    assert solver._fast.compiled == "no"
    reference = optas.CasADiSolver(opt).setup("daqp")
    np.testing.assert_allclose(track(solver, robot, 10), track(reference, robot, 10), atol=1e-9)


def test_nlp_without_a_compiler_runs_interpreted_with_a_warning(monkeypatch):
    monkeypatch.setattr(codegen, "find_compiler", lambda: None)
    from optas.solvers import fast_path

    monkeypatch.setattr(fast_path, "find_compiler", lambda: None)
    robot, opt = fig8_ik_problem(manipulability=True)
    options = SQP_OVER_DAQP
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        solver = optas.CasADiSolver(opt).setup("sqpmethod", options, fast=True, compile=True)
    assert solver._fast.compiled == "no"
    assert not list(codegen.cache_dir().glob("*.so"))
    reference = optas.CasADiSolver(opt).setup("sqpmethod", options)
    np.testing.assert_allclose(track(solver, robot, 10), track(reference, robot, 10), atol=1e-9)


def test_compile_needs_fast():
    robot, opt = fig8_ik_problem()
    with pytest.raises(ValueError, match="fast=True"):
        optas.CasADiSolver(opt).setup("daqp", compile=True)


@pytest.mark.parametrize("plugin,options,compiled_options", [
    ("ipopt", {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes"}, ["grad_f", "hess_lag", "jac_g"]),
    ("sqpmethod", SQP_QUIET, ["hess_lag", "jac_fg"]),
    # a quasi-Newton Hessian: the plugin builds no Hessian, so none is compiled
    ("sqpmethod", {**SQP_QUIET, "hessian_approximation": "limited-memory"}, ["jac_fg"]),
    # a plugin without derivative options: it differentiates the compiled function's jac_ externals
    ("blocksqp", {"print_time": 0, "print_header": False, "print_iteration": False}, []),
])
def test_compiled_nlp_derivatives_match_and_are_cached(plugin, options, compiled_options):
    # Constrained Rosenbrock: the optimum is (a, a²) when it lies inside the disc, on its edge otherwise.
    builder = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = builder.get_model_state("m", 0)
    a = builder.add_parameter("a")
    builder.add_cost_term("rosenbrock", (a - y[0]) ** 2 + 100 * (y[1] - y[0] ** 2) ** 2)
    builder.add_leq_inequality_constraint("disc", optas.sumsqr(y), 1.5)
    opt = builder.build()
    compiled_nlp = codegen.compiled_nlp(opt.x, opt.p, opt.cost, opt.g, plugin, options)
    assert sorted(compiled_nlp.options) == compiled_options
    plain = optas.CasADiSolver(opt).setup(plugin, options)
    compiled = optas.CasADiSolver(opt).setup(plugin, options, fast=True, compile=True)
    # sqpmethod over qrqp: its whole loop is generated too (optas.solvers.whole_loop), a library of its own
    whole_loop = plugin == "sqpmethod" and options.get("qpsol") == "qrqp"
    assert compiled._fast.compiled == ("solver loop and problem functions" if whole_loop else "problem functions")
    libraries = sorted(codegen.cache_dir().glob("optas_nlp_*.so"))
    assert len(libraries) == 1 + whole_loop
    for value in (1.0, 1.2, 0.3):
        for solver in (plain, compiled):
            solver.reset_parameters({"a": value})
            solver.reset_initial_seed({"m/y": [0.5, 0.5]})
        y_compiled = compiled.solve()["m/y"].full().ravel()
        np.testing.assert_allclose(y_compiled, plain.solve()["m/y"].full().ravel(), atol=1e-7)
        assert compiled.did_solve() and plain.did_solve()
        if value == 0.3:
            np.testing.assert_allclose(y_compiled, [0.3, 0.09], atol=1e-5)
        else:
            assert np.sum(y_compiled**2) == pytest.approx(1.5, abs=1e-6)
    optas.CasADiSolver(opt).setup(plugin, options, fast=True, compile=True)
    assert sorted(codegen.cache_dir().glob("optas_nlp_*.so")) == libraries  # cached: nothing rebuilt


def test_compiled_manipulability_ik_tracks_like_the_plain_path():
    # The fig-8 step with the manipulability term: its compiled Hessian steers the SQP exactly as
    # the interpreted one does, and IPOPT on the same problem lands on the same path.
    robot, opt = fig8_ik_problem(manipulability=True)
    options = SQP_OVER_DAQP
    fast = optas.CasADiSolver(opt).setup("sqpmethod", options, fast=True, compile=True)
    plain = optas.CasADiSolver(opt).setup("sqpmethod", options)
    q_fast = track(fast, robot, 30)
    np.testing.assert_allclose(q_fast, track(plain, robot, 30), atol=1e-8)
    ipopt = optas.CasADiSolver(opt).setup("ipopt", {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes"})
    np.testing.assert_allclose(q_fast, track(ipopt, robot, 30), atol=1e-4)


def test_native_code_is_keyed_by_the_cpu(monkeypatch):
    flags = codegen.nlp_flags()
    assert codegen.find_compiler() is not None and codegen.NATIVE_FLAG in flags  # gcc here takes it
    x = optas.SX.sym("x")
    f = optas.Function("f", [x], [x + 1])
    key = codegen.function_hash(f, flags)
    portable = codegen.function_hash(f, codegen.DEFAULT_FLAGS)
    monkeypatch.setattr(codegen, "_cpu_identity", lambda: "another cpu")
    assert codegen.function_hash(f, flags) != key
    assert codegen.function_hash(f, codegen.DEFAULT_FLAGS) == portable  # portable code is not CPU-specific
