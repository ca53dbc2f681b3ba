"""``CasADiSolver.setup("auto")`` picks by problem kind and size, says what it picked, and solves
to the same optimum as IPOPT (or the analytic one)."""

from __future__ import annotations

import numpy as np
import pytest

import optas
from optas.solvers.auto import RULES, Shape, choose, shape_of


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", str(tmp_path / "cache"))


def chain(n: int, nonlinear: bool, discrete: bool = False):
    """min Σ (y_i − i/n)² (+ y_i⁴) s.t. y_i − y_{i+1} ≤ 0.1: the optimum is y_i = i/n for the QP."""
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", n, is_discrete=discrete))
    y = b.get_model_state("m", 0)
    target = np.arange(n) / n
    b.add_cost_term("c", optas.sumsqr(y - target) + (optas.sumsqr(y ** 2) if nonlinear else 0))
    b.add_leq_inequality_constraint("steps", y[:-1] - y[1:], 0.1)
    b.add_bound_inequality_constraint("box", -2.0, y, 2.0)
    return b.build()


@pytest.mark.parametrize("n,nonlinear,discrete,plugin", [
    (5, False, False, "daqp"), (500, False, False, "highs"), (5, True, False, "sqpmethod"),
    (200, True, False, "sqpmethod"), (700, True, False, "ipopt"), (3, True, True, "bonmin"),
])
def test_auto_picks_by_kind_and_size_and_solves_like_ipopt(n, nonlinear, discrete, plugin):
    opt = chain(n, nonlinear, discrete)
    solver = optas.CasADiSolver(opt).setup("auto")
    assert solver.picked.plugin == solver.solver_name == plugin
    assert f"auto: {solver.picked.reason}" in repr(solver)
    assert (solver._fast is not None) == solver.picked.fast
    y = solver.solve()["m/y"].full().ravel()
    assert solver.did_solve(), solver.status
    if discrete:
        np.testing.assert_array_equal(y, np.round(y))
        return
    ref = optas.CasADiSolver(opt).setup("ipopt", {"ipopt.tol": 1e-10})
    np.testing.assert_allclose(y, ref.solve()["m/y"].full().ravel(), atol=1e-5)
    if not nonlinear:
        np.testing.assert_allclose(y, np.arange(n) / n, atol=1e-6)


def point_mass_plan(T: int, quartic: bool, obstacle: bool = False) -> optas.Optimization:
    """A T-step point-mass plan from the origin towards (1, 0.5), speed ≤ 1; a y⁴ term makes the cost
    non-quadratic; the obstacle (‖y − (0.5, 0.2)‖² ≥ 0.15²) a nonlinear constraint."""
    pm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={1: ([-1.0, -1.0], [1.0, 1.0])})
    b = optas.OptimizationBuilder(T=T, tasks=pm, derivs_align=True)
    b.initial_configuration("pm", [0.0, 0.0])
    b.integrate_model_states("pm", 1, dt=0.1)
    b.enforce_model_limits("pm", 1)
    Y = b.get_model_states("pm")
    quartic_term = 0.01 * optas.sumsqr(Y ** 2) if quartic else 0
    b.add_cost_term("goal", optas.sumsqr(Y - np.array([[1.0], [0.5]])) + quartic_term)
    if obstacle:
        b.add_geq_inequality_constraint("obstacle", optas.sum1((Y - np.array([[0.5], [0.2]])) ** 2), 0.15 ** 2)
    return b.build()


@pytest.mark.parametrize("T,quartic,obstacle,plugin,words", [
    (10, True, False, "sqpmethod", "eigen-reflect"), (10, False, True, "sqpmethod", "quadratic cost"),
    (200, True, False, "fatrop", "step order"), (200, True, True, "fatrop", "step order"),
])
def test_a_trajectory_goes_by_size_and_cost_and_solves_like_ipopt(T, quartic, obstacle, plugin, words):
    opt = point_mass_plan(T, quartic, obstacle)
    assert shape_of(opt).stages == T
    solver = optas.CasADiSolver(opt).setup("auto")
    assert solver.picked.plugin == plugin and words in solver.picked.reason, solver.picked
    y = solver.solve()["pm/y"].full()
    assert solver.did_solve(), solver.status
    ref = optas.CasADiSolver(opt).setup("ipopt", {"ipopt.tol": 1e-10})
    y_ref = ref.solve()["pm/y"].full()
    assert ref.did_solve()
    if plugin != "fatrop":
        np.testing.assert_allclose(y, y_ref, atol=1e-5)
        return
    # fatrop stops at a tolerance of 1e-6 (solvers.auto.FATROP_LONG): the same optimum to 1e-6 of the
    # cost, the plan within 0.5 mm of IPOPT's at 1e-10
    assert "in step order" in solver.stage_structure
    if obstacle:  # the obstacle row of each step: one step function mapped over the steps
        assert solver.mapped_steps == "1 step function mapped over 200 steps", solver.mapped_steps

    def cost(Y):
        c = np.sum((Y - np.array([[1.0], [0.5]])) ** 2) + (0.01 * np.sum(Y ** 4) if quartic else 0.0)
        return float(c)
    assert cost(y) == pytest.approx(cost(y_ref), rel=1e-6)
    np.testing.assert_allclose(y, y_ref, atol=5e-4)


def test_the_rules_are_read_in_order_and_every_problem_gets_one():
    shapes = [shape_of(chain(n, nl)) for n in (3, 60, 900) for nl in (False, True)]
    for s in shapes:
        firsts = [c for test, c in RULES if test(s)]
        assert firsts, s
    assert choose(chain(3, True)).options["qpsol"] == "daqp"
    assert choose(chain(60, True)).options["convexify_strategy"] == "eigen-reflect"


def test_auto_takes_the_users_options_over_its_own():
    solver = optas.CasADiSolver(chain(5, True)).setup("auto", {"max_iter": 7})
    assert solver._options["max_iter"] == 7 and solver._options["qpsol"] == "daqp"


def test_auto_without_a_compiler_runs_interpreted_and_says_so(monkeypatch):
    import optas.solvers.auto as auto

    monkeypatch.setattr(auto, "find_compiler", lambda: None)
    solver = optas.CasADiSolver(chain(5, False)).setup("auto")
    assert not solver.picked.compile and "no C compiler" in solver.picked.reason
    np.testing.assert_allclose(solver.solve()["m/y"].full().ravel(), np.arange(5) / 5, atol=1e-6)


@pytest.fixture(scope="module")
def long_plan_cache(tmp_path_factory):
    """One compile cache for the tests of the same long plan (each compile takes several seconds)."""
    return str(tmp_path_factory.mktemp("long_plan_cache"))


@pytest.mark.parametrize("fast", [True, False])
def test_a_long_plan_that_fatrop_fails_is_solved_by_ipopt_from_its_last_iterate(fast, long_plan_cache, monkeypatch):
    # setup("auto") on a long plan picks fatrop; a solve it fails (here: capped at 3 iterations) is
    # solved again by IPOPT from fatrop's last iterate at the same parameters, and the status says both
    monkeypatch.setenv("OPTAS_CACHE_DIR", long_plan_cache)
    opt = point_mass_plan(160, True, obstacle=True)
    if fast:
        solver = optas.CasADiSolver(opt).setup("auto", {"fatrop": {"max_iter": 3}})
        assert solver.picked.plugin == "fatrop" and solver.picked.rescue == "ipopt"
    else:  # the same rescue through the ordinary path
        solver = optas.CasADiSolver(opt).setup("fatrop", {"fatrop": {"max_iter": 3}}, rescue="ipopt")
    assert "then ipopt if fatrop fails" in repr(solver)
    y = solver.solve()["pm/y"].full()
    assert solver.did_solve(), solver.status
    words = solver.status.status
    assert words.startswith("Solve_Succeeded (ipopt, after fatrop: maximum iterations (backend: maximum "
                            "iterations reached (fatrop return flag 1)); "), words
    assert [(a.plugin, a.start) for a in solver.status.fallback] == [("fatrop", "seed"), ("ipopt", "last iterate")]
    ref = optas.CasADiSolver(opt).setup("ipopt")
    np.testing.assert_allclose(y, ref.solve()["pm/y"].full(), atol=1e-5)  # the same optimum, to IPOPT's tolerance
    assert solver.status.iterations < ref.status.iterations  # IPOPT's own count, from fatrop's iterate: fewer


def test_when_the_rescue_fails_too_the_status_gives_both_reasons(long_plan_cache, monkeypatch):
    monkeypatch.setenv("OPTAS_CACHE_DIR", long_plan_cache)
    opt = point_mass_plan(160, True, obstacle=True)
    solver = optas.CasADiSolver(opt).setup("auto", {"fatrop": {"max_iter": 3}})
    solver._rescue = optas.CasADiSolver(opt).setup("ipopt", {"ipopt.max_iter": 2}, fast=True)  # capped too
    solver.solve()
    assert not solver.did_solve()
    words = solver.status.status
    assert words.startswith("maximum iterations (backend: maximum iterations reached (fatrop return flag 1); "
                            "ipopt from fatrop's last iterate: maximum iterations "
                            "(backend: Maximum_Iterations_Exceeded); "), words


def test_auto_without_its_rescue_reports_its_plugins_own_failure():
    # rescue=False: no second plugin, so a failure costs no second solve (a controller's deadline)
    opt = point_mass_plan(200, True, True)  # fatrop, with IPOPT as the rule's rescue
    solver = optas.CasADiSolver(opt).setup("auto", {"fatrop": {"max_iter": 2}}, rescue=False)
    assert solver.picked.rescue == "ipopt" and solver.rescue == "" and "then ipopt" not in repr(solver)
    solver.solve()
    assert not solver.did_solve() and "ipopt" not in solver.status.status, solver.status
    assert solver._rescue is None


def test_a_rescue_that_is_no_nlp_plugin_is_refused_at_setup():
    words = "rescue='osqp' is not an NLP plugin; installed: ipopt"
    with pytest.raises(optas.exceptions.UnknownSolverError, match=words):
        optas.CasADiSolver(point_mass_plan(10, True)).setup("sqpmethod", rescue="osqp")


@pytest.mark.parametrize("steps,plugin", [(50, "fatrop"), (1000, "fatrop"), (1001, "ipopt"), (0, "ipopt")])
def test_a_long_plan_goes_to_fatrop_up_to_1000_steps_in_step_order(steps, plugin):
    # above 1000 steps IPOPT: CasADi's fatrop interface sets up in time quadratic in the steps;
    # without a step order (0) fatrop has no structure to work on
    shape = Shape("nlp", nx=14 * max(steps, 60), ng=8 * max(steps, 60), stages=max(steps, 60),
                  quadratic_cost=False, step_order=steps)
    picked = next(choice for test, choice in RULES if test(shape))
    assert picked.plugin == plugin


def test_a_small_nlp_far_from_its_answer_is_solved_pose_ik_from_the_middle_of_the_ranges():
    # at 9b6354a "auto" regularised the Hessian here and reached the iteration limit on every target
    from optas.examples import ik_dataset
    from robot_paths import PinocchioReference, kuka_lwr

    robot, opt = ik_dataset.pose_ik_problem(str(kuka_lwr()), "end_effector_ball")
    solver = optas.CasADiSolver(opt).setup("auto")
    assert solver.picked.plugin == "sqpmethod" and solver._options["qpsol"] == "daqp"
    pin = PinocchioReference(str(kuka_lwr()), robot.actuated_joint_names)
    lo, up = ik_dataset.joint_limits(robot)
    name = f"{robot.get_name()}/q"

    def cost(q, target):  # the problem's cost, from Pinocchio's forward kinematics
        pin.placements(q)
        T = pin.transform("end_effector_ball")
        return 100 * np.sum((T[:3, 3] - target[:3, 3]) ** 2) + 10 * np.sum((T[:3, :3] - target[:3, :3]) ** 2)

    reached = 0
    for q in np.random.default_rng(5).uniform(lo, up, (25, robot.ndof)):
        pin.placements(q)
        target = pin.transform("end_effector_ball")
        solver.reset_parameters({"p_target": target[:3, 3], "R_target": target[:3, :3]})
        solver.reset_initial_seed({name: (lo + up) / 2})
        x = solver.solve()[name].full().ravel()
        assert solver.did_solve(), solver.status
        # a first-order optimum within the joint limits: the cost's gradient (central differences)
        # vanishes on free joints and pushes a joint at its limit outwards
        h = 1e-6
        grad = np.array([(cost(x + h * e, target) - cost(x - h * e, target)) / (2 * h) for e in np.eye(x.size)])
        at_lo, at_up = x <= lo + 1e-7, x >= up - 1e-7
        assert np.all((lo - 1e-7 <= x) & (x <= up + 1e-7))
        assert np.all(np.abs(grad[~at_lo & ~at_up]) < 1e-4), grad
        assert np.all(grad[at_lo] > -1e-4) and np.all(grad[at_up] < 1e-4), grad
        reached += cost(x, target) < 1e-10
    # from one seed an SQP ends in a local minimum of the pose error on some targets (sqpmethod over qrqp,
    # ik_dataset's configuration, reached 80 of 100 here, IPOPT 95 in 150 times the time)
    assert reached >= 15, reached


@pytest.mark.parametrize("quartic,obstacle", [(True, True), (False, True), (True, False)])
def test_real_time_iterations_on_a_trajectory_go_to_hpipm_in_step_order_and_reach_ipopts_optimum(quartic, obstacle):
    opt = point_mass_plan(20, quartic, obstacle)
    solver = optas.CasADiSolver(opt).setup("auto", real_time_iterations=1)
    assert solver.picked.plugin == "sqpmethod" and solver._options["qpsol"] == "hpipm", solver.picked
    assert "in step order" in solver.stage_structure and "HPIPM" in repr(solver)
    # one SQP step per solve, each from the last answer at the same parameters: the iterates reach the
    # optimum IPOPT finds, every one holding the constraints
    seed = np.zeros((2, 20))
    for _ in range(40):
        solver.reset_initial_seed({"pm/y/x": seed})
        seed = solver.solve()["pm/y"].full()
        assert solver.did_solve(), solver.status
    ref = optas.CasADiSolver(opt).setup("ipopt", {"ipopt.tol": 1e-10})
    y_ref = ref.solve()["pm/y"].full()
    assert ref.did_solve()
    np.testing.assert_allclose(seed, y_ref, atol=1e-5)


@pytest.mark.parametrize("quartic,obstacle", [(True, True), (False, True)])
def test_real_time_steps_over_hpipm_run_as_one_generated_loop_with_the_interpreted_steps(quartic, obstacle):
    from optas.solvers.auto import SQP_RTI_STEPS

    opt = point_mass_plan(20, quartic, obstacle)
    loop = optas.CasADiSolver(opt).setup("auto", real_time_iterations=1)
    # sqpmethod, HPIPM and the problem's functions as one C library (HPIPM's headers and library come
    # in CasADi's wheel); the per-call data of its QP blocks moved onto the stack
    assert loop._fast.compiled == "solver loop and problem functions" and loop._fast.loop.thread_safe
    chain = optas.CasADiSolver(opt).setup("sqpmethod", SQP_RTI_STEPS, fast=True, real_time_iterations=1)
    assert chain._fast.loop is None and "in step order" in chain.stage_structure
    seed = np.zeros((2, 20))
    for _ in range(15):  # the same steps, each from the last answer, to the compiler's rounding
        answers = []
        for solver in (loop, chain):
            solver.reset_initial_seed({"pm/y/x": seed})
            answers.append(solver.solve()["pm/y"].full())
        assert loop.did_solve() == chain.did_solve(), (loop.status, chain.status)
        assert "compiled solver loop" in loop.status.status
        np.testing.assert_allclose(answers[0], answers[1], rtol=0, atol=1e-8)
        seed = answers[1]


def test_a_generated_loop_is_cached_by_its_hpipm_options_too():
    # CasADi's serialized HPIPM call leaves HPIPM's own options out: a loop keyed by it alone came
    # from the cache of an earlier setup with other HPIPM options, and ran with those
    from optas.solvers.auto import SQP_RTI_STEPS

    opt = point_mass_plan(20, True, True)
    hpipm = SQP_RTI_STEPS["qpsol_options"]["hpipm"]
    answers = {}
    for iter_max in (30, 2):
        options = dict(SQP_RTI_STEPS, qpsol_options={"hpipm": dict(hpipm, iter_max=iter_max)})
        for kind, compile in (("loop", True), ("chain", False)):
            solver = optas.CasADiSolver(opt).setup("sqpmethod", options, fast=True, compile=compile,
                                                   real_time_iterations=1)
            assert (solver._fast.loop is not None) == compile
            solver.reset_initial_seed({"pm/y/x": np.zeros((2, 20))})
            answers[kind, iter_max] = solver.solve()["pm/y"].full()
    for iter_max in (30, 2):
        np.testing.assert_allclose(answers["loop", iter_max], answers["chain", iter_max], rtol=0, atol=1e-8)
    assert np.abs(answers["chain", 2] - answers["chain", 30]).max() > 1e-3


@pytest.mark.parametrize("quartic,obstacle", [(True, True), (False, True)])
@pytest.mark.parametrize("compile", [False, True])
def test_sqp_over_hpipm_to_convergence_says_it_solved_at_ipopts_optimum(quartic, obstacle, compile):
    # in its "speed_abs" mode HPIPM leaves the multipliers of the dynamics rows at zero unless asked for
    # them: sqpmethod's dual residual then never fell, and it stopped at a tiny step, reported as a failure
    # at IPOPT's optimum
    from optas.solvers.auto import SQP_RTI_STEPS

    opt = point_mass_plan(20, quartic, obstacle)
    solver = optas.CasADiSolver(opt).setup("sqpmethod", dict(SQP_RTI_STEPS, max_iter=50), fast=True,
                                           compile=compile)
    y = solver.solve()["pm/y"].full()
    assert solver.did_solve(), solver.status
    ref = optas.CasADiSolver(opt).setup("ipopt", {"ipopt.tol": 1e-10})
    y_ref = ref.solve()["pm/y"].full()
    assert ref.did_solve()
    np.testing.assert_allclose(y, y_ref, atol=1e-5)  # sqpmethod stops at a dual residual of 1e-6


def test_one_real_time_step_whose_duals_nobody_keeps_skips_hpipms_dynamics_multipliers():
    # they cost 3-7 % of the arm MPC's cycle; kept for a second step's Hessian, a warm start, or when asked
    opt = point_mass_plan(20, True, True)

    def computed(**setup) -> bool:
        solver = optas.CasADiSolver(opt).setup("auto", **setup)
        return solver._options["qpsol_options"]["hpipm"]["comp_dual_sol_eq"]

    assert not computed(real_time_iterations=1)
    assert computed(real_time_iterations=2) and computed(real_time_iterations=1, warm_start_duals=True)
    asked = {"qpsol_options": {"hpipm": {"comp_dual_sol_eq": True}}}
    assert computed(solver_options=asked, real_time_iterations=1)


def test_without_real_time_iterations_a_short_trajectory_keeps_its_sqp_rule():
    opt = point_mass_plan(20, True, True)
    assert choose(opt).options["qpsol"] == "qrqp"
    assert choose(opt, real_time_iterations=1).options["qpsol"] == "hpipm"
    assert choose(chain(5, True), real_time_iterations=1).options["qpsol"] == "daqp"  # one step: no trajectory


def test_a_missing_qp_plugin_skips_its_rule(monkeypatch):
    import optas.solvers.auto as auto

    monkeypatch.setattr(auto, "_qp_available", lambda name: name != "hpipm")
    assert choose(point_mass_plan(20, True, True), real_time_iterations=1).options["qpsol"] == "qrqp"


def test_a_second_setup_of_a_long_plan_loads_the_saved_solver_and_solves_the_same(long_plan_cache, monkeypatch):
    # CasADi's fatrop interface sets up in time quadratic in the steps (0.17 s at T = 200, 2.4 s at
    # T = 800): the plugin made from a cached library is saved beside it, and later setups load it
    import casadi as cs

    import optas.codegen as codegen

    monkeypatch.setenv("OPTAS_CACHE_DIR", long_plan_cache)
    opt = point_mass_plan(160, True, obstacle=True)
    first = optas.CasADiSolver(opt).setup("auto")
    y_first = first.solve()["pm/y"].full()
    assert first.did_solve(), first.status
    saved = sorted(codegen.cache_dir().glob("*_fatrop_*.casadi"))
    assert saved, "no saved fatrop solver in the cache"

    made = []
    real_nlpsol = cs.nlpsol
    monkeypatch.setattr(cs, "nlpsol", lambda *a: made.append(a[1]) or real_nlpsol(*a))
    again = optas.CasADiSolver(opt).setup("auto")
    y_again = again.solve()["pm/y"].full()
    assert "fatrop" not in made  # loaded, not made again
    np.testing.assert_array_equal(y_again, y_first)
    assert again.status.status == first.status.status

    for path in saved:  # a damaged file is made again, not trusted
        path.write_text("not a serialized function")
    third = optas.CasADiSolver(opt).setup("auto")
    np.testing.assert_array_equal(third.solve()["pm/y"].full(), y_first)
    assert "fatrop" in made


@pytest.mark.parametrize("real_time", [0, 1])
def test_a_qp_plugin_of_the_users_under_auto_drops_the_rules_settings_for_its_own(real_time):
    # the rule's DAQP (small NLP) or HPIPM (real-time trajectory) settings are not passed to qrqp
    opt = point_mass_plan(20, True, True) if real_time else chain(5, True)
    solver = optas.CasADiSolver(opt).setup("auto", {"qpsol": "qrqp"}, real_time_iterations=real_time)
    assert solver._options["qpsol"] == "qrqp"
    assert not {"daqp", "hpipm", "N"} & set(solver._options["qpsol_options"])
    if not real_time:  # (one step from a zero seed need not hold the plan's bounds)
        y = solver.solve()["m/y"].full()
        assert solver.did_solve(), solver.status
        ref = optas.CasADiSolver(opt).setup("ipopt", {"ipopt.tol": 1e-10})
        np.testing.assert_allclose(y, ref.solve()["m/y"].full(), atol=1e-5)
