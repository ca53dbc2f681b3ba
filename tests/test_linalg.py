"""``optas.det``: the same determinant as NumPy for every input type, with a smaller SX graph than casadi.det."""

import casadi as cs
import numpy as np
import pytest

import optas


def sx_det_at(n, values, sparsity=None):
    A = cs.SX.sym("A", sparsity if sparsity is not None else cs.Sparsity.dense(n, n))
    return float(cs.Function("d", [A], [optas.det(A)])(values))


@pytest.mark.parametrize("n", range(1, 9))
def test_dense_sx_matches_numpy(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        M = rng.normal(size=(n, n))
        assert sx_det_at(n, M) == pytest.approx(np.linalg.det(M), rel=1e-10, abs=1e-12)


def test_structural_zeros_and_singular_matrices():
    rng = np.random.default_rng(1)
    M = np.tril(rng.normal(size=(5, 5)))
    assert sx_det_at(5, cs.sparsify(cs.DM(M)), cs.Sparsity.lower(5)) == pytest.approx(np.prod(np.diag(M)), rel=1e-12)
    # A structurally empty column gives an exact zero, not NaN: the expansion never divides.
    A = cs.SX.sym("A", 4, 4)
    A[:, 2] = 0
    assert cs.SX(optas.det(A)).is_zero()
    singular = rng.normal(size=(6, 3)) @ rng.normal(size=(3, 6))  # rank 3
    assert sx_det_at(6, singular) == pytest.approx(0.0, abs=1e-9)


def test_other_types_are_casadis_det():
    rng = np.random.default_rng(2)
    M = rng.normal(size=(4, 4))
    assert float(optas.det(cs.DM(M))) == pytest.approx(np.linalg.det(M))
    assert float(optas.det(M)) == pytest.approx(np.linalg.det(M))
    assert float(optas.det(M.tolist())) == pytest.approx(np.linalg.det(M))
    X = cs.MX.sym("X", 4, 4)
    assert float(cs.Function("d", [X], [optas.det(X)])(M)) == pytest.approx(np.linalg.det(M))
    big = rng.normal(size=(9, 9))  # above the shared-minor size: CasADi's own expansion
    assert sx_det_at(9, big) == pytest.approx(np.linalg.det(big), rel=1e-9)


def test_manipulability_graph_is_smaller_with_the_same_derivatives():
    J = cs.SX.sym("J", 6, 7)
    m_ours, m_casadi = cs.sqrt(optas.det(J @ J.T)), cs.sqrt(cs.det(J @ J.T))
    rng = np.random.default_rng(3)
    Jv = rng.normal(size=(6, 7))
    grad = cs.Function("g", [J], [cs.gradient(m_ours, J), cs.gradient(m_casadi, J)])
    g1, g2 = (np.asarray(v) for v in grad(Jv))
    np.testing.assert_allclose(g1, g2, rtol=1e-9)
    # The same gradient by a formula: d sqrt(det(J Jᵀ)) / dJ = sqrt(det) (J Jᵀ)⁻¹ J.
    M = Jv @ Jv.T
    np.testing.assert_allclose(g1, np.sqrt(np.linalg.det(M)) * np.linalg.solve(M, Jv), rtol=1e-9)
    hess = [cs.Function("h", [J], [cs.hessian(m, J)[0]]).n_instructions() for m in (m_ours, m_casadi)]
    assert hess[0] < 0.5 * hess[1]
