"""The constraint rows of :meth:`optas.builder.OptimizationBuilder.add_collision_avoidance`.

One block per (link, obstacle) and per checked pair of links, one row per time step. A link against
an analytic obstacle, and a pair of links with few balls, are stated over every ball; a pair of
links with more ball pairs than slots, and a link against a point cloud, over slots filled at solve
time (:mod:`optas.collision.selected_pairs`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, List, NamedTuple, Optional, Sequence, Tuple

import casadi as cs

from .points import Points
from .selected_pairs import CLOUD_SLOTS, SLOT_SIZE, SLOTS, CloudSelection, SelfPairSelection, slot_row

if TYPE_CHECKING:
    from .robot_geometry import RobotGeometry


class Block(NamedTuple):
    """One constraint block: ``g`` (1×T, m) ≥ margin, about ``what`` (``"panda_hand to obstacle table"``)."""

    label: str
    g: cs.SX
    what: str


def _link_poses(geometry: "RobotGeometry", links: Sequence[str]) -> cs.Function:
    """``q → [R_1 p_1 R_2 p_2 ...]`` (3×4·L): the world poses of ``links``, one FK pass."""
    k = geometry.robot._kin()
    cols = [cs.horzcat(k.rotation[link], k.position[link]) for link in links]
    return cs.Function("link_poses", [k.q], [cs.horzcat(*cols) if cols else cs.SX(3, 0)])


def collision_blocks(geometry: "RobotGeometry", Q: cs.SX, obstacles: Sequence, margin: cs.SX,
                     links: Optional[Sequence[str]], self_collision: bool, prefix: str, robot_name: str,
                     new_parameter: Callable[[str, int, int], cs.SX]) -> Tuple[List[Block], list]:
    """The blocks, and the selections that fill their slots, for the robot's joint vectors ``Q``
    (ndof×T, one column per time step).

    Args:
        new_parameter: ``(label, rows, cols) → SX``: makes a parameter of the problem (the slots).
    """
    steps = Q.shape[1]
    chosen = geometry._check_links(links)
    analytic = [o for o in obstacles if not isinstance(o, Points)]
    clouds = [o for o in obstacles if isinstance(o, Points)]
    centers = [geometry.ball_centers(Q[:, t]) for t in range(steps)]
    blocks: List[Block] = []
    selections: list = []
    if analytic:
        D = cs.horzcat(*[geometry.distances(Q[:, t], analytic, chosen, centers=centers[t]) for t in range(steps)])
        for i, (link, name) in enumerate(geometry.distance_pairs(analytic, chosen)):
            blocks.append(Block(f"{prefix}/{link}/{name}", D[i, :], f"{link} to obstacle {name}"))
    pose_links = list(chosen)
    poses = _link_poses(geometry, pose_links)
    pose_cols = [poses(Q[:, t]) for t in range(steps)]

    def pose(t: int, link: str) -> Tuple[cs.SX, cs.SX]:
        i = pose_links.index(link)
        M = pose_cols[t]
        return M[:, 4 * i: 4 * i + 3], M[:, 4 * i + 3]

    for cloud in clouds:
        label = f"{prefix}/{cloud.name}/slots"
        slots = new_parameter(label, SLOT_SIZE * CLOUD_SLOTS, len(chosen) * steps)
        cloud_sel = CloudSelection(geometry, chosen, Q, margin, slots, label, cloud)
        rows = [[slot_row(pose(t, link), None, slots[:, t * len(chosen) + r], geometry.smoothing)
                 for t in range(steps)] for r, link in enumerate(chosen)]
        for r, link in enumerate(chosen):
            block = Block(f"{prefix}/{link}/{cloud.name}", cs.horzcat(*rows[r]), f"{link} to point cloud {cloud.name}")
            blocks.append(block)
            cloud_sel.block_labels.append(block.label)
        selections.append(cloud_sel)
    if self_collision:
        pairs = [p for p in geometry.self_pairs() if p[0] in chosen and p[1] in chosen]
        counts = {link: len(geometry.shapes[link].radii) for link in chosen}
        full = [p for p in pairs if counts[p[0]] * counts[p[1]] <= SLOTS]
        slotted = [p for p in pairs if counts[p[0]] * counts[p[1]] > SLOTS]
        self_prefix = prefix.replace("_collision", "_self_collision")
        if full:
            D = cs.horzcat(*[geometry.self_distances(Q[:, t], full, centers=centers[t]) for t in range(steps)])
            blocks += [Block(f"{self_prefix}/{a}/{b}", D[i, :], f"{a} to {b}") for i, (a, b) in enumerate(full)]
        if slotted:
            label = f"{self_prefix}/slots"
            slots = new_parameter(label, SLOT_SIZE * SLOTS, len(slotted) * steps)
            pair_sel = SelfPairSelection(geometry, slotted, Q, margin, slots, label, robot_name)
            for r, (a, b) in enumerate(slotted):
                g = cs.horzcat(*[slot_row(pose(t, a), pose(t, b), slots[:, t * len(slotted) + r], geometry.smoothing)
                                 for t in range(steps)])
                block = Block(f"{self_prefix}/{a}/{b}", g, f"{a} to {b}")
                blocks.append(block)
                pair_sel.block_labels.append(block.label)
            selections.append(pair_sel)
    return blocks, selections
