"""Plan files: a solved joint trajectory with its obstacles and target paths.

A plan is stored as ``.npz`` (NumPy) or ``.json`` with these keys:

``format``       ``"optas-plan-1"``
``joint_names``  the ``ndof`` actuated joint names, the row order of ``Q``
``t``            ``N`` times in seconds, increasing
``Q``            ``ndof×N`` joint positions (rad or m), one column per time
``obstacles``    optional ``K×4`` spheres ``[x, y, z, radius]`` in the robot's root frame (m)
``paths``        optional named target paths, each ``3×M`` points (m, root frame);
                 in ``.npz`` stored as ``path_names`` plus ``path_0``, ``path_1``, ...
``urdf``         optional path of the robot description the plan was made for

Only NumPy is needed here, so ``import optas.visualize`` stays light.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional

import numpy as np

FORMAT = "optas-plan-1"


def _array(x, what: str) -> np.ndarray:
    try:
        return np.array(x, dtype=float)  # casadi.DM converts through __array__
    except Exception as e:
        raise TypeError(f"{what} must be array-like (list, NumPy array or casadi.DM), "
                        f"got {type(x).__name__}: {e}") from None


def normalize_obstacles(obstacles) -> np.ndarray:
    """Spheres as a ``K×4`` array ``[x, y, z, radius]`` (m).

    Accepts ``None``, a ``K×4`` array, or a list of ``(position, radius)`` pairs or of
    dicts with ``position`` and ``radius``.
    """
    if obstacles is None:
        return np.zeros((0, 4))
    if isinstance(obstacles, np.ndarray) or hasattr(obstacles, "__array__"):
        a = _array(obstacles, "obstacles")
        if a.size % 4 or (a.ndim == 2 and a.shape[1] != 4):
            raise ValueError(f"obstacles as an array must be K×4 [x, y, z, radius], got shape {a.shape}")
        a = a.reshape(-1, 4)
    else:
        rows = []
        for i, ob in enumerate(obstacles):
            if isinstance(ob, Mapping):
                if "position" not in ob or "radius" not in ob:
                    raise ValueError(f"obstacle {i}: a dict needs 'position' and 'radius', got keys {sorted(ob)}")
                p, r = ob["position"], ob["radius"]
            else:
                try:
                    row = np.asarray(ob, dtype=float).ravel()
                except (TypeError, ValueError):
                    row = None  # a ragged (position, radius) pair
                if row is not None and row.size == 4:
                    p, r = row[:3], row[3]
                else:
                    try:
                        p, r = ob
                    except (TypeError, ValueError):
                        raise ValueError(
                            f"obstacle {i}: expected (position, radius), a dict or [x, y, z, r], got {ob!r}") from None
            p = _array(p, f"obstacle {i} position").ravel()
            if p.size != 3:
                raise ValueError(f"obstacle {i}: position needs 3 entries (x, y, z in m), got {p.size}")
            rows.append([*p, float(np.asarray(r, dtype=float).ravel()[0])])
        a = np.array(rows, dtype=float).reshape(-1, 4)
    if np.any(a[:, 3] <= 0):
        raise ValueError(f"obstacle radii must be positive, got {a[:, 3].tolist()}")
    return a


def normalize_paths(paths) -> Dict[str, np.ndarray]:
    """Named target paths as ``{name: 3×M}`` (m). A single array is named ``"path"``."""
    if paths is None:
        return {}
    if not isinstance(paths, Mapping):
        if isinstance(paths, (list, tuple)) and paths and np.ndim(paths[0]) == 2:
            paths = {f"path_{i}": p for i, p in enumerate(paths)}
        else:
            paths = {"path": paths}
    out = {}
    for name, p in paths.items():
        a = _array(p, f"path {name!r}")
        if a.ndim == 1 and a.size == 3:
            a = a.reshape(3, 1)
        if a.ndim != 2 or 3 not in a.shape:
            raise ValueError(f"path {name!r} must be 3×M points (m), got shape {a.shape}")
        out[str(name)] = a if a.shape[0] == 3 else a.T
    return out


@dataclass
class Plan:
    """A joint trajectory ``Q`` (``ndof×N``) at times ``t`` (s) with the scene it was planned in."""

    joint_names: List[str]
    t: np.ndarray
    Q: np.ndarray
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    paths: Dict[str, np.ndarray] = field(default_factory=dict)
    urdf: Optional[str] = None

    def __post_init__(self):
        self.joint_names = [str(j) for j in self.joint_names]
        self.Q = _array(self.Q, "Q")
        if self.Q.ndim == 1:
            self.Q = self.Q.reshape(-1, 1)
        self.t = _array(self.t, "t").ravel()
        n = len(self.joint_names)
        if self.Q.shape[0] != n:
            raise ValueError(
                f"Q must be ndof×N with ndof={n} rows (one per joint name), got shape {self.Q.shape}"
                + (" — transpose it" if self.Q.shape[1] == n else "")
            )
        if self.t.size != self.Q.shape[1]:
            raise ValueError(f"t has {self.t.size} times but Q has {self.Q.shape[1]} columns")
        if self.t.size > 1 and np.any(np.diff(self.t) <= 0):
            raise ValueError("t must be strictly increasing (seconds)")
        self.obstacles = normalize_obstacles(self.obstacles)
        self.paths = normalize_paths(self.paths)

    @property
    def duration(self) -> float:
        """Length of the plan in seconds."""
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    def Q_for(self, robot) -> np.ndarray:
        """``Q`` with rows in the order of ``robot.actuated_joint_names``.

        A plan joint the robot does not have is an error; a robot joint the plan lacks
        is held at 0 with a warning.
        """
        from ..exceptions import unknown_name

        names = robot.actuated_joint_names
        for j in self.joint_names:
            if j not in names:
                raise unknown_name("plan joint (not an actuated joint of the robot)", j, names)
        out = np.zeros((len(names), self.Q.shape[1]))
        missing = []
        for i, j in enumerate(names):
            if j in self.joint_names:
                out[i] = self.Q[self.joint_names.index(j)]
            else:
                missing.append(j)
        if missing:
            warnings.warn(f"plan has no values for joints {missing}; they are held at 0", stacklevel=2)
        return out

    def q_at(self, robot, time: float) -> np.ndarray:
        """Joint positions at ``time`` (s), linearly interpolated, in the robot's order."""
        Q = self.Q_for(robot)
        if self.t.size == 1:
            return Q[:, 0]
        return np.array([np.interp(time, self.t, row) for row in Q])


def make_plan(robot_or_joint_names, Q, t=None, duration: Optional[float] = None, obstacles=None,
              paths=None, urdf: Optional[str] = None) -> Plan:
    """A :class:`Plan` from a solver's ``Q`` (``ndof×N``; list, NumPy or ``casadi.DM``).

    ``t`` defaults to ``N`` evenly spaced times over ``duration`` seconds (default 5 s).
    """
    if isinstance(robot_or_joint_names, (list, tuple)):
        names = list(robot_or_joint_names)
    else:
        names = robot_or_joint_names.actuated_joint_names
        if (urdf is None and getattr(robot_or_joint_names, "_source", None)
                and os.path.isfile(str(robot_or_joint_names._source))):
            urdf = os.path.abspath(str(robot_or_joint_names._source))
    Qa = _array(Q, "Q")
    if Qa.ndim == 1:
        Qa = Qa.reshape(-1, 1)
    if Qa.shape[0] != len(names) and Qa.ndim == 2 and Qa.shape[1] == len(names):
        raise ValueError(f"Q must be ndof×N (ndof={len(names)} rows), got shape {Qa.shape} — transpose it")
    if t is None:
        n = Qa.shape[1]
        t = np.linspace(0.0, 5.0 if duration is None else float(duration), n) if n > 1 else np.zeros(1)
    return Plan(names, t, Qa, obstacles, paths, urdf)


def save_plan(filename: str, robot_or_joint_names, Q, t=None, duration: Optional[float] = None,
              obstacles=None, paths=None, urdf: Optional[str] = None) -> str:
    """Write a plan file (``.npz`` or ``.json``, by extension) and return its path.

    Args:
        filename: output path; ``.npz`` is added when it has neither extension.
        robot_or_joint_names: a :class:`~optas.models.RobotModel` or the joint names (rows of ``Q``).
        Q: ``ndof×N`` joint positions, e.g. ``solver.solve()[f"{robot.name}/q"]``.
        t: ``N`` times (s); default ``N`` evenly spaced over ``duration`` (default 5 s).
        obstacles: spheres, see :func:`normalize_obstacles`.
        paths: target paths ``{name: 3×M}`` (m).
    """
    plan = make_plan(robot_or_joint_names, Q, t, duration, obstacles, paths, urdf)
    return write_plan(filename, plan)


def write_plan(filename: str, plan: Plan) -> str:
    """Write ``plan`` to ``filename`` (``.npz`` or ``.json``) and return the path."""
    if not filename.lower().endswith((".npz", ".json")):
        filename += ".npz"
    if filename.lower().endswith(".json"):
        data = {
            "format": FORMAT,
            "joint_names": plan.joint_names,
            "t": plan.t.tolist(),
            "Q": plan.Q.tolist(),
            "obstacles": plan.obstacles.tolist(),
            "paths": {k: v.tolist() for k, v in plan.paths.items()},
        }
        if plan.urdf:
            data["urdf"] = plan.urdf
        with open(filename, "w", encoding="utf-8") as f:
            json.dump(data, f)
    else:
        arrays = {
            "format": np.array(FORMAT),
            "joint_names": np.array(plan.joint_names, dtype=str),
            "t": plan.t,
            "Q": plan.Q,
            "obstacles": plan.obstacles,
            "path_names": np.array(list(plan.paths), dtype=str),
        }
        for i, p in enumerate(plan.paths.values()):
            arrays[f"path_{i}"] = p
        if plan.urdf:
            arrays["urdf"] = np.array(plan.urdf)
        np.savez(filename, **arrays)  # type: ignore[arg-type]  # mypy checks **arrays against allow_pickle
    return filename


def load_plan(filename: str) -> Plan:
    """Read a plan file written by :func:`save_plan` (or by hand in the same format)."""
    if not os.path.isfile(filename):
        raise FileNotFoundError(f"plan file {filename!r} does not exist")
    try:
        if filename.lower().endswith(".json"):
            with open(filename, encoding="utf-8") as f:
                d = json.load(f)
            paths = d.get("paths") or {}
            urdf = d.get("urdf")
        else:
            with np.load(filename, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
            names = [str(n) for n in d.get("path_names", np.array([], dtype=str)).tolist()]
            paths = {n: d[f"path_{i}"] for i, n in enumerate(names)}
            urdf = str(d["urdf"]) if "urdf" in d else None
        missing = [k for k in ("joint_names", "Q") if k not in d]
        if missing:
            raise ValueError(f"missing keys {missing}")
        fmt = str(d.get("format", FORMAT))
        if fmt != FORMAT:
            raise ValueError(f"unknown format {fmt!r} (expected {FORMAT!r})")
        names = [str(n) for n in np.atleast_1d(np.asarray(d["joint_names"])).tolist()]
        Q = np.asarray(d["Q"], dtype=float)
        t = d.get("t")
        if t is None:
            t = np.linspace(0.0, 5.0, Q.shape[-1]) if Q.ndim == 2 and Q.shape[-1] > 1 else np.zeros(1)
        obstacles = d.get("obstacles")
        return Plan(names, t, Q, obstacles if obstacles is not None and np.size(obstacles) else np.zeros((0, 4)),
                    paths, urdf)
    except (ValueError, KeyError, TypeError, OSError) as e:
        raise ValueError(f"plan file {filename!r} is not a valid optas plan: {e}") from None
