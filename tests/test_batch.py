"""Batch solving: every engine gives each entry the answer of reset_* + solve(), in input order,
survives killed workers, and builds its solver once per worker.

References: the per-entry solve (bit-identical answers), analytic optima, and Pinocchio's forward
kinematics for the poses the IK entries reach.
"""

from __future__ import annotations

import pickle
import time
from pathlib import Path

import numpy as np
import pytest

import optas
import optas.batch
from batch_helpers import CRASH_ALWAYS, CRASH_ONCE, CrashingSolver
from optas.examples import ik_dataset
from robot_paths import PinocchioReference, kuka_lwr

TESTS = Path(__file__).resolve().parent
EE = "end_effector_ball"
SQP = {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect", "max_iter": 100}


# ----------------------------------------------------------------------------- problems


def target_problem():
    """min (y₀ − a)² + (y₁ − 2a)² + (y₀ − a)⁴/10, |y| ≤ 30: the optimum is (a, 2a) for |a| ≤ 15."""
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = b.get_model_state("m", 0)
    a = b.add_parameter("a")
    b.add_cost_term("c", (y[0] - a) ** 2 + (y[1] - 2 * a) ** 2 + 0.1 * (y[0] - a) ** 4)
    b.add_bound_inequality_constraint("box", -30.0, y, 30.0)
    return b.build()


@pytest.fixture(scope="module")
def pose_ik():
    """The issue's pose IK on the KUKA LWR: 100‖p − p*‖² + 10‖R − R*‖²_F, joint limits."""
    return ik_dataset.pose_ik_problem(str(kuka_lwr()), EE)


def ik_batch(robot, n: int, seed: int = 0, noise: float = 0.2):
    """Targets from random reachable joint positions (Pinocchio FK), seeds near them."""
    pin = PinocchioReference(str(kuka_lwr()), robot.actuated_joint_names)
    rng = np.random.default_rng(seed)
    lo = np.asarray(robot.lower_actuated_joint_limits).ravel()
    up = np.asarray(robot.upper_actuated_joint_limits).ravel()
    qs = rng.uniform(lo + 0.3, up - 0.3, (n, robot.ndof))
    Ts = []
    for qi in qs:
        pin.placements(qi)
        Ts.append(pin.transform(EE))
    params = {"p_target": np.array([T[:3, 3] for T in Ts]), "R_target": np.array([T[:3, :3] for T in Ts])}
    seeds = {f"{robot.get_name()}/q": np.clip(qs + rng.normal(0, noise, qs.shape), lo, up)}
    return params, seeds, pin


def one_by_one(solver, params: dict, seeds: dict):
    """The reference: reset_* and solve() for each entry."""
    out, ok = [], []
    n = len(next(iter(params.values())))
    for i in range(n):
        solver.reset_parameters({k: v[i] for k, v in params.items()})
        solver.reset_initial_seed({k: v[i] for k, v in seeds.items()})
        solver.solve()
        out.append(solver._x_opt.copy())
        ok.append(solver.did_solve())
    return np.array(out), np.array(ok)


# ----------------------------------------------------------------------------- the problem travels


def test_the_built_problem_and_a_solver_spec_pickle(pose_ik):
    robot, opt = pose_ik
    again = pickle.loads(pickle.dumps(opt))
    assert type(again) is type(opt) and again.nx == opt.nx and again.layout.outputs[0][0] == opt.layout.outputs[0][0]
    solver = optas.CasADiSolver(opt).setup("sqpmethod", SQP)
    params, seeds, _ = ik_batch(robot, 3)
    spec = pickle.loads(solver.spec().to_bytes())
    rebuilt = spec.build()
    np.testing.assert_array_equal(one_by_one(rebuilt, params, seeds)[0], one_by_one(solver, params, seeds)[0])


def test_solvers_see_only_the_problem():
    import inspect

    import optas.solvers.base as base

    assert "RobotModel" not in inspect.getsource(base) and "models" not in base.__dict__


# ----------------------------------------------------------------------------- answers


@pytest.mark.parametrize("engine", ["serial", "threads", "processes"])
def test_each_entry_is_the_answer_of_reset_and_solve(pose_ik, engine):
    robot, opt = pose_ik
    solver = optas.CasADiSolver(opt).setup("sqpmethod", SQP, fast=True)
    params, seeds, pin = ik_batch(robot, 24)
    x_ref, ok_ref = one_by_one(solver, params, seeds)
    result = solver.solve_batch(params, seeds, engine=engine, chunk_size=5)
    assert len(result) == 24 and result.stats["engine"] == engine
    np.testing.assert_array_equal(result.x, x_ref)  # bit-identical, in input order
    np.testing.assert_array_equal(result.success, ok_ref)
    assert ok_ref.mean() > 0.9
    Q = result.stack(f"{robot.get_name()}/q")
    assert Q.shape == (24, 7) and result[3][f"{robot.get_name()}/q"].shape == (7, 1)
    reached = []  # the poses reached, by Pinocchio (a solved entry may be a local minimum at a joint limit)
    for i in range(24):
        pin.placements(Q[i])
        T = pin.transform(EE)
        reached.append(np.linalg.norm(T[:3, 3] - params["p_target"][i]) < 1e-5
                       and np.linalg.norm(T[:3, :3] - params["R_target"][i]) < 1e-4)
    assert np.mean(reached) >= 0.75 and not np.any(np.array(reached) & ~result.success)


def test_both_spellings_of_a_batch_give_the_same_answers():
    solver = optas.CasADiSolver(target_problem()).setup("sqpmethod", SQP)
    a = np.linspace(-2, 2, 9)
    as_dicts = solver.solve_batch([{"a": v} for v in a], [{"m/y": [0.0, 0.0]}] * 9, engine="serial")
    as_arrays = solver.solve_batch({"a": a}, {"m/y": np.zeros((9, 2))}, engine="serial")
    np.testing.assert_array_equal(as_dicts.x, as_arrays.x)
    np.testing.assert_allclose(as_arrays.stack("m/y"), np.c_[a, 2 * a], atol=1e-6)  # analytic optima


def test_seeds_default_to_the_current_seed_and_the_solver_keeps_its_own():
    solver = optas.CasADiSolver(target_problem()).setup("sqpmethod", SQP)
    solver.reset_parameters({"a": 0.5})
    solver.reset_initial_seed({"m/y": [3.0, 3.0]})
    result = solver.solve_batch({"a": [1.0, 2.0]}, engine="serial")
    np.testing.assert_allclose(result.stack("m/y"), [[1.0, 2.0], [2.0, 4.0]], atol=1e-6)
    np.testing.assert_array_equal(solver._p, [0.5])
    np.testing.assert_array_equal(solver._x0, [3.0, 3.0])


def test_bad_batch_input_names_the_entry_and_the_label():
    solver = optas.CasADiSolver(target_problem()).setup("sqpmethod", SQP)
    with pytest.raises(optas.exceptions.ShapeError, match="entry 1: 'a': expected shape 1×1"):
        solver.solve_batch([{"a": 1.0}, {"a": [1.0, 2.0]}], engine="serial")
    with pytest.raises(optas.exceptions.UnknownNameError, match="entry 0: unknown parameter 'b'"):
        solver.solve_batch([{"b": 1.0}], engine="serial")
    nan = solver.solve_batch({"a": [1.0, 2.0, np.nan]}, engine="serial")  # a failed entry, as solve() fails it
    assert nan.success.tolist() == [True, True, False] and "'a': entry [0,0] is nan" in nan.status[2]
    with pytest.raises(ValueError, match="unknown engine 'gpu'"):
        solver.solve_batch({"a": [1.0]}, engine="gpu")


def test_a_mapped_call_reads_every_entry_of_a_structurally_sparse_output():
    import casadi as cs

    from optas.batch.native import NativeBatch

    x = cs.MX.sym("x", 2)
    f = cs.Function("f", [x], [cs.vertcat(x[0], cs.MX(1, 1), x[1])])  # a structural zero in the middle
    assert f.nnz_out(0) == 2
    mapped = NativeBatch._mapped(native_stand_in(), f, 3)
    mapped.inputs[0][:] = [1, 2, 3, 4, 5, 6]
    assert mapped.run() == 0
    np.testing.assert_array_equal(mapped.outputs[0].reshape(3, 3), [[1, 0, 2], [3, 0, 4], [5, 0, 6]])


def native_stand_in():
    """A stand-in with what NativeBatch._mapped reads: its map cache and how it maps."""
    import types

    return types.SimpleNamespace(_maps={}, parallelization="serial", workers=1)


def test_threads_refuse_what_was_not_tested_thread_safe_and_auto_picks_processes():
    from optas.batch.native import thread_safety

    ipopt = optas.CasADiSolver(target_problem()).setup("ipopt")
    with pytest.raises(ValueError, match="MUMPS calls are serialised"):
        ipopt.solve_batch({"a": [1.0]}, engine="threads")
    assert "not among" in thread_safety(optas.CasADiSolver(target_problem()).setup("sqpmethod", {"qpsol": "qpoases"}))
    assert thread_safety(optas.CasADiSolver(target_problem()).setup("sqpmethod", SQP)) is None
    result = ipopt.solve_batch({"a": [1.0, -1.0]}, engine="auto")
    assert result.stats["engine"] == "processes" and result.success.all()


@pytest.mark.parametrize("plugin,options", [("qrqp", {}), ("daqp", {}), ("highs", {}),
                                            ("sqpmethod", SQP), ("sqpmethod", {**SQP, "qpsol": "daqp"})])
def test_the_plugins_listed_thread_safe_give_bit_identical_answers_in_threads(plugin, options):
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 3))
    y = b.get_model_state("m", 0)
    c, w = b.add_parameter("c", 3), b.add_parameter("w")
    b.add_cost_term("c", optas.sumsqr(y - c) + w * optas.sumsqr(y))
    b.add_leq_inequality_constraint("plane", y[0] + y[1] + y[2], 1.0)
    b.add_bound_inequality_constraint("box", -1.0, y, 1.0)
    solver = optas.CasADiSolver(b.build()).setup(plugin, options)
    rng = np.random.default_rng(3)
    params = {"c": rng.uniform(-2, 2, (400, 3)), "w": rng.uniform(0, 1, 400)}
    serial = solver.solve_batch(params, engine="serial")
    for _ in range(3):
        threads = solver.solve_batch(params, engine=optas.batch.Threads(2), chunk_size=100)
        np.testing.assert_array_equal(threads.x, serial.x)
        np.testing.assert_array_equal(threads.success, serial.success)
    assert serial.success.mean() >= 0.99  # qrqp fails 2 of these 400 (degenerate active sets), and says so


# ----------------------------------------------------------------------------- multi-start


def test_multistart_solves_entries_a_bad_seed_fails_and_is_deterministic(pose_ik):
    robot, opt = pose_ik
    solver = optas.CasADiSolver(opt).setup("sqpmethod", {**SQP, "max_iter": 15})
    params, seeds, pin = ik_batch(robot, 30, seed=5, noise=1.5)
    once = solver.solve_batch(params, seeds, engine="serial")
    multi = solver.solve_batch(params, seeds, engine="serial", multistart=3, seed=11)
    again = solver.solve_batch(params, seeds, engine="processes", multistart=3, seed=11, chunk_size=4)
    assert (~once.success).sum() >= 3 and multi.success.sum() > once.success.sum()
    assert multi.stats["restarts"] > 0
    np.testing.assert_array_equal(again.x, multi.x)  # the same seeds, whatever the engine and chunks
    for i in np.flatnonzero(multi.success & ~once.success):
        assert "(restart " in multi.status[i]


def test_threads_solve_the_rejected_entries_on_twins_with_the_same_answers(pose_ik):
    robot, opt = pose_ik
    solver = optas.CasADiSolver(opt).setup("sqpmethod", {**SQP, "max_iter": 15}, fast=True)
    params, seeds, _ = ik_batch(robot, 40, seed=5, noise=1.5)  # far seeds: many entries fail in 15 steps
    x_ref, ok_ref = one_by_one(solver, params, seeds)
    serial = solver.solve_batch(params, seeds, engine="serial", chunk_size=20)
    with optas.batch.Threads(2) as th:
        first = solver.solve_batch(params, seeds, engine=th, chunk_size=20)
        again = solver.solve_batch(params, seeds, engine=th, chunk_size=20)
    assert (~ok_ref).sum() >= 6  # entries solved alone, on the solver and on its twin
    for r in (first, again):
        np.testing.assert_array_equal(r.x, x_ref)
        np.testing.assert_array_equal(r.success, ok_ref)
        failed = np.flatnonzero(~ok_ref)
        assert [r.status[i] for i in failed] == [serial.status[i] for i in failed]  # the plugin's own words
    assert first.stats["builds_per_worker"] == {"local": 1}  # one twin, built once ...
    assert again.stats["builds_per_worker"] == {"local": 0}  # ... and kept on the solver
    fresh = optas.CasADiSolver(solver.opt).setup("sqpmethod", {**SQP, "max_iter": 15}, fast=True)
    with optas.batch.Threads(3) as th:
        three = fresh.solve_batch(params, seeds, engine=th, chunk_size=20)
    np.testing.assert_array_equal(three.x, x_ref)
    assert three.stats["builds_per_worker"] == {"local": 2}  # every twin counted
    assert any("maximum iterations" in s for s in first.status)


class Overlaps:
    """An ``accept`` that keeps its answer in one shared buffer (as a buffered CasADi call does) and
    counts calls that overlapped another: such a test is only right if called one at a time."""

    def __init__(self, robot):
        self.fk = robot.get_global_link_position_function(EE)
        self.buffer = None
        self.inside = self.overlapped = 0

    def __call__(self, x, p):
        self.inside += 1
        self.overlapped += self.inside > 1
        self.buffer = np.array([np.asarray(self.fk(q)).ravel() for q in x])
        time.sleep(0.005)  # another thread's call, if let in now, overwrites the buffer
        reached = np.linalg.norm(self.buffer - p[:, :3], axis=1) < 1e-4
        self.inside -= 1
        return reached


def test_threads_call_accept_one_chunk_at_a_time(pose_ik):
    robot, opt = pose_ik
    solver = optas.CasADiSolver(opt).setup("sqpmethod", SQP, fast=True)
    params, seeds, _ = ik_batch(robot, 40, seed=3)
    serial = solver.solve_batch(params, seeds, engine="serial", chunk_size=5, accept=Overlaps(robot))
    accept = Overlaps(robot)
    with optas.batch.Threads(2) as th:
        threaded = solver.solve_batch(params, seeds, engine=th, chunk_size=5, accept=accept)
    assert accept.overlapped == 0
    assert serial.success.sum() >= 30  # the test accepts real answers
    np.testing.assert_array_equal(threaded.success, serial.success)
    np.testing.assert_array_equal(threaded.x, serial.x)


# ----------------------------------------------------------------------------- faults, Ray and Dask


@pytest.fixture
def crash_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTAS_TEST_CRASH_DIR", str(tmp_path))
    return tmp_path


def crash_batch():
    a = np.linspace(-3, 3, 12)
    a[4] = CRASH_ONCE
    return a


def check_crash_once(result, a, crash_dir):
    assert (crash_dir / f"crashed-{CRASH_ONCE}").exists()  # a worker really died
    assert result.success.all() and result.stats["retries"] >= 1
    np.testing.assert_allclose(result.stack("m/y"), np.c_[a, 2 * a], atol=1e-6)


def check_crash_always(result, a):
    assert result.status[7] == optas.batch.WORKER_CRASHED and not result.success[7]
    others = np.arange(12) != 7
    assert result.success[others].all(), [(i, result.status[i]) for i in np.flatnonzero(~result.success)]
    np.testing.assert_allclose(result.stack("m/y")[others], np.c_[a, 2 * a][others], atol=1e-6)


def test_processes_survive_a_killed_worker_and_isolate_an_entry_that_always_kills(crash_dir):
    solver = CrashingSolver(target_problem()).setup("sqpmethod", SQP)
    a = crash_batch()
    with optas.batch.Processes(2) as engine:
        check_crash_once(solver.solve_batch({"a": a}, engine=engine, chunk_size=3), a, crash_dir)
        a2 = a.copy()
        a2[7] = CRASH_ALWAYS
        check_crash_always(solver.solve_batch({"a": a2}, engine=engine, chunk_size=3), a2)
        # entries of their own, in flight beside the crashing one when it kills the pool: never blamed
        check_crash_always(solver.solve_batch({"a": a2}, engine=engine, chunk_size=1), a2)


@pytest.fixture(scope="module")
def ray_engine(tmp_path_factory):
    import ray

    crash = tmp_path_factory.mktemp("ray_crash")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(TESTS), "OPTAS_TEST_CRASH_DIR": str(crash)}})
    engine = optas.batch.Ray(workers=2)
    yield engine, crash
    engine.close()
    ray.shutdown()


def test_ray_builds_once_per_worker_and_survives_killed_workers(ray_engine, pose_ik):
    engine, crash = ray_engine
    robot, opt = pose_ik
    solver = optas.CasADiSolver(opt).setup("sqpmethod", SQP, fast=True)
    params, seeds, _ = ik_batch(robot, 16)
    first = solver.solve_batch(params, seeds, engine=engine, chunk_size=2)
    second = solver.solve_batch(params, seeds, engine=engine, chunk_size=2)
    np.testing.assert_array_equal(first.x, one_by_one(solver, params, seeds)[0])
    np.testing.assert_array_equal(second.x, first.x)
    assert sorted(first.stats["builds_per_worker"].values()) == [1, 1]  # one build per worker, none per task
    assert sum(second.stats["builds_per_worker"].values()) == 0  # warm across calls
    crashing = CrashingSolver(target_problem()).setup("sqpmethod", SQP)
    a = crash_batch()
    check_crash_once(crashing.solve_batch({"a": a}, engine=engine, chunk_size=3), a, crash)
    a[7] = CRASH_ALWAYS
    check_crash_always(crashing.solve_batch({"a": a}, engine=engine, chunk_size=3), a)
    check_spec_asked_for(engine, range(engine.workers), offset=1.0)


def test_dask_builds_once_per_worker_and_survives_a_killed_worker(crash_dir, pose_ik):
    from distributed import Client, LocalCluster

    robot, opt = pose_ik
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        engine = optas.batch.Dask(client)
        solver = optas.CasADiSolver(opt).setup("sqpmethod", SQP, fast=True)
        params, seeds, _ = ik_batch(robot, 12)
        first = solver.solve_batch(params, seeds, engine=engine, chunk_size=2)
        np.testing.assert_array_equal(first.x, one_by_one(solver, params, seeds)[0])
        assert sum(first.stats["builds_per_worker"].values()) == len(first.stats["builds_per_worker"]) <= 2
        crashing = CrashingSolver(target_problem()).setup("sqpmethod", SQP)
        a = crash_batch()
        check_crash_once(crashing.solve_batch({"a": a}, engine=engine, chunk_size=3), a, crash_dir)
        a[7] = CRASH_ALWAYS
        check_crash_always(crashing.solve_batch({"a": a}, engine=engine, chunk_size=3), a)
        # the nanny restarts the killed workers: the engine places actors on them again
        deadline = time.monotonic() + 30
        while len([a for a in client.nthreads() if a not in engine._dead]) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        again = solver.solve_batch(params, seeds, engine=engine, chunk_size=2)
        np.testing.assert_array_equal(again.x, first.x)
        assert len(engine._actors) == 2
        check_spec_asked_for(engine, engine._actors, offset=2.0)


def test_dask_workers_of_two_threads_solve_in_both_with_a_solver_each(pose_ik):
    from distributed import Client, LocalCluster

    robot, opt = pose_ik
    solver = optas.CasADiSolver(opt).setup("sqpmethod", SQP, fast=True)
    params, seeds, _ = ik_batch(robot, 12, seed=3)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client, optas.batch.Dask(client) as engine:
        result = solver.solve_batch(params, seeds, engine=engine, chunk_size=1)
        (worker,) = result.stats["builds_per_worker"]
        # each of the worker's threads ran chunks on a solver of its own
        assert result.stats["workers"] == 2 and result.stats["builds_per_worker"][worker] == 2
    np.testing.assert_array_equal(result.x, one_by_one(solver, params, seeds)[0])


def check_spec_asked_for(engine, places, offset: float = 0.0):
    """The engines send a spec until each worker has built it; a worker wrongly believed to have it
    (a new one in a dead one's place) gets the task again with the spec."""
    from optas.batch.spec import digest_of

    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = b.get_model_state("m", 0)
    a = b.add_parameter("a")
    b.add_cost_term("c", optas.sumsqr(y - optas.vertcat(a, 2 * a + offset)))  # a spec no worker has seen
    solver = optas.CasADiSolver(b.build()).setup("sqpmethod", SQP)
    engine._holders[digest_of(solver.spec().to_bytes())] = set(places)  # believed built everywhere
    values = np.linspace(-2, 2, 8)
    result = solver.solve_batch({"a": values}, engine=engine, chunk_size=2)
    assert result.success.all() and result.stats["retries"] == 0
    np.testing.assert_allclose(result.stack("m/y"), np.c_[values, 2 * values + offset], atol=1e-6)


def test_a_worker_without_the_spec_asks_for_it():
    from optas.batch.spec import SpecMissing, worker_solver

    with pytest.raises(SpecMissing):
        worker_solver(None, "no-such-digest")
    with optas.batch.Processes(2) as engine:
        check_spec_asked_for(engine, ["worker a", "worker b"])


# ----------------------------------------------------------------------------- progress and stats


def test_progress_bar_and_stats(capsys):
    solver = optas.CasADiSolver(target_problem()).setup("sqpmethod", SQP)
    start = time.perf_counter()
    result = solver.solve_batch({"a": np.linspace(0, 1, 50)}, engine="serial", progress=True, chunk_size=10)
    assert "solve_batch (serial)" in capsys.readouterr().err
    s = result.stats
    assert s["chunks"] == 5 and s["chunk_size"] == 10 and s["workers"] == 1 and s["retries"] == 0
    assert 0 < s["wall_time"] <= time.perf_counter() - start and s["solved"] == 50
    assert repr(result).startswith("BatchResult(50 entries, 50 solved")
