"""Result DMs built by direct copy (``optas.solvers._dm``) equal the ones CasADi's constructor builds."""

import casadi as cs
import numpy as np
import pytest

from optas.solvers import _dm
from optas.solvers._dm import DMView


def test_layout_probe_passes_here():
    # On this machine's CasADi the direct copy must be in use, or the control loop silently loses its speed.
    assert _dm.fast_path_works()


@pytest.mark.parametrize("fast", [True, False])
def test_views_copy_the_current_values_into_new_objects(fast, monkeypatch):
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


def test_dense_values_reads_a_dm_like_full_and_falls_back_for_sparse_ones():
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
