"""The generated whole solve of a small NLP (optas.solvers.whole_loop).

References: the interpreted plugin's own verdicts, Pinocchio's forward kinematics for the poses the
answers reach, and the serial map for the thread map (bit-identical).
"""

from __future__ import annotations

import numpy as np
import pytest

import optas
import optas.batch
from optas.batch.chunk import UNCONFIRMED
from optas.examples import ik_dataset
from optas.solvers import whole_loop
from optas.solvers._numeric import BufferedFunction
from robot_paths import PinocchioReference, kuka_lwr

EE = "end_effector_ball"
SQP = {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect", "max_iter": 50}


@pytest.fixture(scope="module")
def pose_ik():
    return ik_dataset.pose_ik_problem(str(kuka_lwr()), EE)


@pytest.fixture(scope="module")
def compiled(pose_ik):
    """The pose IK on the fast path, compiled: its whole loop is generated."""
    return optas.CasADiSolver(pose_ik[1]).setup("sqpmethod", SQP, fast=True, compile=True)


def targets(robot, n: int, seed: int):
    """Reachable targets (Pinocchio FK of random joint positions) and nearest-pose seeds."""
    pin = PinocchioReference(str(kuka_lwr()), robot.actuated_joint_names)
    lo, up = ik_dataset.joint_limits(robot)
    qs = np.random.default_rng(seed).uniform(lo, up, (n, robot.ndof))
    Ts = []
    for q in qs:
        pin.placements(q)
        Ts.append(pin.transform(EE))
    params = {"p_target": np.array([T[:3, 3] for T in Ts]), "R_target": np.array([T[:3, :3] for T in Ts])}
    return params, ik_dataset.nearest_seeds(robot, EE, params, samples=4000, seed=seed), pin


def solve(solver, robot, params, seeds, i):
    solver.reset_parameters({k: v[i] for k, v in params.items()})
    solver.reset_initial_seed({f"{robot.get_name()}/q": seeds[i]})
    return np.asarray(solver.solve()[f"{robot.get_name()}/q"]).ravel()


def test_the_loop_is_generated_for_sqpmethod_over_qrqp(compiled):
    assert compiled._fast.compiled == "solver loop and problem functions" and "solver loop" in repr(compiled)
    assert compiled._fast.loop.thread_safe  # the patch applied to this CasADi's source


def test_a_loop_that_stopped_early_is_not_solved_and_says_why(pose_ik, compiled):
    robot, opt = pose_ik
    params, seeds, _ = targets(robot, 6, seed=4)
    short = {**SQP, "max_iter": 2}
    fast = optas.CasADiSolver(opt).setup("sqpmethod", short, fast=True, compile=True)
    plain = optas.CasADiSolver(opt).setup("sqpmethod", short)
    start = np.full(robot.ndof, 0.3)  # far from every target: two iterations cannot converge
    for i in range(6):
        for s in (fast, plain):
            s.reset_parameters({k: v[i] for k, v in params.items()})
            s.reset_initial_seed({f"{robot.get_name()}/q": start})
            s.solve()
        assert not plain.did_solve() and "maximum iterations" in plain.status.status
        # the generated loop returns 0 all the same: only its KKT check tells the two apart
        loop = BufferedFunction(fast._fast.loop.function)
        z = loop.inputs[0]
        z[:] = 0.0
        z[: opt.nx], z[opt.nx: opt.nx + opt.np] = start, fast._p
        assert loop.run() == 0
        violation, stationarity, size, complementarity = loop.outputs[0][-4:]
        assert not fast._fast.kkt.confirmed(violation, stationarity, size, complementarity)
        assert not fast.did_solve() and "maximum iterations" in fast.status.status  # the plugin's words


def test_its_answers_reach_the_pose_as_the_plugins_do(pose_ik, compiled):
    robot, opt = pose_ik
    params, seeds, pin = targets(robot, 40, seed=7)
    plain = optas.CasADiSolver(opt).setup("sqpmethod", SQP)
    solved = 0
    for i in range(40):
        q = solve(compiled, robot, params, seeds, i)
        q_plain = solve(plain, robot, params, seeds, i)
        if compiled.did_solve():
            solved += 1
            pin.placements(q)
            T = pin.transform(EE)
            assert np.linalg.norm(T[:3, 3] - params["p_target"][i]) < 1e-5 or not plain.did_solve()
            assert compiled.status.status == "solved (compiled solver loop, KKT checked)"
            if plain.did_solve():  # the same iterates, up to the compiler's rounding
                np.testing.assert_allclose(q, q_plain, atol=1e-6)
    assert solved >= 36


@pytest.mark.parametrize("loop", ["compiled", "daqp_loop"])  # sqpmethod over qrqp, over DAQP
def test_threads_map_the_loop_bit_identically_to_serial(pose_ik, loop, request):
    robot, _ = pose_ik
    solver = request.getfixturevalue(loop)
    params, seeds, _ = targets(robot, 300, seed=9)
    given = {f"{robot.get_name()}/q": seeds}
    serial = solver.solve_batch(params, given, engine="serial")
    assert serial.solved_fraction >= 0.9
    for _ in range(4):  # unpatched, 7 of 8 such runs crashed the process
        threads = solver.solve_batch(params, given, engine=optas.batch.Threads(2), chunk_size=75)
        np.testing.assert_array_equal(threads.x, serial.x)
        np.testing.assert_array_equal(threads.success, serial.success)
    assert solver.solve_batch(params, given, engine="auto").stats["engine"] == "threads"


def test_multistart_solves_the_last_failures_alone_for_the_plugins_words(pose_ik, compiled):
    robot, opt = pose_ik
    params, seeds, _ = targets(robot, 40, seed=11)
    short = optas.CasADiSolver(opt).setup("sqpmethod", {**SQP, "max_iter": 4}, fast=True, compile=True)
    start = {f"{robot.get_name()}/q": np.tile(np.full(robot.ndof, 0.3), (40, 1))}
    result = short.solve_batch(params, start, engine="serial", multistart=1, seed=3)
    failed = np.flatnonzero(~result.success)
    assert failed.size >= 5 and UNCONFIRMED not in result.status
    for i in failed:  # a final failure is the entry's own solve(), answer and words
        x = solve(short, robot, params, start[f"{robot.get_name()}/q"], i)
        np.testing.assert_array_equal(result.stack(f"{robot.get_name()}/q")[i], x)
        assert result.status[i] == short.status.status and "maximum iterations" in result.status[i]


def test_an_unknown_generated_source_runs_under_a_lock_and_threads_refuse_it(pose_ik, monkeypatch):
    robot, opt = pose_ik

    def unknown(source: str) -> str:
        raise ValueError("not the source this patch knows")

    monkeypatch.setattr(whole_loop, "reentrant", unknown)
    monkeypatch.setattr(whole_loop, "PATCH_ID", "a patch that fails")  # not the cached patched library
    solver = optas.CasADiSolver(opt).setup("sqpmethod", SQP, fast=True, compile=True)
    assert solver._fast.loop is not None and not solver._fast.loop.thread_safe
    params, seeds, _ = targets(robot, 8, seed=13)
    with pytest.raises(ValueError, match="could not be made reentrant"):
        solver.solve_batch(params, {f"{robot.get_name()}/q": seeds}, engine="threads")
    result = solver.solve_batch(params, {f"{robot.get_name()}/q": seeds}, engine="serial")
    assert result.solved_fraction >= 0.75


def test_reentrant_refuses_a_source_it_does_not_know():
    with pytest.raises(ValueError, match="0 sqpmethod data lines"):
        whole_loop.reentrant("int f(void) { return 0; }")
    source = ("static struct casadi_sqpmethod_data casadi_f0_mem[1];\n"
              "  struct casadi_sqpmethod_data* d=&casadi_f0_mem[mem];\n")
    assert "d=&d_call;" in whole_loop.reentrant(source)
    with pytest.raises(ValueError, match="other static data"):
        whole_loop.reentrant(source + "static struct casadi_qrqp_data casadi_f1_mem[1];\n")


DAQP_DATA = ("int casadi_daqp_init_mem(struct casadi_daqp_data* d) {\n  return 0;\n}\n"
             "void casadi_daqp_free_mem(struct casadi_daqp_data* d) {\n}\n"
             "static struct casadi_daqp_data casadi_f6_mem[1];\n"
             "  struct casadi_daqp_data* d=&casadi_f6_mem[mem];\n")
CALLS = ("    mid = casadi_f6_checkout();\n    flag = casadi_f6(d->arg, d->res, d->iw, d->w, mid);\n"
         "    casadi_f6_release(mid);\n  mid = casadi_f0_checkout();\n  casadi_f0_release(mid);\n")


def test_reentrant_moves_daqps_data_too_and_takes_no_memory_from_the_shared_pools():
    source = ("static struct casadi_sqpmethod_data casadi_f0_mem[1];\n"
              "  struct casadi_sqpmethod_data* d=&casadi_f0_mem[mem];\n") + DAQP_DATA + CALLS
    patched = whole_loop.reentrant(source)
    assert "struct casadi_daqp_data* d=&d_call;" in patched and "struct casadi_sqpmethod_data* d=&d_call;" in patched
    # the pools' counters are shared by every thread (their checkout races); data on the stack needs no memory
    assert "_checkout()" not in patched and "_release(mid)" not in patched
    assert "flag = casadi_f6(d->arg, d->res, d->iw, d->w, 0);" in patched
    # DAQP's data moves only where its generated init and free do nothing (all of it is set at each call)
    busy = source.replace("{\n  return 0;\n}", "{\n  d->work = malloc(8);\n  return 0;\n}")
    with pytest.raises(ValueError, match="casadi_daqp_data"):
        whole_loop.reentrant(busy)


def test_reentrant_gives_each_call_its_own_hpipm_blocks():
    # CasADi's generated HPIPM call keeps its block tables in function statics, filled at every call:
    # two threads would write them at once
    source = ("static struct casadi_sqpmethod_data casadi_f0_mem[1];\n"
              "  struct casadi_sqpmethod_data* d=&casadi_f0_mem[mem];\n"
              "static int casadi_f4(const casadi_real** arg) {\n"
              "  static const int ng[]={0, 0, 0};\n"
              "  static struct casadi_hpipm_block block_A[2], block_B[2];\n"
              "  p.A = block_A;\n  casadi_hpipm_unpack_blocks(2, p.A, casadi_s15);\n}\n")
    patched = whole_loop.reentrant(source)
    assert "  struct casadi_hpipm_block block_A[2], block_B[2];" in patched
    assert "static struct casadi_hpipm" not in patched
    assert "static const int ng[]" in patched  # constants stay
    with pytest.raises(ValueError, match="other static data"):  # any other function-local static data
        whole_loop.reentrant(source + "  static struct casadi_foo_data foo[1];\n")


def test_hpipms_generated_options_start_from_hpipms_defaults_for_their_mode():
    # CasADi's generated call leaves five fields of HPIPM's options as the stack held them
    source = ("  struct casadi_hpipm_prob p;\n  p.N = 2;\n  p.hpipm_options.mu0 = 1.;\n"
              "  p.hpipm_options.iter_max = 15;\n  p.hpipm_options.mode = 0;\n")
    patched = whole_loop.complete_hpipm_options(source)
    assert patched.index("d_ocp_qp_ipm_arg_set_default((enum hpipm_mode) 0, &p.hpipm_options);") \
        < patched.index("p.hpipm_options.mu0 = 1.;") < patched.index("p.hpipm_options.mode = 0;")
    assert whole_loop.complete_hpipm_options("int f(void) { return 0; }") == "int f(void) { return 0; }"
    with pytest.raises(ValueError, match="HPIPM"):  # options set some other way: no loop from this source
        whole_loop.complete_hpipm_options(source.replace("p.hpipm_options.mode = 0;", ""))


@pytest.fixture(scope="module")
def daqp_loop(pose_ik):
    """The pose IK under setup("auto"): SQP over DAQP, its whole loop generated."""
    return optas.CasADiSolver(pose_ik[1]).setup("auto")


def test_auto_generates_the_loop_over_daqp_with_the_interpreted_plugins_answers(pose_ik, daqp_loop):
    robot, opt = pose_ik
    assert daqp_loop._options["qpsol"] == "daqp"
    assert daqp_loop._fast.compiled == "solver loop and problem functions" and daqp_loop._fast.loop.thread_safe
    interpreted = optas.CasADiSolver(opt).setup("sqpmethod", daqp_loop._options)
    params, seeds, pin = targets(robot, 30, seed=21)
    reached = 0
    for i in range(30):
        x = solve(daqp_loop, robot, params, seeds, i)
        ok = daqp_loop.did_solve()
        x_ref = solve(interpreted, robot, params, seeds, i)
        assert ok == interpreted.did_solve()
        if ok:  # the same iterates: the answers agree to rounding (compiled against interpreted functions)
            np.testing.assert_allclose(x, x_ref, atol=1e-9)
            pin.placements(x)
            reached += np.linalg.norm(pin.transform(EE)[:3, 3] - params["p_target"][i]) < 1e-4
    assert reached >= 27


def test_a_small_problem_gets_a_larger_instruction_budget():
    # the fig-8 step with the manipulability term (7 variables, about 35,000 instructions: its Hessian)
    assert whole_loop.instruction_budget(7) == whole_loop.MAX_INSTRUCTIONS_SMALL > whole_loop.MAX_INSTRUCTIONS
    assert whole_loop.instruction_budget(51) == whole_loop.MAX_INSTRUCTIONS


def test_a_large_problem_keeps_the_interpreted_loop(pose_ik, monkeypatch):
    monkeypatch.setattr(whole_loop, "MAX_INSTRUCTIONS_SMALL", 10)  # the pose IK has 7 variables
    solver = optas.CasADiSolver(pose_ik[1]).setup("sqpmethod", SQP, fast=True, compile=True)
    assert solver._fast.loop is None and solver._fast.compiled == "problem functions"


def test_processes_give_the_serial_engines_answers_with_multistart(pose_ik, compiled):
    # workers map the loop as the serial engine does (they solved entry by entry before, and their
    # restarts then differed from the serial engine's)
    import functools

    robot, _ = pose_ik
    params, _, _ = targets(robot, 60, seed=17)
    lo, up = ik_dataset.joint_limits(robot)
    middle = {f"{robot.get_name()}/q": np.tile(0.5 * (lo + up), (60, 1))}
    accept = functools.partial(ik_dataset.pose_reached, urdf=str(kuka_lwr()), ee=EE)
    serial = compiled.solve_batch(params, middle, engine="serial", multistart=2, accept=accept)
    with optas.batch.Processes(2) as workers:
        spread = compiled.solve_batch(params, middle, engine=workers, multistart=2, accept=accept, chunk_size=15)
    assert serial.stats["restarts"] > 0
    np.testing.assert_array_equal(spread.x, serial.x)
    assert spread.status == serial.status
