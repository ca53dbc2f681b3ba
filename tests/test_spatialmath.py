"""optas.spatialmath (API.md §2) and the numeric helpers of ``optas`` (§1).

Every function is compared with an independent reference (SciPy's
``Rotation``, NumPy) on many random samples drawn with a fixed seed, for every
accepted input type (list, tuple, float, NumPy, DM, SX). SX results are
evaluated numerically through a ``casadi.Function``. Numeric input must give
``DM``, symbolic input ``SX``.
"""

import inspect

import casadi as cs
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import optas
import optas.spatialmath as sm
from optas.spatialmath import Quaternion

N = 40  # random samples per check
TOL = 1e-10
SEED = 20240613

# --------------------------------------------------------------------------- #
# helpers
# --------------------------------------------------------------------------- #

SCALAR_KINDS = ("float", "np-float", "np-0d", "list", "tuple", "DM", "SX")
ARRAY_KINDS = ("list", "tuple", "numpy", "DM", "SX")


def _tuplify(a):
    if a.ndim == 0:
        return float(a)
    return tuple(_tuplify(x) for x in a)


def as_kind(value, kind):
    """Numeric ``value`` (float or ndarray) converted to the input type ``kind``."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return {
            "float": float(a),
            "np-float": np.float64(a),
            "np-0d": np.array(float(a)),
            "list": [float(a)],
            "tuple": (float(a),),
            "numpy": np.float64(a),
            "DM": cs.DM(float(a)),
        }[kind]
    return {
        "list": a.tolist(),
        "tuple": _tuplify(a),
        "numpy": a,
        "DM": cs.DM(a),
    }[kind]


def _shape(value):
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return (1, 1)
    if a.ndim == 1:
        return (a.shape[0], 1)
    return a.shape


def _to_numpy(out):
    if isinstance(out, Quaternion):
        out = out.getquat()
    return np.array(out, dtype=float)


def evaluate(func, samples, kind):
    """``func`` applied to each sample (a tuple of numeric args) given as ``kind``.

    Checks the return type (DM for numeric, SX for symbolic input) and returns
    the list of NumPy results.
    """
    results = []
    if kind == "SX":
        syms = [cs.SX.sym(f"a{i}", *_shape(a)) for i, a in enumerate(samples[0])]
        out = func(*syms)
        q_out = isinstance(out, Quaternion)
        if q_out:
            out = out.getquat()
        assert isinstance(out, cs.SX), f"symbolic input gave {type(out)}"
        F = cs.Function("F", syms, [out])
        for args in samples:
            results.append(np.array(F(*[cs.DM(np.asarray(a, dtype=float)) for a in args]), dtype=float))
        return results
    for args in samples:
        out = func(*[as_kind(a, kind) for a in args])
        if isinstance(out, Quaternion):
            out = out.getquat()
        assert isinstance(out, cs.DM), f"numeric input ({kind}) gave {type(out)}"
        results.append(np.array(out, dtype=float))
    return results


def kinds_for(sample):
    """Input types that make sense for a sample (all scalars → scalar kinds)."""
    if all(np.ndim(a) == 0 for a in sample):
        return SCALAR_KINDS
    if any(np.ndim(a) == 0 for a in sample):
        # mixed scalar/array arguments: same container type for every argument
        return ("numpy", "DM", "SX", "list", "tuple")
    return ARRAY_KINDS


def check(func, ref, samples, kinds=None, tol=TOL, shape=None):
    kinds = kinds or kinds_for(samples[0])
    expected = [np.asarray(ref(*s), dtype=float) for s in samples]
    for kind in kinds:
        got = evaluate(func, samples, kind)
        for s, g, e in zip(samples, got, expected):
            if shape is not None:
                assert g.shape == shape, (kind, g.shape)
            np.testing.assert_allclose(g.reshape(e.shape), e, atol=tol, rtol=0, err_msg=f"{kind} {s}")


def wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


@pytest.fixture
def rng():
    return np.random.default_rng(SEED)


def random_angles(rng, n=N, scale=np.pi):
    a = rng.uniform(-scale, scale, n)
    a[:3] = [0.0, np.pi, -np.pi / 2]  # edge cases first
    return a


def random_quats(rng, n=N):
    return Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_quat()  # xyzw


def random_rotms(rng, n=N):
    return Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix()


def random_transforms(rng, n=N):
    out = []
    for R in random_rotms(rng, n):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = rng.uniform(-3, 3, 3)
        out.append(T)
    return out


# --------------------------------------------------------------------------- #
# arrayify_args
# --------------------------------------------------------------------------- #


def test_arrayify_args_converts_everything_array_like():
    seen = {}

    @sm.arrayify_args
    def f(a, b=[1.0, 2.0], *rest, c=None, s="text", d=(4.0, 5.0, 6.0), **kw):  # noqa: B006  (a list default on purpose)
        """doc of f"""
        seen.update(a=a, b=b, rest=rest, c=c, s=s, d=d, kw=kw)
        return a

    f([1, 2, 3], np.array([[1.0, 2.0], [3.0, 4.0]]), 7.0, (8, 9), e=np.arange(4.0), g="keep", h=None)
    assert isinstance(seen["a"], cs.DM) and seen["a"].shape == (3, 1)
    np.testing.assert_array_equal(np.array(seen["a"]).ravel(), [1, 2, 3])
    assert isinstance(seen["b"], cs.DM)
    np.testing.assert_array_equal(np.array(seen["b"]), [[1, 2], [3, 4]])
    assert all(isinstance(r, cs.DM) for r in seen["rest"])
    assert seen["rest"][1].shape == (2, 1)
    assert seen["c"] is None
    assert seen["s"] == "text"
    # array-like default converted too
    assert isinstance(seen["d"], cs.DM) and seen["d"].shape == (3, 1)
    assert isinstance(seen["kw"]["e"], cs.DM) and seen["kw"]["e"].shape == (4, 1)
    assert seen["kw"]["g"] == "keep" and seen["kw"]["h"] is None

    # defaults and keyword passing
    f(a=2.5)
    assert isinstance(seen["a"], cs.DM) and seen["a"].shape == (1, 1)
    assert float(seen["a"]) == 2.5
    assert isinstance(seen["b"], cs.DM) and seen["b"].shape == (2, 1)
    np.testing.assert_array_equal(np.array(seen["b"]).ravel(), [1, 2])

    # symbolic arguments stay symbolic
    x = cs.SX.sym("x", 2)
    assert f(x) is not None and isinstance(seen["a"], cs.SX)
    m = cs.MX.sym("m", 2)
    f(m)
    assert isinstance(seen["a"], cs.MX)

    # functools.wraps
    assert f.__name__ == "f"
    assert f.__doc__ == "doc of f"
    assert inspect.signature(f).parameters.keys() == {"a", "b", "rest", "c", "s", "d", "kw"}
    assert hasattr(f, "__wrapped__")


def test_arrayify_args_nested_and_symbolic_sequences(rng):
    @sm.arrayify_args
    def ident(a):
        return a

    M = rng.normal(size=(3, 4))
    for given in (M.tolist(), _tuplify(M), [tuple(r) for r in M], list(M)):
        out = ident(given)
        assert isinstance(out, cs.DM) and out.shape == (3, 4)  # rows as in NumPy
        np.testing.assert_array_equal(np.array(out), M)
    th = cs.SX.sym("th")
    out = ident([0.0, 1.0, th])
    assert isinstance(out, cs.SX) and out.shape == (3, 1)
    F = cs.Function("F", [th], [out])
    np.testing.assert_array_equal(np.array(F(2.5)).ravel(), [0.0, 1.0, 2.5])
    out = ident((th, 2 * th))
    assert isinstance(out, cs.SX) and out.shape == (2, 1)
    # a mixed list in a real call: rotation about z by a symbolic yaw
    R = sm.rpy2r([0.0, 0.0, th])
    assert isinstance(R, cs.SX)
    F = cs.Function("F", [th], [R])
    np.testing.assert_allclose(np.array(F(0.8)), Rotation.from_euler("z", 0.8).as_matrix(), atol=TOL)
    m = cs.MX.sym("m")
    assert isinstance(ident([m, 1.0]), cs.MX)


def test_arrayify_args_default_not_mutated_between_calls():
    @sm.arrayify_args
    def g(v=[1.0, 2.0]):  # noqa: B006  (the mutable default under test)
        return v

    a = g()
    b = g()
    assert isinstance(a, cs.DM) and isinstance(b, cs.DM)
    np.testing.assert_array_equal(np.array(a), np.array(b))


# --------------------------------------------------------------------------- #
# constants, identities, star import
# --------------------------------------------------------------------------- #


def test_constants_and_aliases():
    assert sm.pi == np.pi
    assert sm.eps == np.finfo(float).eps
    assert sm.ArrayType is not None and sm.CasADiArrayType is not None


def test_star_import_gives_cs_and_functions():
    ns = {}
    exec("from optas.spatialmath import *", ns)
    assert ns["cs"] is cs
    for name in ("I3", "I4", "angvec2r", "r2t", "rotx", "roty", "rotz", "rpy2r", "rt2tr", "skew",
                 "t2r", "transl", "invt", "unit", "Quaternion", "arrayify_args", "pi", "eps"):
        assert name in ns, name


def test_identities():
    for f, n in ((sm.I3, 3), (sm.I4, 4)):
        out = f()
        assert isinstance(out, cs.DM)
        np.testing.assert_array_equal(np.array(out), np.eye(n))


# --------------------------------------------------------------------------- #
# elementary rotations
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("fun,axis", [(sm.rotx, "x"), (sm.roty, "y"), (sm.rotz, "z")])
def test_elementary_rotations(rng, fun, axis):
    samples = [(t,) for t in random_angles(rng)]
    check(fun, lambda t: Rotation.from_euler(axis, t).as_matrix(), samples, shape=(3, 3))
    # integer input
    out = fun(1)
    assert isinstance(out, cs.DM)
    np.testing.assert_allclose(np.array(out), Rotation.from_euler(axis, 1.0).as_matrix(), atol=TOL)
    np.testing.assert_allclose(np.array(fun(0.0)), np.eye(3), atol=0)


def test_angvec2r(rng):
    samples = []
    for t in random_angles(rng):
        v = rng.normal(size=3) * rng.uniform(0.1, 10.0)  # non-unit axis
        samples.append((t, v))

    def ref(t, v):
        return Rotation.from_rotvec(t * v / np.linalg.norm(v)).as_matrix()

    check(sm.angvec2r, ref, samples, shape=(3, 3))
    # zero angle → identity for any axis
    np.testing.assert_allclose(np.array(sm.angvec2r(0.0, [3.0, -1.0, 2.0])), np.eye(3), atol=1e-15)
    # symbolic axis only
    v = cs.SX.sym("v", 3)
    out = sm.angvec2r(0.7, v)
    assert isinstance(out, cs.SX)
    F = cs.Function("F", [v], [out])
    np.testing.assert_allclose(np.array(F([0, 0, 5.0])), Rotation.from_euler("z", 0.7).as_matrix(), atol=TOL)


RPY_OPTS = {
    "zyx": "ZYX", "vehicle": "ZYX",  # Rz(y) Ry(p) Rx(r)
    "xyz": "XYZ", "arm": "XYZ",      # Rx(y) Ry(p) Rz(r)
    "yxz": "YXZ", "camera": "YXZ",   # Ry(y) Rx(p) Rz(r)
}


@pytest.mark.parametrize("opt", list(RPY_OPTS) + [None])
def test_rpy2r(rng, opt):
    rpys = rng.uniform(-np.pi, np.pi, (N, 3))
    rpys[0] = 0.0
    rpys[1] = [0.3, np.pi / 2, -1.0]
    rpys[2] = [0.3, -np.pi / 2, -1.0]
    seq = RPY_OPTS[opt or "zyx"]

    def ref(rpy):
        r, p, y = rpy
        # intrinsic sequence "ABC" with angles (a, b, c) is the product R_A(a) R_B(b) R_C(c)
        return Rotation.from_euler(seq, [y, p, r]).as_matrix()

    func = sm.rpy2r if opt is None else (lambda rpy: sm.rpy2r(rpy, opt))
    check(func, ref, [(rpy,) for rpy in rpys], shape=(3, 3))
    if opt is not None:
        # keyword form
        np.testing.assert_allclose(np.array(sm.rpy2r(rpy=rpys[5], opt=opt)), ref(rpys[5]), atol=TOL)


def test_rpy2r_default_is_urdf_explicit():
    r, p, y = 0.4, -0.3, 1.1
    expected = (Rotation.from_euler("z", y) * Rotation.from_euler("y", p) * Rotation.from_euler("x", r)).as_matrix()
    np.testing.assert_allclose(np.array(sm.rpy2r([r, p, y])), expected, atol=TOL)


@pytest.mark.parametrize("opt", ["zxy", "ZYX", "", "rpy"])
def test_rpy2r_unknown_opt(opt):
    with pytest.raises(ValueError):
        sm.rpy2r([0.1, 0.2, 0.3], opt)


def test_rpy2r_wrong_size():
    with pytest.raises(ValueError):
        sm.rpy2r([0.1, 0.2])


# --------------------------------------------------------------------------- #
# skew, unit
# --------------------------------------------------------------------------- #


def test_skew_vector(rng):
    samples = [(rng.normal(size=3) * 3,) for _ in range(N)]

    def ref(v):
        # reference from the cross product: column j of skew(v) is v × e_j
        return np.column_stack([np.cross(v, e) for e in np.eye(3)])

    check(sm.skew, ref, samples, shape=(3, 3))
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(np.array(sm.skew(a)) @ b, np.cross(a, b), atol=TOL)


def test_skew_scalar(rng):
    samples = [(s,) for s in rng.normal(size=N) * 5]
    check(sm.skew, lambda s: np.array([[0.0, -s], [s, 0.0]]), samples, shape=(2, 2))
    # the 2-D skew matrix applied to p is the in-plane cross product s ẑ × p
    s, p = 1.7, np.array([0.3, -2.0])
    np.testing.assert_allclose(np.array(sm.skew(s)) @ p, np.cross([0, 0, s], [*p, 0])[:2], atol=TOL)


@pytest.mark.parametrize("bad", [[1.0, 2.0], [1.0, 2.0, 3.0, 4.0], np.eye(3), np.zeros((2, 2))])
def test_skew_bad_size(bad):
    with pytest.raises(ValueError):
        sm.skew(bad)
    with pytest.raises(ValueError):
        sm.skew(cs.SX.sym("v", *np.shape(bad)) if np.ndim(bad) == 2 else cs.SX.sym("v", len(bad)))


def test_unit(rng):
    samples = [(rng.normal(size=int(rng.integers(1, 7))) * rng.uniform(0.01, 100),) for _ in range(N)]
    for s in samples:  # variable sizes: compare one at a time
        check(sm.unit, lambda v: v / np.linalg.norm(v), [s])


# --------------------------------------------------------------------------- #
# homogeneous transforms
# --------------------------------------------------------------------------- #


def test_rt2tr_r2t_t2r_transl(rng):
    Rs = random_rotms(rng)
    ts = rng.uniform(-5, 5, (N, 3))

    def ref_rt2tr(R, t):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = t
        return T

    check(sm.rt2tr, ref_rt2tr, list(zip(Rs, ts)), shape=(4, 4))
    check(sm.r2t, lambda R: ref_rt2tr(R, np.zeros(3)), [(R,) for R in Rs], shape=(4, 4))
    Ts = [ref_rt2tr(R, t) for R, t in zip(Rs, ts)]
    check(sm.t2r, lambda T: T[:3, :3], [(T,) for T in Ts], shape=(3, 3))
    check(sm.transl, lambda T: T[:3, 3].reshape(3, 1), [(T,) for T in Ts], shape=(3, 1))
    # a row translation is accepted too
    np.testing.assert_allclose(np.array(sm.rt2tr(Rs[0], ts[0].reshape(1, 3))), Ts[0], atol=TOL)


def test_invt(rng):
    samples = [(T,) for T in random_transforms(rng)]
    check(sm.invt, np.linalg.inv, samples, tol=1e-9, shape=(4, 4))
    T = samples[3][0]
    np.testing.assert_allclose(np.array(sm.invt(T)) @ T, np.eye(4), atol=1e-12)


# --------------------------------------------------------------------------- #
# MX support
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    "fun,shape",
    [
        (sm.rotx, (1, 1)), (sm.roty, (1, 1)), (sm.rotz, (1, 1)), (sm.skew, (3, 1)), (sm.unit, (3, 1)),
        (sm.rpy2r, (3, 1)), (sm.r2t, (3, 3)), (sm.t2r, (4, 4)), (sm.transl, (4, 4)), (sm.invt, (4, 4)),
    ],
)
def test_mx_input_gives_mx(rng, fun, shape):
    x = cs.MX.sym("x", *shape)
    out = fun(x)
    assert isinstance(out, cs.MX)
    val = rng.uniform(-1, 1, shape)
    if shape == (4, 4):
        val = random_transforms(rng, 1)[0]
    if shape == (3, 3):
        val = random_rotms(rng, 1)[0]
    F = cs.Function("F", [x], [out])
    np.testing.assert_allclose(np.array(F(val)), np.array(fun(val)), atol=TOL)


# --------------------------------------------------------------------------- #
# Quaternion
# --------------------------------------------------------------------------- #


def test_quaternion_constructor_and_split(rng):
    for kind in ("float", "np-float", "DM"):
        q = rng.normal(size=4)
        Q = Quaternion(*[as_kind(c, kind) for c in q])
        quat = Q.getquat()
        assert isinstance(quat, cs.DM) and quat.shape == (4, 1)
        np.testing.assert_allclose(np.array(quat).ravel(), q, atol=0)  # stored xyzw
        parts = Q.split()
        assert len(parts) == 4
        np.testing.assert_allclose([float(p) for p in parts], q, atol=0)
    syms = [cs.SX.sym(n) for n in "xyzw"]
    Q = Quaternion(*syms)
    assert isinstance(Q.getquat(), cs.SX)
    assert all(cs.is_equal(a, b) for a, b in zip(Q.split(), syms))


def test_quaternion_sumsqr_inv(rng):
    samples = [(rng.normal(size=4) * rng.uniform(0.2, 3),) for _ in range(N)]
    check(lambda q: Quaternion.fromvec(q).sumsqr(), lambda q: np.sum(q**2), samples)

    def ref_inv(q):
        return np.array([-q[0], -q[1], -q[2], q[3]]) / np.sum(q**2)

    check(lambda q: Quaternion.fromvec(q).inv(), ref_inv, samples, shape=(4, 1))
    # q * q⁻¹ = identity, also for non-unit q
    for (q,) in samples[:10]:
        Q = Quaternion.fromvec(q)
        np.testing.assert_allclose(np.array((Q * Q.inv()).getquat()).ravel(), [0, 0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(np.array((Q.inv() * Q).getquat()).ravel(), [0, 0, 0, 1], atol=1e-12)


def test_quaternion_fromvec_getquat(rng):
    samples = [(rng.normal(size=4),) for _ in range(N)]
    check(lambda q: Quaternion.fromvec(q).getquat(), lambda q: q.reshape(4, 1), samples, shape=(4, 1))


def test_quaternion_getrotm_vs_scipy(rng):
    samples = [(q,) for q in random_quats(rng)]
    check(lambda q: Quaternion.fromvec(q).getrotm(), lambda q: Rotation.from_quat(q).as_matrix(), samples,
          shape=(3, 3))
    # ±q describe the same rotation
    q = samples[0][0]
    np.testing.assert_allclose(np.array(Quaternion.fromvec(-q).getrotm()), Rotation.from_quat(q).as_matrix(),
                               atol=TOL)
    # identity
    np.testing.assert_allclose(np.array(Quaternion(0, 0, 0, 1).getrotm()), np.eye(3), atol=0)


def test_quaternion_fromrpy_vs_scipy(rng):
    rpys = rng.uniform(-np.pi, np.pi, (N, 3))
    rpys[0] = 0.0
    rpys[1] = [0.2, np.pi / 2, 1.4]
    rpys[2] = [-2.0, -np.pi / 2, 0.1]

    def ref(rpy):
        q = Rotation.from_euler("ZYX", rpy[::-1]).as_quat()
        return q

    for kind in ARRAY_KINDS:
        got = evaluate(lambda rpy: Quaternion.fromrpy(rpy), [(r,) for r in rpys], kind)
        for rpy, g in zip(rpys, got):
            e = ref(rpy)
            assert g.shape == (4, 1)
            g = g.ravel()
            # quaternions are equal up to sign
            assert min(np.abs(g - e).max(), np.abs(g + e).max()) < TOL, (kind, rpy, g, e)
    # consistent with rpy2r
    for rpy in rpys:
        np.testing.assert_allclose(np.array(Quaternion.fromrpy(rpy).getrotm()), np.array(sm.rpy2r(rpy)), atol=TOL)


def test_quaternion_fromangvec_vs_scipy(rng):
    samples = []
    for t in random_angles(rng):
        samples.append((t, rng.normal(size=3) * rng.uniform(0.1, 10.0)))  # non-unit axis

    for kind in ("numpy", "DM", "SX", "list", "tuple"):
        got = evaluate(lambda t, v: Quaternion.fromangvec(t, v), samples, kind)
        for (t, v), g in zip(samples, got):
            e = Rotation.from_rotvec(t * v / np.linalg.norm(v)).as_quat()
            g = g.ravel()
            assert min(np.abs(g - e).max(), np.abs(g + e).max()) < TOL, (kind, t, v)
            np.testing.assert_allclose(g[3], np.cos(t / 2), atol=TOL)
    np.testing.assert_allclose(np.array(Quaternion.fromangvec(0.0, [0, 4.0, 0]).getquat()).ravel(), [0, 0, 0, 1],
                               atol=0)
    # consistent with angvec2r
    for t, v in samples[:10]:
        np.testing.assert_allclose(np.array(Quaternion.fromangvec(t, v).getrotm()), np.array(sm.angvec2r(t, v)),
                                   atol=TOL)


def test_quaternion_getrpy_vs_scipy(rng):
    quats = random_quats(rng)

    for kind in ARRAY_KINDS:
        got = evaluate(lambda q: Quaternion.fromvec(q).getrpy(), [(q,) for q in quats], kind)
        for q, g in zip(quats, got):
            assert g.shape == (3, 1)
            yaw, pitch, roll = Rotation.from_quat(q).as_euler("ZYX")
            np.testing.assert_allclose(wrap(g.ravel() - [roll, pitch, yaw]), 0.0, atol=1e-9, err_msg=kind)
            assert -np.pi / 2 <= g[1, 0] <= np.pi / 2
            assert np.all(np.abs(g) <= np.pi + 1e-12)


def _rpy_to_matrix(rpy):
    r, p, y = np.asarray(rpy, dtype=float).ravel()
    return Rotation.from_euler("ZYX", [y, p, r]).as_matrix()


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_quaternion_getrpy_gimbal_lock(rng, sign):
    """*fix*: at saturated pitch the sign is right and the angles still describe the rotation."""
    cases = [(0.0, 0.0)] + [tuple(rng.uniform(-np.pi, np.pi, 2)) for _ in range(N)]
    x = cs.SX.sym("q", 4)
    F = cs.Function("F", [x], [Quaternion.fromvec(x).getrpy()])
    for r, y in cases:
        for offset in (0.0, 1e-14, 1e-12, 1e-10, 1e-8, 1e-6):
            p = sign * (np.pi / 2 - offset)
            R = _rpy_to_matrix([r, p, y])
            # quaternions from two independent sources: SciPy and fromrpy
            q_scipy = Rotation.from_euler("ZYX", [y, p, r]).as_quat()
            q_optas = np.array(Quaternion.fromrpy([r, p, y]).getquat()).ravel()
            for q in (q_scipy, q_optas, -q_scipy):
                for out in (Quaternion.fromvec(q).getrpy(), F(q)):
                    rpy = np.array(out).ravel()
                    assert np.all(np.isfinite(rpy))
                    assert np.sign(rpy[1]) == sign, (r, p, y, rpy)
                    assert abs(rpy[1] - p) < 1e-7
                    np.testing.assert_allclose(_rpy_to_matrix(rpy), R, atol=1e-9, err_msg=f"{r} {p} {y} {rpy}")


def test_quaternion_getrpy_roundtrip_and_scale(rng):
    rpys = np.column_stack([rng.uniform(-np.pi, np.pi, N), rng.uniform(-np.pi / 2, np.pi / 2, N),
                            rng.uniform(-np.pi, np.pi, N)])
    rpys[0] = 0.0
    for rpy in rpys:
        q = Rotation.from_euler("ZYX", rpy[::-1]).as_quat()
        out = np.array(Quaternion.fromvec(q).getrpy()).ravel()
        np.testing.assert_allclose(wrap(out - rpy), 0, atol=1e-9)
        # scale and sign of the quaternion do not matter
        out2 = np.array(Quaternion.fromvec(-2.5 * q).getrpy()).ravel()
        np.testing.assert_allclose(wrap(out2 - rpy), 0, atol=1e-9)
    np.testing.assert_allclose(np.array(Quaternion(0, 0, 0, 1).getrpy()).ravel(), [0, 0, 0], atol=0)


def test_quaternion_multiplication_convention(rng):
    """``a * b`` represents ``R(b) @ R(a)`` (Hamilton ``b ⊗ a``)."""
    qa, qb = random_quats(rng), random_quats(rng)
    for a, b in zip(qa, qb):
        A, B = Quaternion.fromvec(a), Quaternion.fromvec(b)
        prod = A * B
        assert isinstance(prod, Quaternion)
        Ra, Rb = Rotation.from_quat(a).as_matrix(), Rotation.from_quat(b).as_matrix()
        np.testing.assert_allclose(np.array(prod.getrotm()), Rb @ Ra, atol=TOL)
        # Hamilton product b ⊗ a, computed independently from the (w, v) formula
        wa, va, wb, vb = a[3], a[:3], b[3], b[:3]
        hamilton = np.r_[wb * va + wa * vb + np.cross(vb, va), wb * wa - vb @ va]
        np.testing.assert_allclose(np.array(prod.getquat()).ravel(), hamilton, atol=TOL)
    # symbolic
    xa, xb = cs.SX.sym("a", 4), cs.SX.sym("b", 4)
    prod = Quaternion.fromvec(xa) * Quaternion.fromvec(xb)
    assert isinstance(prod.getquat(), cs.SX)
    F = cs.Function("F", [xa, xb], [prod.getrotm()])
    a, b = qa[0], qb[0]
    np.testing.assert_allclose(np.array(F(a, b)),
                               Rotation.from_quat(b).as_matrix() @ Rotation.from_quat(a).as_matrix(), atol=TOL)
    with pytest.raises(TypeError):
        Quaternion(0, 0, 0, 1) * "not a quaternion"


def test_quaternion_methods_documented():
    for name in ("split", "sumsqr", "inv", "getquat", "getrpy", "getrotm", "fromrpy", "fromvec", "fromangvec"):
        assert getattr(Quaternion, name).__doc__
    assert "R(b) @ R(a)" in Quaternion.__doc__ or "R(other) @ R(self)" in Quaternion.__doc__


# --------------------------------------------------------------------------- #
# optas top level
# --------------------------------------------------------------------------- #


def test_top_level_names():
    for name in ("SX", "DM", "MX", "Function", "vertcat", "horzcat", "vec", "sumsqr", "sqrt", "diag"):
        assert getattr(optas, name) is getattr(cs, name), name
    assert optas.pi == np.pi
    assert optas.np is np
    for name in sm.__all__:
        if name not in ("cs",):
            assert getattr(optas, name) is getattr(sm, name), name


def test_deg2rad_rad2deg(rng):
    samples = [(rng.uniform(-720, 720, 3),) for _ in range(N)]
    check(optas.deg2rad, np.deg2rad, samples)
    check(optas.rad2deg, np.rad2deg, samples)
    scalars = [(d,) for d in rng.uniform(-720, 720, N)]
    check(optas.deg2rad, np.deg2rad, scalars)
    check(optas.rad2deg, np.rad2deg, scalars)
    assert isinstance(optas.deg2rad(180), cs.DM)
    np.testing.assert_allclose(float(optas.deg2rad(180)), np.pi, atol=1e-15)
    x = cs.SX.sym("x", 2)
    F = cs.Function("F", [x], [optas.rad2deg(optas.deg2rad(x))])
    np.testing.assert_allclose(np.array(F([12.0, -33.0])).ravel(), [12.0, -33.0], atol=1e-12)


def test_clip(rng):
    samples = []
    for _ in range(N):
        lo = rng.uniform(-2, 0, 4)
        hi = lo + rng.uniform(0, 3, 4)
        samples.append((rng.uniform(-4, 4, 4), lo, hi))
    check(optas.clip, lambda x, lo, hi: np.clip(x, lo, hi).reshape(4, 1), samples, shape=(4, 1))
    # scalar bounds
    x = rng.uniform(-4, 4, 5)
    np.testing.assert_allclose(np.array(optas.clip(x, -1.0, 0.5)).ravel(), np.clip(x, -1.0, 0.5), atol=0)
    assert isinstance(optas.clip(3.0, 0.0, 1.0), cs.DM)
    assert float(optas.clip(3.0, 0.0, 1.0)) == 1.0
    s = cs.SX.sym("s")
    assert isinstance(optas.clip(s, 0.0, 1.0), cs.SX)


def test_quaternion_getrpy_derivative_is_identity_through_fromrpy(rng):
    """d getrpy(fromrpy(rpy)) / d rpy = I away from gimbal lock (smooth symbolic expression)."""
    s = cs.SX.sym("rpy", 3)
    J = cs.Function("J", [s], [cs.jacobian(Quaternion.fromrpy(s).getrpy(), s)])
    for _ in range(N):
        rpy = np.r_[rng.uniform(-3.0, 3.0), rng.uniform(-1.5, 1.5), rng.uniform(-3.0, 3.0)]
        np.testing.assert_allclose(np.array(J(rpy)), np.eye(3), atol=1e-8)
    np.testing.assert_allclose(np.array(J([0.0, 0.0, 0.0])), np.eye(3), atol=1e-12)
