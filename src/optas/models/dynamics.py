"""Symbolic rigid-body dynamics of a kinematic tree (RNEA and CRBA on CasADi SX).

Conventions: the base (root link) is fixed; gravity is a 3-vector in the root
frame (m/s², default ``[0, 0, -9.81]``). Joint vectors ``q``, ``qd``, ``qdd``
and ``tau`` are ``ndof``×1 in the order of the actuated joints; torques are in
N m for revolute joints and N for prismatic joints.

Internally every moving joint carries one *body*; links attached through fixed
joints are lumped into the body of their nearest moving ancestor (their
inertias are summed in that body's frame), so fixed joints cost nothing in
the symbolic graph. Spatial vectors are handled as pairs of 3-vectors
(angular, linear) in body coordinates, following Featherstone's algorithms.

Mimic joints move as ``multiplier * q[parent] + offset``; the dynamics is
computed over all moving joints and mapped onto the degrees of freedom with
the constant Jacobian ``G = d(joint values)/dq``: ``tau = Gᵀ tau_joints`` and
``M = Gᵀ M_joints G`` (the chain rule / virtual work).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple, Union

import casadi as cs
import numpy as np

from ..exceptions import ShapeError
from .kinematic_tree import KinematicTree
from .kinematics import _axis_rotation

Array = Union[cs.DM, cs.SX, cs.MX]
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)


@dataclass
class _Body:
    """A moving joint and the rigid body it carries (everything in body coordinates)."""

    joint: str
    type: str  # "revolute"/"continuous" (rotation) or "prismatic"
    parent: int  # index of the parent body (0 is the fixed root)
    origin: np.ndarray  # 4×4, parent body frame ← joint frame (constant)
    axis: np.ndarray  # unit 3-vector, joint frame (= body frame)
    dof: int  # index in q of the DoF driving this joint
    multiplier: float  # joint value = multiplier * q[dof] + offset
    offset: float
    mass: float = 0.0
    # mass * centre of mass (kg m), body frame
    first_moment: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # 3×3 rotational inertia about the body origin (kg m²)
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))

    @property
    def is_prismatic(self) -> bool:
        return self.type == "prismatic"


def _cross(a, b):
    return cs.cross(a, b)


def _skew(v):
    return cs.vertcat(
        cs.horzcat(0, -v[2], v[1]),
        cs.horzcat(v[2], 0, -v[0]),
        cs.horzcat(-v[1], v[0], 0),
    )


class RigidBodyDynamics:
    """Inverse dynamics, mass matrix, gravity/Coriolis torques and forward dynamics of a tree.

    Each quantity becomes one ``casadi.Function`` (built at first use, then
    reused), so repeated numeric calls do not rebuild expressions.
    """

    def __init__(self, tree: KinematicTree, actuated: List[str]):
        self.tree = tree
        self.actuated = list(actuated)
        self.ndof = len(self.actuated)
        self.bodies: List[_Body] = [None]  # type: ignore[list-item]  # index 0: the root, never moves (never read)
        self._functions: Dict[str, cs.Function] = {}
        self._lump(tree)

    # ------------------------------------------------------------------ structure

    def _lump(self, tree: KinematicTree) -> None:
        index = {name: i for i, name in enumerate(self.actuated)}
        # link -> (body index, body frame ← link frame)
        where: Dict[str, Tuple[int, np.ndarray]] = {tree.root: (0, np.eye(4))}
        for joint in tree.traversal_joints():
            b, T = where[joint.parent]
            if not joint.is_moving:
                where[joint.child] = (b, T @ joint.origin)
                continue
            if joint.mimic is None:
                dof, mult, off = index[joint.name], 1.0, 0.0
            else:
                dof, mult, off = index[joint.mimic.joint], joint.mimic.multiplier, joint.mimic.offset
            self.bodies.append(_Body(joint.name, joint.type, b, T @ joint.origin, np.asarray(joint.axis, float),
                                     dof, mult, off, 0.0, np.zeros(3), np.zeros((3, 3))))
            where[joint.child] = (len(self.bodies) - 1, np.eye(4))
        for link, inertial in tree.inertials.items():
            b, T = where[link]
            if b == 0 or inertial.mass == 0.0 and not np.any(inertial.inertia):
                continue  # the fixed base never moves, so its inertia has no effect
            body = self.bodies[b]
            R = T[:3, :3]
            c = R @ inertial.com + T[:3, 3]  # centre of mass, body frame
            Rc = R @ inertial.com_rotation
            I_com = Rc @ inertial.inertia @ Rc.T
            m = inertial.mass
            body.mass += m
            body.first_moment = body.first_moment + m * c
            body.inertia = body.inertia + I_com + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
        # G[k, i] = d(value of moving joint k)/d(q[i])
        self.G = np.zeros((len(self.bodies) - 1, self.ndof))
        for k, body in enumerate(self.bodies[1:]):
            self.G[k, body.dof] = body.multiplier

    def _placement(self, body: _Body, qj):
        """``(R, r)``: rotation and position of the body frame in its parent body's frame."""
        R0 = cs.DM(body.origin[:3, :3])
        p0 = cs.DM(body.origin[:3, 3])
        if body.is_prismatic:
            return R0, p0 + R0 @ cs.DM(body.axis) * qj
        return R0 @ _axis_rotation(body.axis, qj), p0

    def _joint_values(self, q, qd=None, qdd=None):
        out = []
        for body in self.bodies[1:]:
            m, i = body.multiplier, body.dof
            out.append((m * q[i] + body.offset,
                        None if qd is None else m * qd[i],
                        None if qdd is None else m * qdd[i]))
        return out

    # ----------------------------------------------------------------- algorithms

    def _rnea_expr(self, q: cs.SX, qd: Optional[cs.SX], qdd: Optional[cs.SX], g: Optional[cs.SX]) -> cs.SX:
        """RNEA as an SX expression; ``None`` arguments are structural zeros (smaller graphs)."""
        zero = cs.SX.zeros(3, 1)
        nb = len(self.bodies)
        w: List = [zero] * nb  # angular velocity, body frame
        v: List = [zero] * nb  # linear velocity of the body origin, body frame
        dw: List = [zero] * nb  # spatial acceleration, angular part
        dv: List = [-g if g is not None else zero] + [zero] * (nb - 1)  # gravity as a base acceleration
        n: List = [zero] * nb  # spatial force, moment about the body origin
        f: List = [zero] * nb  # spatial force, linear part
        placement: List[Any] = [None] * nb
        values = self._joint_values(q, qd, qdd)
        for k in range(1, nb):
            body = self.bodies[k]
            qj, qdj, qddj = values[k - 1]
            R, r = self._placement(body, qj)
            placement[k] = (R, r)
            E = R.T
            p = body.parent
            a = cs.DM(body.axis)
            wk = E @ w[p]
            vk = E @ (v[p] - _cross(r, w[p]))
            dwk = E @ dw[p]
            dvk = E @ (dv[p] - _cross(r, dw[p]))
            if qd is not None:
                s = a * qdj  # S qd of this joint
                if body.is_prismatic:
                    dvk = dvk + _cross(wk, s)  # v ×m (S qd), linear part; angular part is 0
                    vk = vk + s
                else:
                    dwk = dwk + _cross(wk, s)
                    dvk = dvk + _cross(vk, s)
                    wk = wk + s
            if qdd is not None:
                if body.is_prismatic:
                    dvk = dvk + a * qddj
                else:
                    dwk = dwk + a * qddj
            w[k], v[k], dw[k], dv[k] = wk, vk, dwk, dvk
            m, h, I = body.mass, cs.DM(body.first_moment), cs.DM(body.inertia)  # noqa: E741  (the inertia tensor)
            nk = I @ dwk + _cross(h, dvk)
            fk = m * dvk - _cross(h, dwk)
            if qd is not None:
                Iw = I @ wk + _cross(h, vk)  # momentum I v
                Il = m * vk - _cross(h, wk)
                nk = nk + _cross(wk, Iw) + _cross(vk, Il)
                fk = fk + _cross(wk, Il)
            n[k], f[k] = nk, fk
        tau = [None] * (nb - 1)
        for k in range(nb - 1, 0, -1):
            body = self.bodies[k]
            a = cs.DM(body.axis)
            tau[k - 1] = cs.dot(a, f[k] if body.is_prismatic else n[k])
            p = body.parent
            if p:
                R, r = placement[k]
                fp = R @ f[k]
                f[p] = f[p] + fp
                n[p] = n[p] + R @ n[k] + _cross(r, fp)
        if not tau:
            return cs.SX.zeros(self.ndof, 1)
        return cs.DM(self.G.T) @ cs.vertcat(*tau)

    def _crba_expr(self, q: cs.SX) -> cs.SX:
        """Composite-rigid-body mass matrix as an SX expression."""
        nb = len(self.bodies)
        if nb == 1:
            return cs.SX.zeros(self.ndof, self.ndof)
        values = self._joint_values(q)
        placement: List[Any] = [None] + [self._placement(self.bodies[k], values[k - 1][0]) for k in range(1, nb)]
        mc = [0.0] + [cs.SX(b.mass) for b in self.bodies[1:]]
        hc = [None] + [cs.SX(cs.DM(b.first_moment)) for b in self.bodies[1:]]
        Ic = [None] + [cs.SX(cs.DM(b.inertia)) for b in self.bodies[1:]]
        for k in range(nb - 1, 0, -1):
            p = self.bodies[k].parent
            if not p:
                continue
            R, r = placement[k]
            Rh = R @ hc[k]
            rx, Rhx = _skew(r), _skew(Rh)
            mc[p] = mc[p] + mc[k]
            hc[p] = hc[p] + Rh + mc[k] * r
            Ic[p] = Ic[p] + R @ Ic[k] @ R.T - Rhx @ rx - rx @ Rhx - mc[k] * (rx @ rx)
        Mj = cs.SX.zeros(nb - 1, nb - 1)
        for k in range(1, nb):
            body = self.bodies[k]
            a = cs.DM(body.axis)
            if body.is_prismatic:
                nF, fF = _cross(hc[k], a), mc[k] * a
            else:
                nF, fF = Ic[k] @ a, -_cross(hc[k], a)
            Mj[k - 1, k - 1] = cs.dot(a, fF if body.is_prismatic else nF)
            j = k
            while self.bodies[j].parent:
                R, r = placement[j]
                fF = R @ fF
                nF = R @ nF + _cross(r, fF)
                j = self.bodies[j].parent
                bj = self.bodies[j]
                value = cs.dot(cs.DM(bj.axis), fF if bj.is_prismatic else nF)
                Mj[k - 1, j - 1] = value
                Mj[j - 1, k - 1] = value
        G = cs.DM(self.G)
        return G.T @ Mj @ G

    # ------------------------------------------------------------------ functions

    def _function(self, name: str) -> cs.Function:
        f = self._functions.get(name)
        if f is not None:
            return f
        n = self.ndof
        q, qd, qdd, tau = (cs.SX.sym(s, n) for s in ("q", "qd", "qdd", "tau"))
        g = cs.SX.sym("g", 3)
        if name == "rnea":
            f = cs.Function("rnea", [q, qd, qdd, g], [self._rnea_expr(q, qd, qdd, g)],
                            ["q", "qd", "qdd", "gravity"], ["tau"])
        elif name == "mass_matrix":
            f = cs.Function("mass_matrix", [q], [self._crba_expr(q)], ["q"], ["M"])
        elif name == "gravity_torques":
            f = cs.Function("gravity_torques", [q, g], [self._rnea_expr(q, None, None, g)],
                            ["q", "gravity"], ["tau_g"])
        elif name == "coriolis_centrifugal_torques":
            f = cs.Function("coriolis_centrifugal_torques", [q, qd], [self._rnea_expr(q, qd, None, None)],
                            ["q", "qd"], ["tau_c"])
        elif name == "forward_dynamics":
            M = self._function("mass_matrix")(q)
            h = self._rnea_expr(q, qd, None, g)
            f = cs.Function("forward_dynamics", [q, qd, tau, g], [cs.solve(M, tau - h)],
                            ["q", "qd", "tau", "gravity"], ["qdd"])
        else:  # pragma: no cover - internal names only
            raise ValueError(f"unknown dynamics quantity {name!r}")
        self._functions[name] = f
        return f

    def function(self, name: str) -> cs.Function:
        """The cached ``casadi.Function`` of one quantity: ``"rnea"``, ``"mass_matrix"``,
        ``"gravity_torques"``, ``"coriolis_centrifugal_torques"`` or ``"forward_dynamics"``."""
        return self._function(name)

    # --------------------------------------------------------------------- calls

    def _vector(self, x, what: str):
        if not isinstance(x, (cs.DM, cs.SX, cs.MX)):
            x = cs.DM(np.asarray(x, dtype=float).reshape(-1, 1) if np.ndim(x) < 2 else np.asarray(x, float))
        if x.shape[0] != self.ndof:
            if x.shape == (1, self.ndof):
                return x.T
            raise ShapeError(f"{what}: expected {self.ndof} rows (one per actuated joint), got shape {x.shape}")
        return x

    _DEFAULT_GRAVITY_DM = cs.DM(DEFAULT_GRAVITY)  # reused: building a DM costs ~15 µs per call

    @classmethod
    def _gravity(cls, gravity):
        if gravity is None:
            return cls._DEFAULT_GRAVITY_DM
        g = gravity if isinstance(gravity, (cs.DM, cs.SX, cs.MX)) else cs.DM(np.asarray(gravity, float).reshape(-1))
        if g.numel() != 3:
            raise ShapeError(f"gravity must be a 3-vector (m/s², root frame), got shape {g.shape}")
        return cs.reshape(g, 3, 1)

    def _call(self, name: str, *args):
        f = self._function(name)
        cols = max(a.shape[1] for a in args)
        if cols > 1:
            f = f.map(cols)  # one evaluation per column; single-column arguments are broadcast
        return f(*args)

    def rnea(self, q: Array, qd: Array, qdd: Array, gravity: Optional[Array] = None) -> Array:
        """Inverse dynamics ``M(q) qdd + C(q, qd) qd + g(q)`` (ndof×1, N m / N)."""
        return self._call("rnea", self._vector(q, "q"), self._vector(qd, "qd"), self._vector(qdd, "qdd"),
                          self._gravity(gravity))

    def mass_matrix(self, q: Array) -> Array:
        """Joint-space mass matrix ``M(q)`` (ndof×ndof, symmetric positive definite)."""
        q = self._vector(q, "q")
        if q.shape[1] > 1:
            raise ShapeError(f"mass_matrix: q must be one configuration (ndof×1), got shape {q.shape}")
        return self._function("mass_matrix")(q)

    def gravity_torques(self, q: Array, gravity: Optional[Array] = None) -> Array:
        """Generalised gravity ``g(q)`` (ndof×1): the torques that hold the robot still."""
        return self._call("gravity_torques", self._vector(q, "q"), self._gravity(gravity))

    def coriolis_centrifugal_torques(self, q: Array, qd: Array) -> Array:
        """Coriolis and centrifugal torques ``C(q, qd) qd`` (ndof×1)."""
        return self._call("coriolis_centrifugal_torques", self._vector(q, "q"), self._vector(qd, "qd"))

    def forward_dynamics(self, q: Array, qd: Array, tau: Array, gravity: Optional[Array] = None) -> Array:
        """Joint accelerations ``qdd`` (ndof×1) solving ``M(q) qdd = tau − C(q, qd) qd − g(q)``."""
        return self._call("forward_dynamics", self._vector(q, "q"), self._vector(qd, "qd"),
                          self._vector(tau, "tau"), self._gravity(gravity))
