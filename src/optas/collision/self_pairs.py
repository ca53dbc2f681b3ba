"""Which pairs of a robot's links are checked against each other, filtered as MoveIt's setup assistant does.

A pair is left out, with its reason, when

* ``"adjacent"``: the links are joined by a joint;
* ``"rigid"``: nothing moves between them (a chain of fixed joints): no decision can change their
  distance;
* ``"always"``: their balls touch in more than ``always_fraction`` (95 %) of random
  configurations within the joint limits, as the KUKA LWR's links 5 and 7 do;
* ``"srdf"``: an SRDF's ``<disable_collisions link1=... link2=...>`` names it;
* ``"user"``: the caller names it.
"""

from __future__ import annotations

import itertools
import os
import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING, Dict, Iterable, List, Optional, Sequence, Set, Tuple

import numpy as np

from ..exceptions import URDFError, unknown_name

if TYPE_CHECKING:
    from ..models.kinematic_tree import KinematicTree

Pair = Tuple[str, str]


def pair(a: str, b: str) -> Pair:
    """The pair in a fixed order (sorted), so ``(a, b)`` and ``(b, a)`` are one key."""
    return (a, b) if a <= b else (b, a)


def srdf_disabled_pairs(srdf: str, links: Sequence[str]) -> List[Pair]:
    """The ``<disable_collisions>`` pairs of an SRDF (a file path or the XML itself).

    Raises:
        URDFError: malformed XML, or an entry without both link names.
        UnknownNameError: a link that the robot does not have (with the closest names).
    """
    text, source = srdf, "<srdf string>"
    if "<" not in srdf:
        if not os.path.isfile(srdf):
            raise FileNotFoundError(f"SRDF file not found: {os.path.abspath(srdf)}")
        source = srdf
        with open(srdf, encoding="utf-8") as f:
            text = f.read()
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise URDFError(f"{source}: malformed SRDF XML: {e}") from None
    out = []
    valid = set(links)
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise URDFError(f"{source}: <disable_collisions> needs link1 and link2, got {el.attrib}")
        for name in (a, b):
            if name not in valid:
                raise unknown_name(f"link (in {source})", name, links)
        out.append(pair(a, b))
    return out


def adjacent_pairs(tree: "KinematicTree", with_geometry: Set[str]) -> Set[Pair]:
    """Pairs of links with geometry joined by one joint (parent and child)."""
    return {pair(j.parent, j.child) for j in tree.joints.values()
            if j.parent in with_geometry and j.child in with_geometry}


def rigid_groups(tree: "KinematicTree") -> Dict[str, int]:
    """link → the index of its rigid group (links joined by fixed joints only)."""
    group = {link: i for i, link in enumerate(tree.link_names)}

    def find(x: str) -> int:
        return group[x]

    changed = True
    while changed:
        changed = False
        for j in tree.joints.values():
            if j.type == "fixed":
                a, b = find(j.parent), find(j.child)
                if a != b:
                    lo, hi = min(a, b), max(a, b)
                    for k, v in group.items():
                        if v == hi:
                            group[k] = lo
                    changed = True
    return group


def always_touching(min_distance: np.ndarray, pairs: Sequence[Pair], fraction: float) -> Set[Pair]:
    """Pairs whose sampled distances (samples × pairs, m) are ≤ 0 in more than ``fraction`` of samples."""
    if not len(pairs):
        return set()
    touching = (np.asarray(min_distance) <= 0.0).mean(axis=0)
    return {p for p, f in zip(pairs, touching) if f > fraction}


def all_pairs(links: Iterable[str]) -> List[Pair]:
    """Every unordered pair of distinct links, sorted."""
    return [pair(a, b) for a, b in itertools.combinations(sorted(set(links)), 2)]


def check_pairs(pairs: Optional[Iterable[Sequence[str]]], links: Sequence[str], what: str) -> List[Pair]:
    """User-given link pairs, each checked to name two links that have geometry."""
    out = []
    for p in pairs or ():
        if len(p) != 2:
            raise ValueError(f"{what}: a pair has two link names, got {p!r}")
        for name in p:
            if name not in links:
                raise unknown_name(f"link with collision geometry ({what})", name, links)
        out.append(pair(p[0], p[1]))
    return out
