"""optas.sx_container.SXContainer (API.md §3).

Stacking is compared with NumPy's column-major ``ravel(order="F")`` on
random shapes and random values.
"""

import copy
import pickle

import casadi as cs
import numpy as np
import pytest

import optas
from optas.sx_container import SXContainer

SEED = 7


@pytest.fixture
def rng():
    return np.random.default_rng(SEED)


def random_container(rng, n_labels=6, prefix="v"):
    c = SXContainer()
    shapes = {}
    for i in range(n_labels):
        m, n = (int(k) for k in rng.integers(1, 5, 2))
        label = f"{prefix}{i}/x"
        c[label] = cs.SX.sym(f"{prefix}{i}", m, n)
        shapes[label] = (m, n)
    return c, shapes


def eval_vec(c, values):
    """Numeric value of c.vec() when each label's symbols take ``values[label]`` (m×n arrays)."""
    syms = list(c.values())
    F = cs.Function("F", syms, [c.vec()])
    return np.array(F(*[cs.DM(values[k]) for k in c]), dtype=float).ravel()


def test_reachable_from_optas():
    assert optas.sx_container.SXContainer is SXContainer


def test_insertion_order_and_duplicates(rng):
    c = SXContainer()
    labels = [f"name{int(i)}" for i in rng.permutation(20)]
    for label in labels:
        c[label] = cs.SX.sym(label, 2)
    assert list(c.keys()) == labels
    assert c.labels() == labels
    with pytest.raises(KeyError):
        c[labels[3]] = cs.SX.sym("again")
    with pytest.raises(KeyError):
        c.add(labels[0], cs.SX.sym("again"), is_discrete=True)
    assert list(c.keys()) == labels  # unchanged by the failed insertion
    assert not c.variable_is_discrete(labels[0])


def test_values_are_sx():
    c = SXContainer()
    c["a"] = cs.SX.sym("a", 2, 2)
    c["b"] = cs.SX(cs.DM([1.0, 2.0]))
    c["c"] = 3.0
    assert all(isinstance(v, cs.SX) for v in c.values())
    assert c["b"].shape == (2, 1) and c["c"].shape == (1, 1)
    # Other types are refused as published (tests/test_published_contract.py has the details).
    with pytest.raises(TypeError):
        c["d"] = cs.DM([1.0, 2.0])


def test_vec_is_column_major_in_insertion_order(rng):
    for _ in range(10):
        c, shapes = random_container(rng)
        values = {k: rng.normal(size=s) for k, s in shapes.items()}
        v = c.vec()
        assert isinstance(v, cs.SX)
        assert v.shape == (sum(m * n for m, n in shapes.values()), 1)
        expected = np.concatenate([values[k].ravel(order="F") for k in c])
        np.testing.assert_array_equal(eval_vec(c, values), expected)
        assert c.numel() == expected.size
        z = c.zero()
        assert list(z) == list(c) and all(isinstance(v, cs.DM) for v in z.values())
        assert {k: v.shape for k, v in z.items()} == shapes
        np.testing.assert_array_equal(np.array(c.dict2vec(z)).ravel(), np.zeros(expected.size))


def test_empty_container():
    c = SXContainer()
    assert c.numel() == 0
    assert c.vec().shape[0] == 0
    assert c.zero() == {}
    assert c.dict2vec({}).shape[0] == 0
    assert c.vec2dict([]) == {}
    assert c.discrete() == []
    assert not c.has_discrete_variables()


def test_vec2dict(rng):
    for _ in range(10):
        c, shapes = random_container(rng)
        values = {k: rng.normal(size=s) for k, s in shapes.items()}
        flat = np.concatenate([values[k].ravel(order="F") for k in c])
        for given in (flat, flat.tolist(), cs.DM(flat), flat.reshape(1, -1)):
            d = c.vec2dict(given)
            assert list(d.keys()) == list(c.keys())
            for k, s in shapes.items():
                assert isinstance(d[k], cs.DM)
                assert d[k].shape == s
                np.testing.assert_array_equal(np.array(d[k]), values[k])
        with pytest.raises(ValueError):
            c.vec2dict(np.zeros(flat.size + 1))
    # symbolic input gives symbolic entries
    c, shapes = random_container(rng, 3)
    s = cs.SX.sym("s", c.numel())
    d = c.vec2dict(s)
    assert all(isinstance(v, cs.SX) and v.shape == shapes[k] for k, v in d.items())


def test_dict2vec(rng):
    for _ in range(10):
        c, shapes = random_container(rng)
        values = {k: rng.normal(size=s) for k, s in shapes.items()}
        labels = list(c.keys())
        given = {k: values[k] for k in labels[::2]}  # every other label missing
        given["not/a/label"] = np.ones(3)  # passed over
        out = c.dict2vec(given)
        assert isinstance(out, cs.DM)
        expected = np.concatenate(
            [values[k].ravel(order="F") if k in given else np.zeros(int(np.prod(shapes[k]))) for k in labels]
        )
        assert out.shape == (expected.size, 1)
        np.testing.assert_array_equal(np.array(out).ravel(), expected)
        # round trip with vec2dict
        full = c.dict2vec(values)
        back = c.vec2dict(full)
        for k in labels:
            np.testing.assert_array_equal(np.array(back[k]), values[k])
    assert c.dict2vec(None).shape == (c.numel(), 1)
    np.testing.assert_array_equal(np.array(c.dict2vec({})).ravel(), np.zeros(c.numel()))


def test_dict2vec_accepts_lists_dm_and_flat_vectors():
    c = SXContainer()
    c["a"] = cs.SX.sym("a", 2, 3)
    c["b"] = cs.SX.sym("b", 3)
    c["s"] = cs.SX.sym("s")
    A = np.arange(6.0).reshape(2, 3)
    for a in (A, A.tolist(), cs.DM(A), A.ravel(order="F")):
        for b in ([1.0, 2.0, 3.0], (1.0, 2.0, 3.0), np.array([[1.0, 2.0, 3.0]]), cs.DM([1.0, 2.0, 3.0])):
            out = np.array(c.dict2vec({"a": a, "b": b, "s": 4.0})).ravel()
            np.testing.assert_array_equal(out, np.r_[A.ravel(order="F"), 1.0, 2.0, 3.0, 4.0])


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((3, 2)), 1.0])
def test_dict2vec_wrong_shape_names_label(bad):
    c = SXContainer()
    c["good"] = cs.SX.sym("g")
    c["robot/q/x"] = cs.SX.sym("q", 2, 3)
    with pytest.raises(ValueError, match="robot/q/x"):
        c.dict2vec({"robot/q/x": bad})


def test_union(rng):
    a, sa = random_container(rng, 3, "a")
    b, sb = random_container(rng, 4, "b")
    b.add("b/int", cs.SX.sym("i", 2), is_discrete=True)
    u = a + b
    assert isinstance(u, SXContainer)
    assert list(u.keys()) == list(a.keys()) + list(b.keys())
    assert all(u[k] is a[k] for k in a) and all(u[k] is b[k] for k in b)
    assert u.variable_is_discrete("b/int") and not u.variable_is_discrete("a0/x")
    assert u.has_discrete_variables()
    assert u.discrete() == a.discrete() + b.discrete()
    # operands unchanged
    assert list(a.keys()) == list(sa) and not a.has_discrete_variables()
    assert "b/int" not in a
    # overlapping labels are not a union of distinct entries
    with pytest.raises(KeyError):
        a + a
    # in-place union
    a += b
    assert list(a.keys()) == list(u.keys()) and a.variable_is_discrete("b/int")


def test_discreteness(rng):
    c = SXContainer()
    c.add("x", cs.SX.sym("x", 2, 2))
    c.add("i", cs.SX.sym("i", 3), is_discrete=True)
    c["y"] = cs.SX.sym("y")
    c.add("j", cs.SX.sym("j", 1, 2), True)
    assert not c.variable_is_discrete("x")
    assert c.variable_is_discrete("i")
    assert not c.variable_is_discrete("y")
    assert c.variable_is_discrete("j")
    assert c.has_discrete_variables()
    d = c.discrete()
    assert d == [False] * 4 + [True] * 3 + [False] + [True] * 2
    assert len(d) == c.numel() == c.vec().shape[0]
    assert all(type(v) is bool for v in d)

    plain = SXContainer()
    plain["x"] = cs.SX.sym("x", 3)
    assert not plain.has_discrete_variables()
    assert plain.discrete() == [False] * 3


def test_discreteness_per_container():
    """*fix*: two containers in one process never share discreteness."""
    a = SXContainer()
    b = SXContainer()
    a.add("z", cs.SX.sym("z", 2), is_discrete=True)
    b.add("z", cs.SX.sym("z", 2), is_discrete=False)
    b["w"] = cs.SX.sym("w")
    assert a.variable_is_discrete("z")
    assert not b.variable_is_discrete("z")
    assert not b.has_discrete_variables()
    assert b.discrete() == [False, False, False]
    # a fresh container knows nothing about the labels of another
    c = SXContainer()
    c["z"] = cs.SX.sym("z", 2)
    assert not c.has_discrete_variables()
    assert not SXContainer().has_discrete_variables()
    assert "_discrete" not in vars(SXContainer)  # not a class attribute
    # deleting and re-adding a label does not resurrect its flag
    a.pop("z")
    a["z"] = cs.SX.sym("z", 2)
    assert not a.variable_is_discrete("z") and not a.has_discrete_variables()
    b.add("q", cs.SX.sym("q"), True)
    del b["q"]
    assert not b.variable_is_discrete("q") and not b.has_discrete_variables()


def _make():
    c = SXContainer()
    x = cs.SX.sym("x", 2, 3)
    c.add("x", x)
    c.add("n", cs.SX.sym("n", 2), is_discrete=True)
    c["e"] = 2 * x[:, 0] + 1  # an expression sharing symbols with "x"
    return c


def _same_structure(a, b):
    assert list(a.keys()) == list(b.keys())
    assert [v.shape for v in a.values()] == [v.shape for v in b.values()]
    assert [str(v) for v in a.values()] == [str(v) for v in b.values()]
    assert a.discrete() == b.discrete()
    assert a.has_discrete_variables() == b.has_discrete_variables()


@pytest.mark.parametrize(
    "copier,keeps_discrete",
    [(copy.copy, True), (lambda c: c.copy(), True), (SXContainer, True),
     (lambda c: SXContainer(list(c.items())), False)],
    ids=["copy.copy", "method", "constructor", "pairs"],
)
def test_shallow_copies(copier, keeps_discrete):
    c = _make()
    d = copier(c)
    assert isinstance(d, SXContainer) and d is not c
    assert list(d.keys()) == list(c.keys())
    assert all(d[k] is c[k] for k in c)
    if keeps_discrete:
        _same_structure(c, d)
    else:  # plain (label, SX) pairs carry no discreteness
        assert not d.has_discrete_variables()
    # independent afterwards
    d["extra"] = cs.SX.sym("extra")
    assert "extra" not in c and "extra" in d


def test_copy_method_and_constructor_keep_discreteness():
    c = _make()
    for d in (copy.copy(c), c.copy(), SXContainer(c)):
        _same_structure(c, d)
        d.add("more", cs.SX.sym("m"), True)
        assert "more" not in c
    # construction from a plain mapping and from keywords
    d = SXContainer({"a": cs.SX.sym("a", 2)}, b=cs.SX.sym("b"))
    assert list(d.keys()) == ["a", "b"] and not d.has_discrete_variables()


def test_deepcopy_keeps_symbols_and_discreteness():
    c = _make()
    d = copy.deepcopy(c)
    _same_structure(c, d)
    x, e = d["x"], d["e"]
    assert cs.depends_on(e, x)
    # deepcopy of an SX keeps the symbols (CasADi semantics): same values
    F = cs.Function("F", [c["x"]], [d["e"]])
    X = np.arange(6.0).reshape(2, 3)
    np.testing.assert_allclose(np.array(F(X)).ravel(), 2 * X[:, 0] + 1)


def test_pickle_round_trip():
    c = _make()
    for proto in range(2, pickle.HIGHEST_PROTOCOL + 1):
        d = pickle.loads(pickle.dumps(c, protocol=proto))
        assert isinstance(d, SXContainer)
        _same_structure(c, d)
        # symbols shared between entries stay shared after unpickling
        assert cs.depends_on(d["e"], d["x"])
        F = cs.Function("F", [d["x"]], [d["e"]])
        X = np.arange(6.0).reshape(2, 3)
        np.testing.assert_allclose(np.array(F(X)).ravel(), 2 * X[:, 0] + 1)
    # also inside a CasADi pickle context
    with cs.global_pickle_context():
        data = pickle.dumps(c)
    with cs.global_unpickle_context():
        d = pickle.loads(data)
    _same_structure(c, d)
    # empty
    e = pickle.loads(pickle.dumps(SXContainer()))
    assert isinstance(e, SXContainer) and len(e) == 0
