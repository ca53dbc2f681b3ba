"""Self-collision and point-cloud rows over a few ball pairs chosen at solve time (see
:mod:`optas.selected_rows`).

Two links of ``n`` and ``m`` balls are ``n·m`` ball pairs; a link against a cloud of 10,000 points is
``n·10⁴``. Each row here is instead the smooth minimum over :data:`SLOTS` *slots*, each a ball pair:
``‖(R_a s_a + p_a) − (R_b s_b + p_b)‖ − r``, with ``s_a``, ``s_b`` the balls' centres in their links'
frames (a cloud point's in the world frame) and ``r`` the sum of their radii — seven parameters per
slot. Before a solve the slots of every row and time step are filled with the pairs nearest at the
seed; after it every pair is checked, and a row whose nearest pair was left out is filled again at
that answer and solved again.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, List, Optional, Sequence, Tuple, cast

import casadi as cs
import numpy as np

from ..selected_rows import SelectedRows, Shortfall
from .distance_math import safe_norm, soft_min

if TYPE_CHECKING:
    from .points import Points
    from .robot_geometry import RobotGeometry

#: ball pairs per row and time step: on the LWR collision IK 2 solved the same targets as 4 in 0.83× the
#: time (the Jacobian of the rows 40k instead of 64k instructions); what they miss, the check after the
#: solve catches
SLOTS = 2
#: (ball, point) pairs per row and step against a point cloud: a cloud's nearest points move along a link
#: as the link moves, so a row keeps more of them than a pair of links does
CLOUD_SLOTS = 6
#: parameters per slot: a ball centre in its link's frame (3), the other's (3), their radii's sum
SLOT_SIZE = 7
#: where an empty slot's second ball goes (m): far from anything, so it never decides a row
_FAR = 1e3


def slot_row(pose_a: Tuple[cs.SX, cs.SX], pose_b: Optional[Tuple[cs.SX, cs.SX]], slots: cs.SX,
             smoothing: float) -> cs.SX:
    """The smooth minimum over a row's slots (``slots``: SLOT_SIZE·k × 1) of the signed ball-pair
    distances; ``pose_b`` ``None``: the second ball's centre is in the world frame (a cloud point)."""
    Ra, pa = pose_a
    terms = []
    for i in range(slots.numel() // SLOT_SIZE):
        s = slots[SLOT_SIZE * i: SLOT_SIZE * (i + 1)]
        ca = Ra @ s[0:3] + pa
        cb = s[3:6] if pose_b is None else pose_b[0] @ s[3:6] + pose_b[1]
        terms.append(safe_norm(ca - cb) - s[6])
    return soft_min(cs.vertcat(*terms), smoothing)


class _BallModel:
    """What the selections need of a :class:`~optas.collision.RobotGeometry` (picklable: arrays and a
    CasADi function)."""

    def __init__(self, geometry: "RobotGeometry"):
        self.links = list(geometry.links)
        self.local = np.vstack([b.centers for b in geometry.shapes.values()]) if self.links else np.zeros((0, 3))
        self.radii = geometry.ball_radii()
        self.offsets = np.asarray(geometry._offsets, dtype=np.int64)
        self.centers = geometry._centers_function  # q → 3×N

    def ball_range(self, link: str) -> np.ndarray:
        i = self.links.index(link)
        return np.arange(self.offsets[i], self.offsets[i + 1])


class _Rows(SelectedRows):
    """Common part: the robot's joint vectors per step from ``(x, p)``, the margin, the slot parameter."""

    _label: str  # the slot parameter's label (set by the subclasses)

    def __init__(self, balls: _BallModel, Q: cs.SX, margin: cs.SX, slot_param: cs.SX, names: List[str],
                 rows_per_step: int):
        self.balls = balls
        self.block_labels: List[str] = []  # the constraint block of each row (set by the builder)
        self._Q, self._margin, self._slot_param = Q, margin, slot_param
        self.names = names  # one per row (before "at step t")
        self.rows_per_step = rows_per_step
        self.steps = Q.shape[1]

    def bind(self, opt: Any) -> None:
        from ..buffered_function import BufferedFunction

        # every step's ball centres from (x, p) in one native call on preallocated arrays: the selection
        # runs before and after every solve, where a CasADi call from NumPy would cost 0.1–0.2 ms
        cols = [self.balls.centers(self._Q[:, t]) for t in range(self.steps)]
        self._centres_fn = BufferedFunction(cs.Function("selected_rows_centres", [opt.x, opt.p],
                                                        [cs.horzcat(*cols), self._margin]))
        slot = opt.layout.p_slot(self._label)
        self._start = slot.start
        # rows fixed by the measurement alone are not enforced (optas.bounds): not checked either
        offset, start = 0, {}
        for c in opt._rows:
            start[c.label] = offset
            offset += c.size
        measured = opt.measured_rows
        self._measured = np.zeros((self.steps, self.rows_per_step), dtype=bool)
        for r, label in enumerate(self.block_labels):
            if label in start:
                self._measured[:, r] = measured[start[label]: start[label] + self.steps]

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_centres_fn", None)  # native buffers: made again by bind() where the problem is rebuilt
        return state

    def _centres(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(T, N, 3) world centres of every ball at ``(x, p)`` (a view of the function's output buffer)."""
        f = self._centres_fn
        out = f(x, p)[0]
        return out.reshape(self.steps, -1, 3)  # CasADi's column-major 3×(N·T): ball after ball, step after step

    def _write(self, p: np.ndarray, a_local: np.ndarray, b: np.ndarray, rsum: np.ndarray) -> None:
        """Slots ``(T, rows, SLOTS)`` into ``p`` (the parameter is SLOT_SIZE·SLOTS × rows·T, column-major:
        column ``t·rows + row``)."""
        block = np.concatenate([a_local, b, rsum[..., None]], axis=-1)  # T × rows × SLOTS × 7
        p[self._start: self._start + block.size] = block.reshape(-1)

    def _shortfall(self, dmin: np.ndarray, p: np.ndarray, tol: float) -> Optional[Shortfall]:
        margin = float(self._centres_fn.outputs[1][0])  # evaluated with the centres, at these p
        gap = margin - dmin
        gap[self._measured] = -np.inf
        k = int(np.argmax(gap))
        t, r = divmod(k, self.rows_per_step)
        if not gap.flat[k] > tol * max(1.0, abs(float(dmin.flat[k]))):
            return None
        return Shortfall(float(gap.flat[k]), f"{self.names[r]} at step {t}: distance {float(dmin.flat[k]):.4g} m, "
                                             f"margin {margin:.4g} m (every ball pair checked)")


class SelfPairSelection(_Rows):
    """Rows between links of one robot over ball pairs chosen at solve time."""

    def __init__(self, geometry: "RobotGeometry", pairs: Sequence[Tuple[str, str]], Q: cs.SX, margin: cs.SX,
                 slot_param: cs.SX, label: str, robot_name: str):
        balls = _BallModel(geometry)
        super().__init__(balls, Q, margin, slot_param, [f"{a} to {b}" for a, b in pairs], len(pairs))
        self.what = f"self-collision of {robot_name!r}"
        self._label = label
        self.pairs = list(pairs)
        # every ball pair of every row, row after row (a row's pairs contiguous: segments)
        firsts, seconds, counts = [], [], []
        for a, b in pairs:
            ia, ib = balls.ball_range(a), balls.ball_range(b)
            firsts.append(np.repeat(ia, len(ib)))
            seconds.append(np.tile(ib, len(ia)))
            counts.append(len(ia) * len(ib))
        self._I, self._J = np.concatenate(firsts), np.concatenate(seconds)
        self._R = balls.radii[self._I] + balls.radii[self._J]
        self._starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self._counts = np.asarray(counts, dtype=np.int64)
        self._segment = np.repeat(np.arange(len(pairs)), counts)
        # the k-th nearest pair of a row is entry starts + min(k, count − 1) of its sorted segment
        self._pick = self._starts[:, None] + np.minimum(np.arange(SLOTS)[None, :], self._counts[:, None] - 1)

    def _distances(self, C: np.ndarray) -> np.ndarray:
        """(T, pairs) signed distances of every ball pair, row after row."""
        d = np.take(C, self._I, axis=1) - np.take(C, self._J, axis=1)
        return cast(np.ndarray, np.sqrt(np.einsum("tpk,tpk->tp", d, d)) - self._R)

    def prepare(self, state: Any, x: np.ndarray, p: np.ndarray) -> None:
        D = self._distances(self._centres(x, p))
        # sorted within each row's segment: one argsort of the distances offset by the row (they are
        # far below 1e6 m)
        order = np.argsort(D + 1e6 * self._segment[None, :], axis=1)
        near = np.take_along_axis(order, np.broadcast_to(self._pick.ravel(), (D.shape[0], self._pick.size)), axis=1)
        near = near.reshape(D.shape[0], len(self.pairs), SLOTS)  # T × rows × SLOTS ball-pair indexes
        local = self.balls.local
        self._write(p, local[self._I[near]], local[self._J[near]], self._R[near])

    def check(self, state: Any, x: np.ndarray, p: np.ndarray, tol: float) -> Optional[Shortfall]:
        D = self._distances(self._centres(x, p))
        return self._shortfall(np.minimum.reduceat(D, self._starts, axis=1), p, tol)


class CloudSelection(_Rows):
    """Rows between a robot's links and a point cloud, over (ball, point) pairs chosen at solve time.

    The cloud is an input of ``reset_parameters`` under the obstacle's name (any number of points,
    n×3 or 3×n, metres, world frame); without it, the points the obstacle was made with.
    """

    def __init__(self, geometry: "RobotGeometry", links: Sequence[str], Q: cs.SX, margin: cs.SX, slot_param: cs.SX,
                 label: str, obstacle: "Points"):
        balls = _BallModel(geometry)
        super().__init__(balls, Q, margin, slot_param, [f"{link} to point cloud {obstacle.name}" for link in links],
                         len(links))
        self.what = f"point cloud {obstacle.name!r}"
        self.slots = CLOUD_SLOTS
        self._label = label
        self.name = obstacle.name
        self.point_radius = float(obstacle.radius)
        self.default_points = obstacle.points
        self.links = list(links)
        ranges = [balls.ball_range(link) for link in links]
        self._balls = np.concatenate(ranges)
        self._row_of_ball = np.repeat(np.arange(len(links)), [len(r) for r in ranges])
        M = max(len(r) for r in ranges)
        self._B = np.zeros((len(links), M), dtype=np.int64)  # balls of each row, padded
        self._pad = np.ones((len(links), M), dtype=bool)
        for r, idx in enumerate(ranges):
            self._B[r, :len(idx)], self._pad[r, :len(idx)] = idx, False

    def input_labels(self) -> List[str]:
        return [self.name]

    def new_state(self) -> dict:
        state: dict = {}
        self.reset_inputs(state)
        return state

    def reset_inputs(self, state: dict) -> None:
        if state.get("points") is not self.default_points:
            self._take(state, self.default_points)

    def set_input(self, state: dict, label: str, value: Any) -> None:
        from .points import as_points

        points = as_points(value, f"point cloud {self.name!r}")
        old = state.get("points")
        if old is not None and old.shape == points.shape and np.array_equal(old, points):
            return  # the same cloud again: keep its tree
        self._take(state, points)

    @staticmethod
    def _take(state: dict, points: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        state["points"] = points
        # a sensor's points lie on surfaces: SciPy's default tree (median splits, boxes shrunk to the
        # data) took 6.8 ms for the 65 ball centres' 6 nearest of 10,000 points on a wall and a box,
        # this one 0.26 ms (and 1 ms to build instead of 10); on a uniform cloud both take 0.2 ms
        state["tree"] = cKDTree(points, balanced_tree=False, compact_nodes=False) if len(points) else None

    def _near(self, state: dict, C: np.ndarray, k: int) -> Tuple[np.ndarray, np.ndarray]:
        """Distances ``(T, balls, k)`` (centre to point, minus both radii) and point indexes of the ``k``
        points nearest each ball centre of these rows."""
        centres = C[:, self._balls].reshape(-1, 3)
        tree = state["tree"]
        k = min(k, len(state["points"]))
        d, idx = tree.query(centres, k=k)
        d = np.asarray(d).reshape(C.shape[0], len(self._balls), k)
        idx = np.asarray(idx).reshape(C.shape[0], len(self._balls), k)
        return d - self.balls.radii[self._balls][None, :, None] - self.point_radius, idx

    def prepare(self, state: dict, x: np.ndarray, p: np.ndarray) -> None:
        T, n = self.steps, len(self.links)
        local = self.balls.local
        if state.get("tree") is None:  # no points: every slot a far point
            a = np.broadcast_to(local[self._B[:, 0]][None, :, None, :], (T, n, self.slots, 3))
            self._write(p, a, np.full((T, n, self.slots, 3), _FAR), np.zeros((T, n, self.slots)))
            return
        C = self._centres(x, p)
        d, idx = self._near(state, C, self.slots)
        k = d.shape[2]
        # per row: its balls × k candidates, padded; the self.slots nearest
        ball_pos = np.full(self._B.shape, -1)
        for r in range(n):
            ball_pos[r, ~self._pad[r]] = np.flatnonzero(self._row_of_ball == r)
        cand_d = np.where(self._pad[None, :, :, None], np.inf, d[:, np.maximum(ball_pos, 0)])  # T × n × M × k
        flat = cand_d.reshape(T, n, -1)
        m = min(self.slots, flat.shape[2])
        pick = np.argpartition(flat, m - 1, axis=2)[..., :m]
        if m < self.slots:
            pick = np.concatenate([pick, np.repeat(pick[..., :1], self.slots - m, axis=2)], axis=2)
        which_ball, which_k = np.divmod(pick, k)
        rows = np.arange(n)[None, :, None]
        ball = self._B[rows, which_ball]
        pos = np.maximum(ball_pos[rows, which_ball], 0)
        t_idx = np.arange(T)[:, None, None]
        point = state["points"][idx[t_idx, pos, which_k]]
        rsum = self.balls.radii[ball] + self.point_radius
        self._write(p, local[ball], point, rsum)

    def check(self, state: dict, x: np.ndarray, p: np.ndarray, tol: float) -> Optional[Shortfall]:
        if state.get("tree") is None:
            return None
        C = self._centres(x, p)
        d, _ = self._near(state, C, 1)
        dmin = np.stack([d[:, self._row_of_ball == r, 0].min(axis=1) for r in range(len(self.links))], axis=1)
        return self._shortfall(dmin, p, tol)
