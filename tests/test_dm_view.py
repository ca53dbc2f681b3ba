"""Result DMs built by direct copy (``optas.solvers._dm``) equal the ones CasADi's constructor builds."""

import ctypes

import casadi as cs
import numpy as np
import pytest

import optas
import optas.exceptions
from optas.solvers import _dm
from optas.solvers._dm import DMView


@pytest.fixture(params=["extension", "ctypes"])
def native(request, monkeypatch):
    """Each DMView and conversion path: the compiled extension's functions, or ctypes without it."""
    if request.param == "ctypes":
        monkeypatch.setattr(_dm, "native_extension", lambda: None)
    else:
        assert _dm.native_extension() is not None  # Python's headers and a compiler, as on this machine
    return request.param


def test_layout_probe_passes_here():
    # On this machine's CasADi the direct copy must be in use, or the control loop silently loses its speed.
    assert _dm.fast_path_works()


@pytest.mark.parametrize("fast", [True, False])
def test_views_copy_the_current_values_into_new_objects(native, fast, monkeypatch):
    if not fast:
        monkeypatch.setattr(_dm, "fast_path_works", lambda: False)
    source = np.arange(12.0)
    block = DMView(cs.Sparsity.dense(2, 3), source, np.arange(4, 10))
    gathered = DMView(cs.Sparsity.dense(3, 1), source, np.array([11, 0, 5]))
    first = block()
    expected = cs.DM(cs.Sparsity.dense(2, 3), source[4:10])
    assert first.shape == (2, 3) and first.sparsity() == expected.sparsity()
    np.testing.assert_array_equal(first.full(), expected.full())
    np.testing.assert_array_equal(gathered().full().ravel(), [11.0, 0.0, 5.0])
    source[:] = -source
    second = block()
    np.testing.assert_array_equal(first.full(), expected.full())  # the earlier result is its own copy
    np.testing.assert_array_equal(second.full(), -expected.full())
    second[0, 0] = 100.0  # and writing into a result touches neither the source nor other results
    assert source[4] == -4.0 and float(block()[0, 0]) == -4.0


def test_view_rejects_a_buffer_it_cannot_read_by_address():
    with pytest.raises(ValueError, match="contiguous float64"):
        DMView(cs.Sparsity.dense(2, 1), np.arange(4), np.array([0, 1]))
    with pytest.raises(ValueError, match="2 indices for a sparsity with 3 nonzeros"):
        DMView(cs.Sparsity.dense(3, 1), np.zeros(4), np.array([0, 1]))


def test_dense_values_reads_a_dm_like_full_and_falls_back_for_sparse_ones(native):
    import casadi as cs
    import numpy as np

    from optas.solvers._dm import dense_values, fast_path_works

    assert fast_path_works()  # the layout this CasADi build has
    rng = np.random.default_rng(0)
    for shape in [(1, 1), (7, 1), (1, 7), (3, 3), (4, 2), (0, 3)]:
        value = cs.DM(rng.standard_normal(shape))
        out = dense_values(value)
        assert out.shape == shape
        np.testing.assert_array_equal(out, value.full())  # the reference: CasADi's own conversion
        if out.size:
            out[0, 0] = 99.0
            assert float(value[0, 0]) != 99.0  # a copy, never a view of the DM's memory
    assert dense_values(cs.DM.eye(3)) is None  # sparse: the caller converts the ordinary way
    assert dense_values(cs.DM(2, 2)) is None


def test_remembered_shapes_stay_right_when_patterns_come_and_go(native):
    """The shape of a sparsity is remembered by its node's address; the node is kept alive, so a
    freed pattern's memory never answers for another one, and past the memo's size shapes are read."""
    rng = np.random.default_rng(1)
    shapes = [(m, n) for m in range(1, 25) for n in range(1, 16)]  # more patterns than the memo holds
    assert len(shapes) > _dm._MAX_SHAPES
    for round_ in range(2):
        for shape in shapes[round_::2] + shapes:
            value = cs.DM(rng.standard_normal(shape))
            head = _dm.dense_head(value)
            assert head is not None and head[:2] == value.shape  # CasADi's own shape is the reference
            np.testing.assert_array_equal(_dm.dense_values(value), value.full())
            del value  # its pattern may now be freed, unless it is remembered
    assert _dm.dense_head(cs.DM(rng.standard_normal((3, 2))).T)[:2] == (2, 3)


def test_solve_results_convert_to_numpy_from_their_own_memory(native):
    import pickle

    import casadi as cs
    import numpy as np

    import optas
    from optas.solvers._dm import ResultDM

    b = optas.OptimizationBuilder(1, tasks=optas.TaskModel("m", 3))
    y = b.get_model_state("m", 0)
    c = b.add_parameter("c", 3)
    b.add_cost_term("c", optas.sumsqr(y - c))
    solver = optas.CasADiSolver(b.build()).setup("qrqp", fast=True)
    solver.reset_parameters({"c": [1.0, -2.0, 3.0]})
    y_opt = solver.solve()["m/y"]
    assert isinstance(y_opt, cs.DM) and type(y_opt) is ResultDM
    reference = cs.DM.full(y_opt)  # CasADi's own conversion
    np.testing.assert_allclose(reference.ravel(), [1.0, -2.0, 3.0], atol=1e-9)
    for converted in (np.asarray(y_opt), y_opt.full(), np.array(y_opt, dtype=np.float32)):
        assert converted.shape == (3, 1)
        np.testing.assert_allclose(converted, reference, rtol=1e-6)
    y_opt[1] = 7.0  # changed in place: the conversion reads the current values
    assert np.asarray(y_opt)[1, 0] == 7.0 and y_opt.full()[1, 0] == 7.0
    assert type(y_opt * 2) is cs.DM and float((y_opt * 2)[1]) == 14.0
    again = pickle.loads(pickle.dumps(y_opt))
    np.testing.assert_array_equal(np.asarray(again), np.asarray(y_opt))


def _two_label_solver():
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 3, 2)
    t = b.add_parameter("t", 3, 2)
    v = b.add_parameter("v", 4)
    b.add_cost_term("c", optas.sumsqr(x - t) + optas.sumsqr(v[:3]))
    return optas.CasADiSolver(b.build()).setup("ipopt")


def test_dm_inputs_are_copied_by_one_native_call_here():
    # with a C compiler and Python's headers (as on this machine) the copy must be an extension
    # function, or every DM input costs more (a ctypes call about 1 µs, the extension's 0.1 µs)
    copy = _dm.native_dm_copy()
    assert copy is not None and type(copy).__name__ == "builtin_function_or_method", copy
    dm, out = optas.DM(np.arange(6.0).reshape(3, 2)), np.zeros(6)
    assert copy(int(dm.this), out.ctypes.data, 3, 2) == 0
    np.testing.assert_array_equal(out, [0.0, 2.0, 4.0, 1.0, 3.0, 5.0])  # column-major, as CasADi stores it
    assert copy(int(dm.this), out.ctypes.data, 2, 3) != 0  # another shape: not copied
    with pytest.raises(TypeError):
        copy(int(dm.this), out.ctypes.data, 3)


@pytest.mark.parametrize("path", ["extension", "ctypes call", "ctypes reads", "numpy"])
def test_dm_seeds_and_parameters_are_written_as_their_arrays_are(path, monkeypatch):
    import optas.solvers.base

    if path == "ctypes call":  # no Python headers: the same C function through ctypes
        monkeypatch.setattr(_dm, "native_extension", lambda: None)
        copy = _dm.native_dm_copy.__wrapped__()
        assert isinstance(copy, ctypes._CFuncPtr), copy
        monkeypatch.setattr(optas.solvers.base, "native_dm_copy", lambda: copy)
    if path in ("ctypes reads", "numpy"):  # no compiler: ctypes reads and a memmove
        monkeypatch.setattr(optas.solvers.base, "native_dm_copy", lambda: None)
    if path == "numpy":  # the layout probe failed: every DM goes through its NumPy conversion
        monkeypatch.setattr(_dm, "fast_path_works", lambda: False)
    solver = _two_label_solver()
    T = np.arange(6.0).reshape(3, 2) - 2.5
    cases = [({"t": T, "v": [1.0, 2.0, 3.0, 4.0]}),
             ({"v": np.array([[1.0, 2.0, 3.0, 4.0]])}),  # a row for a column: a vector of the right size
             ({"t": T[:, :1].repeat(2, axis=1)})]
    for values in cases:
        solver.reset_parameters({k: np.asarray(a, dtype=float) for k, a in values.items()})
        expected = solver._p.copy()
        solver.reset_parameters({k: optas.DM(np.asarray(a, dtype=float)) for k, a in values.items()})
        np.testing.assert_array_equal(solver._p, expected)
    solver.reset_initial_seed({"x": optas.DM(T)})
    np.testing.assert_array_equal(solver._x0, T.ravel(order="F"))
    # a sparse DM is converted, its structural zeros as zeros
    sparse = optas.DM(cs.Sparsity.diag(4), [1.0, 2.0, 3.0, 4.0])[:, 0]
    solver.reset_parameters({"v": sparse})
    np.testing.assert_array_equal(solver._p[-4:], [1.0, 0.0, 0.0, 0.0])


def test_a_dm_of_the_wrong_shape_or_with_nan_is_refused_in_words():
    solver = _two_label_solver()
    with pytest.raises(optas.exceptions.ShapeError, match=r"'t': expected shape 3×2, got \(2, 3\)"):
        solver.reset_parameters({"t": optas.DM(np.ones((2, 3)))})
    bad = np.ones((3, 2))
    bad[1, 1] = np.nan
    with pytest.warns(RuntimeWarning, match=r"'t': entry \[1,1\] is nan"):
        solver.reset_parameters({"v": optas.DM([1.0, 2.0, 3.0, 4.0]), "t": optas.DM(bad)})
    assert np.isfinite(solver._p).all()  # the refused value is not kept
    with pytest.warns(RuntimeWarning, match=r"parameter 'v' entry \[3,0\] is inf; no expression"):
        solver.reset_parameters({"v": optas.DM([1.0, 2.0, 3.0, np.inf])})  # v[3] is unused: passed on
    assert solver._p[-1] == np.inf


def test_a_result_the_caller_keeps_never_changes_and_a_dropped_one_may_carry_the_next(native):
    # a DM nobody but the view holds is written again in place (making one costs ~6 µs through SWIG);
    # one the caller still holds, in a kept dict, a list or a name, is never touched
    source = np.arange(6.0)
    view = DMView(cs.Sparsity.dense(3, 2), source, np.arange(6))
    kept, values = [], []
    for k in range(6):
        source[:] = np.arange(6.0) * (k + 1)
        dm = view()
        np.testing.assert_array_equal(dm.full(), (np.arange(6.0) * (k + 1)).reshape(2, 3).T)
        if k % 2 == 0:
            kept.append(dm)
            values.append(dm.full().copy())
        del dm
    for dm, v in zip(kept, values):
        np.testing.assert_array_equal(dm.full(), v)
    assert len({id(dm) for dm in kept}) == len(kept)



def test_a_dropped_result_is_written_again_instead_of_a_new_one(native, monkeypatch):
    made = []
    new_dm = _dm._new_dm
    monkeypatch.setattr(_dm, "_new_dm", lambda sp: made.append(1) or new_dm(sp))
    source = np.arange(3.0)
    view = DMView(cs.Sparsity.dense(3, 1), source, np.arange(3))
    for k in range(10):  # a control loop that reads each result and drops it
        source[:] = k
        assert np.all(np.asarray(view()) == k)
    assert len(made) == 1
    held = view()
    source[:] = 42.0
    assert np.all(np.asarray(view()) == 42.0) and np.all(np.asarray(held) == 9.0) and len(made) == 2
    resized = view()
    resized.resize(1, 2)  # changed in place, then dropped: not the pattern it was made with
    del resized
    again = view()
    assert again.shape == (3, 1) and np.all(np.asarray(again) == 42.0) and len(made) == 3


def test_solve_results_kept_across_solves_keep_their_values(native):
    b = optas.OptimizationBuilder(T=1)
    x = b.add_decision_variables("x", 2)
    t = b.add_parameter("t", 2)
    b.add_cost_term("c", optas.sumsqr(x - t))
    solver = optas.CasADiSolver(b.build()).setup("qrqp", fast=True)
    results = []
    for k in range(5):
        solver.reset_parameters({"t": [k, -k]})
        results.append(solver.solve())
        solver.solve()  # a result dropped at once, between the kept ones
    for k, sol in enumerate(results):
        np.testing.assert_allclose(sol["x"].full().ravel(), [k, -k], atol=1e-9)
