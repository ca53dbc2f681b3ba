"""The published package's behaviour (pyoptas 1.0.7) that scripts may rely on.

Every expected value here was observed by running the same call on the
published package (``pip install pyoptas==1.0.7`` in its own venv, on the
KUKA LWR 4 optas ships), unless a comment names another reference. Where
the published package is wrong, API.md states the fix and the other test
files check it; this file only holds what must stay as published. It runs
on the published package too (``/path/to/pub/bin/python -m pytest
tests/test_published_contract.py``), which is how its values were checked.
"""

from __future__ import annotations

import pathlib

import casadi as cs
import numpy as np
import pytest

import optas
from optas.sx_container import SXContainer

EE = "end_effector_ball"
Q0 = np.array([0.1, -0.4, 0.3, 1.2, -0.5, 0.6, 0.2])  # rad


def kuka_path() -> str:
    """The shipped KUKA LWR 4 (under the published package, which has no ``optas.robots``: this checkout's file)."""
    try:
        from optas.robots import path
    except ImportError:
        return str(pathlib.Path(__file__).resolve().parents[1] / "src" / "optas" / "robots" / "kuka_lwr.urdf")
    return path("kuka_lwr")


@pytest.fixture(scope="module")
def kuka():
    return optas.RobotModel(urdf_filename=kuka_path(), time_derivs=[0, 1], name="kuka")


# ------------------------------------------------------------------- SXContainer


def test_zero_is_a_dict_of_zero_dms_by_label():
    c = SXContainer()
    c["a"] = cs.SX.sym("a", 2, 3)
    c["b"] = cs.SX.sym("b")
    z = c.zero()
    # published: {'a': DM 2×3 zeros, 'b': DM(0)}, in insertion order
    assert isinstance(z, dict) and list(z) == ["a", "b"]
    assert all(isinstance(v, cs.DM) for v in z.values())
    assert z["a"].shape == (2, 3) and z["b"].shape == (1, 1)
    assert float(cs.sumsqr(z["a"])) == 0.0 and float(z["b"]) == 0.0
    assert SXContainer().zero() == {}


@pytest.mark.parametrize("value", [cs.DM([1.0, 2.0]), 3, [1.0], np.ones(2), cs.MX.sym("m"), True],
                         ids=["DM", "int", "list", "ndarray", "MX", "bool"])
def test_setitem_takes_only_sx_or_float(value):
    c = SXContainer()
    with pytest.raises(AssertionError):  # published: AssertionError "value must be of type casadi.casadi.SX/float"
        c["x"] = value
    assert "x" not in c


def test_setitem_checks_the_type_before_the_label():
    c = SXContainer()
    c["a"] = cs.SX.sym("a")
    with pytest.raises(AssertionError):  # published: a duplicate label with a DM is the type error
        c["a"] = cs.DM(1.0)
    with pytest.raises(KeyError):  # published: a duplicate label with a float is the KeyError
        c["a"] = 1.0
    c["f"] = 3.0
    c["g"] = np.float64(2.0)  # a float subclass
    assert isinstance(c["f"], cs.SX) and float(cs.DM(c["f"])) == 3.0 and float(cs.DM(c["g"])) == 2.0


def test_constructor_and_add_check_types_too():
    with pytest.raises(AssertionError):  # published: SXContainer({"x": DM(1)}) fails the same check
        SXContainer({"x": cs.DM(1.0)})
    assert list(SXContainer({"x": 1.0})) == ["x"]
    with pytest.raises(AssertionError):  # published: "cannot add SXContainer with a variable of type dict"
        SXContainer() + {"x": cs.SX.sym("x")}


# ------------------------------------------------------------------- spatialmath


def test_star_import_gives_casadi_sin_cos_vec():
    namespace: dict = {}
    exec("from optas.spatialmath import *", namespace)
    for name in ("sin", "cos", "vec", "cs"):
        assert namespace[name] is getattr(cs, name) if name != "cs" else namespace[name] is cs


def test_quaternion_split_is_a_list_and_only_quaternions_multiply():
    q = optas.Quaternion(0.1, 0.2, 0.3, 0.9)
    parts = q.split()
    assert isinstance(parts, list) and [float(p) for p in parts] == [0.1, 0.2, 0.3, 0.9]
    with pytest.raises(AssertionError):  # published: AssertionError "unsupported type"
        q * 2.0


# ------------------------------------------------------------------------- models


def test_task_model_limits_are_the_pair_as_given():
    tm = optas.TaskModel("pm", 2, time_derivs=[0, 1], dlim={0: [-1, 1], 1: [-2, 2]})
    assert tm.get_limits(0) == [-1, 1] and tm.get_limits(1) == [-2, 2]  # published returns dlim[d] itself
    assert tm.dlim == {0: [-1, 1], 1: [-2, 2]}
    lo, up = optas.TaskModel("a", 3, dlim={0: [-1.0, 2.0]}).get_limits(0)
    assert (lo, up) == (-1.0, 2.0)


def test_in_limit_returns_a_dm(kuka):
    tm = optas.TaskModel("pm", 2, dlim={0: [-1, 1]})
    inside = tm.in_limit(np.array([[0.5, 0.5], [0.5, 0.5]]), 0)
    outside = tm.in_limit(np.array([[0.5, 1.5], [0.5, 0.5]]), 0)
    assert isinstance(inside, cs.DM) and float(inside) == 1.0  # published: DM(1)
    assert isinstance(outside, cs.DM) and float(outside) == 0.0  # published: DM(0)
    Q = np.vstack([Q0, Q0[::-1], -Q0]).T
    assert float(kuka.in_limit(Q0, 0)) == 1.0 and float(kuka.in_limit(Q, 0)) == 1.0
    assert float(kuka.in_limit(10 * Q0, 0)) == 0.0
    assert isinstance(kuka.in_limit(cs.SX.sym("q", 7), 0), cs.SX)


def test_urdf_dirname_is_a_path(kuka):
    d = kuka.get_urdf_dirname()
    assert isinstance(d, pathlib.Path)  # published: PosixPath of the file's folder
    assert d == pathlib.Path(kuka_path()).parent
    assert optas.RobotModel(urdf_string=pathlib.Path(kuka_path()).read_text()).get_urdf_dirname() is None


def test_random_pose_takes_link_name(kuka):
    T = kuka.get_random_pose_in_global_link(link_name=EE)
    assert isinstance(T, cs.DM) and T.shape == (4, 4)
    np.testing.assert_allclose(T.full()[3], [0, 0, 0, 1])


def test_kinematics_values_as_published(kuka):
    # published, same file and q
    np.testing.assert_allclose(kuka.get_global_link_position(EE, Q0).full().ravel(),
                               [0.73280389, 0.316481814, 0.832424433], atol=1e-8)
    np.testing.assert_allclose(kuka.get_global_link_quaternion(EE, Q0).full().ravel(),
                               [-0.446561823, -0.210411681, -0.854324282, 0.162602226], atol=1e-8)
    np.testing.assert_allclose(kuka.get_global_link_rpy(EE, Q0).full().ravel(),
                               [0.395961571, -0.981701665, -2.979061905], atol=1e-8)
    J = kuka.get_global_link_geometric_jacobian(EE, Q0).full()
    np.testing.assert_allclose(J[0], [-0.316481814, -0.519814487, -0.271188779, 0.107570639, 0.060892335,
                                      -0.195454205, 0.0], atol=1e-8)
    np.testing.assert_allclose(J[5], [1.0, 0.0, 0.921060994, 0.115080989, -0.012988762, 0.375206506, 0.512618925],
                               atol=1e-8)
    Ja = kuka.get_global_link_analytical_jacobian(EE, Q0).full()
    np.testing.assert_allclose(Ja[3], [0.0, 0.11247129, -0.699516386, 0.381493754, -1.757649329, -0.367002201,
                                       -1.380669955], atol=1e-8)
    # an axis given as a vector in the link frame (normalised), list or DM
    for axis in ([1.0, 1.0, 0.0], cs.DM([1.0, 1.0, 0.0])):
        np.testing.assert_allclose(kuka.get_global_link_axis(EE, Q0, axis).full().ravel(),
                                   [-0.058359219, -0.670677554, 0.739449674], atol=1e-8)


def test_several_columns_and_numpy_output(kuka):
    Q = np.vstack([Q0, Q0[::-1], -Q0]).T
    # published: a list of 4×4 DMs for a matrix output over several columns, a 3×n DM for a vector output
    Ts = kuka.get_global_link_transform(EE, Q)
    assert isinstance(Ts, list) and len(Ts) == 3 and all(T.shape == (4, 4) for T in Ts)
    np.testing.assert_allclose(Ts[1].full()[:3, 3], [0.251091257, -0.245709174, 1.095955239], atol=1e-8)
    Ts = kuka.get_global_link_transform_function(EE, n=3)(Q)
    assert isinstance(Ts, list) and len(Ts) == 3
    P = kuka.get_global_link_position_function(EE, n=3, numpy_output=True)(Q)
    assert isinstance(P, np.ndarray) and P.shape == (3, 3)
    np.testing.assert_allclose(P[:, 2], [-0.73280389, 0.316481814, 0.832424433], atol=1e-8)
    p = kuka.get_global_link_position_function(EE, numpy_output=True)(Q0)
    assert isinstance(p, np.ndarray) and p.shape == (3,)  # published flattens a column


def test_base_frame(kuka):
    robot = optas.RobotModel(urdf_filename=kuka_path(), name="based")
    robot.add_base_frame("world", xyz=[0.1, 0.2, 0.3], rpy=[0.0, 0.0, 0.5])
    assert robot.get_root_link() == "world" and robot.ndof == 7
    np.testing.assert_allclose(robot.get_global_link_position(EE, Q0).full().ravel(),
                               [0.591366451, 0.829063821, 1.132424433], atol=1e-8)  # published


# ----------------------------------------------------------------------------- solvers
# Observed on pyoptas 1.0.7: evaluate_cost returns a 1×1 DM, evaluate_cost_terms a list of DMs in
# term order, violated_constraints four lists with one entry per block (label, ctype, diff,
# pattern = diff ≥ 0), ScipyMinimizeSolver.stats() scipy's OptimizeResult, solver.opt_type the
# problem class, solver.x0 / solver.p the stacked DMs; an unknown CasADi plugin is a ValueError,
# a QP solver given an NLP an AssertionError.


def _small_qp():
    import optas

    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 2))
    y = b.get_model_state("m", 0)
    c = b.add_parameter("c", 2)
    b.add_cost_term("track", optas.sumsqr(y - c))
    b.add_cost_term("reg", 0.5 * optas.sumsqr(y))
    b.add_equality_constraint("sum", y[0] + y[1], 1.0)
    b.add_leq_inequality_constraint("cap", y[0], 0.8)
    return b.build()


def test_solver_evaluation_helpers_return_what_the_published_package_returns():
    import casadi as cs
    import numpy as np

    import optas

    opt = _small_qp()
    s = optas.CVXOPTSolver(opt).setup()
    x, p = {"m/y/x": [0.5, 0.5]}, {"c": [1.0, 0.0]}  # the published package ignores "m/y" here
    cost = s.evaluate_cost(x, p)
    assert isinstance(cost, cs.DM) and float(cost) == 0.25 + 0.25 + 0.25  # (−0.5)² + 0.5² + ½·0.5
    terms = s.evaluate_cost_terms(x, p)
    assert isinstance(terms, list) and all(isinstance(t, cs.DM) for t in terms)
    assert [float(t) for t in terms] == [0.5, 0.25]
    lin_eq, eq, lin_ineq, ineq = s.violated_constraints(x, p)
    assert [(c.label, c.ctype) for c in lin_eq] == [("sum", "lin_eq")] and eq == [] and ineq == []
    assert [(c.label, c.ctype) for c in lin_ineq] == [("cap", "lin_ineq")]
    np.testing.assert_allclose(lin_ineq[0].diff.full().ravel(), [0.3])  # 0.8 − 0.5 ≥ 0
    assert float(lin_ineq[0].pattern) == 1.0
    assert s.opt_type is type(opt) and s.opt_type.__name__ == "QuadraticCostLinearConstraints"
    s.reset_initial_seed({"m/y/x": [0.1, 0.2]})
    s.reset_parameters(p)
    assert isinstance(s.x0, cs.DM) and s.x0.full().ravel().tolist() == [0.1, 0.2]
    assert s.p.full().ravel().tolist() == [1.0, 0.0]


def test_scipy_stats_is_an_optimize_result_and_errors_keep_the_published_classes():
    import pytest
    from scipy.optimize import OptimizeResult

    import optas

    opt = _small_qp()
    s = optas.ScipyMinimizeSolver(opt).setup("SLSQP")
    s.reset_parameters({"c": [1.0, 0.0]})
    s.solve()
    st = s.stats()
    assert isinstance(st, OptimizeResult) and st.success and st.x.shape == (2,) and st.nit >= 1
    with pytest.raises(ValueError):
        optas.CasADiSolver(opt).setup("no_such_plugin")
    with pytest.raises(TypeError):
        optas.ScipyMinimizeSolver(opt).setup("no_such_method")
    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 1))
    y = b.get_model_state("m", 0)
    b.add_cost_term("c", y[0] ** 4)
    with pytest.raises(AssertionError):
        optas.OSQPSolver(b.build()).setup(True)
