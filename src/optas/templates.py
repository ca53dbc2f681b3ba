"""Templates for planners and controllers: :class:`Manager` and its ROS variants.

A *manager* owns one solver. A subclass states the problem once in
:meth:`Manager.setup_solver` (returning the solver), feeds each solve in
:meth:`Manager.reset`, and says which part of the solution is the output in
:meth:`Manager.get_target`. The life cycle is::

    m = MyManager("config.yaml")      # loads the YAML, calls setup_solver() once
    m.reset(...)                      # parameters / initial seed for this solve
    m.solve()                         # m.solution, m.num_solves (and the duration)
    m.get_target()

:class:`ROSManager` connects a manager to ROS (subscribers that keep the
latest message per topic, a ``target`` publisher); :class:`ROSController`
steps at a fixed rate (``controller()`` = reset, solve, publish) and
:class:`ROSPlanner` plans on request and returns an interpolating function.
:mod:`optas.ros.host` runs either inside a ROS node and loads/unloads it
through services.

This module imports without ROS; ``rospy`` (or a ROS 2 node) is passed in by
the caller, and message classes are imported only when a ROS manager is made.
"""

from __future__ import annotations

import abc
import functools
import math
import os
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

import casadi as cs
import numpy as np

from .exceptions import OptasError

__all__ = ["Manager", "ROSManager", "ROSController", "ROSPlanner", "SolveFailedError", "MissingJointError",
           "load_config"]


class SolveFailedError(OptasError, RuntimeError):
    """The solver of a manager reported failure; its solution is not used as a target."""


class MissingJointError(OptasError, KeyError):
    """A joint the manager needs has not been received on its joint-state topic."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def load_config(filename: Optional[str]) -> Dict[str, Any]:
    """Read a YAML configuration file into a dict (``{}`` for ``None``, ``""`` or an empty file).

    Raises:
        FileNotFoundError: the file does not exist (the message gives the path).
        ValueError: the file is not valid YAML or its top level is not a mapping.
    """
    if not filename:
        return {}
    import yaml

    path = os.fspath(filename)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"manager configuration file not found: {path}")
    with open(path, "rb") as f:
        try:
            config = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise ValueError(f"{path}: not valid YAML: {e}") from None
    if config is None:
        return {}
    if not isinstance(config, dict):
        raise ValueError(f"{path}: the top level of a manager configuration must be a mapping, "
                         f"got {type(config).__name__}")
    return config


def _as_vector(target: Any, what: str = "target") -> np.ndarray:
    """A flat float array from a DM, NumPy array, list or number."""
    if isinstance(target, (cs.SX, cs.MX)):
        raise TypeError(f"{what} must be numeric, got a symbolic {type(target).__name__}")
    if isinstance(target, cs.DM):
        target = target.full()
    return np.asarray(target, dtype=float).flatten(order="F")


class Manager(abc.ABC):
    """Base class of a planner or controller that owns one solver.

    Args:
        config_filename: a YAML file whose mapping becomes :attr:`config`; ``None`` for no configuration.
        record_solver_perf: when true, :meth:`solve` records its wall-clock duration
            (see :meth:`get_solver_duration`).

    Attributes:
        config: the configuration dict (``{}`` without a file).
        solver: what :meth:`setup_solver` returned.
        solution: the dict of the last :meth:`solve` (``None`` before the first one).
        num_solves: how many times :meth:`solve` has run since the last :meth:`reset_manager`.
    """

    def __init__(self, config_filename: Optional[str] = None, record_solver_perf: bool = False):
        self.reset_manager()
        self.config_filename = config_filename
        self.record_solver_perf = bool(record_solver_perf)
        self.config: Dict[str, Any] = load_config(config_filename)
        self.solver = self.setup_solver()
        if self.solver is None:
            raise TypeError(f"{type(self).__name__}.setup_solver() must return the solver it set up")

    def reset_manager(self) -> None:
        """Forget previous solves: ``num_solves = 0``, no solution, no recorded duration."""
        self.num_solves = 0
        self.solver_duration: Optional[float] = None
        self.solution: Optional[Dict[str, cs.DM]] = None

    def solve(self) -> None:
        """Solve from the current parameters and seed; the result goes to :attr:`solution`."""
        if self.record_solver_perf:
            t0 = time.perf_counter()
            self.solution = self.solver.solve()
            self.solver_duration = time.perf_counter() - t0
        else:
            self.solution = self.solver.solve()
        self.num_solves += 1

    def did_solve(self) -> bool:
        """True when the last solve succeeded (as the solver reports it; true for solvers that do not say)."""
        if self.solution is None:
            return False
        check = getattr(self.solver, "did_solve", None)
        return bool(check()) if callable(check) else True

    def get_solver_duration(self) -> Optional[float]:
        """Seconds the last :meth:`solve` took (``None`` unless ``record_solver_perf`` is set)."""
        return self.solver_duration

    def is_first_solve(self) -> bool:
        """True until :meth:`solve` has been called once (since the last :meth:`reset_manager`)."""
        return self.num_solves == 0

    @abc.abstractmethod
    def setup_solver(self) -> Any:
        """State the problem, set up its solver once and return the solver."""

    @abc.abstractmethod
    def is_ready(self) -> bool:
        """True when the manager has what it needs to solve (e.g. a first robot state)."""

    @abc.abstractmethod
    def reset(self, *args, **kwargs) -> None:
        """Set the parameters and initial seed of the next solve."""

    @abc.abstractmethod
    def get_target(self) -> Any:
        """The part of :attr:`solution` that is the output (e.g. the next joint positions)."""


# --------------------------------------------------------------------------- ROS


def _nonfinite_fields(msg: Any, prefix: str = "", depth: int = 0) -> List[str]:
    """Names of the float fields (and float-array fields) of a ROS message that hold NaN or infinity."""
    bad: List[str] = []
    slots = getattr(msg, "__slots__", None)
    types = getattr(msg, "_slot_types", None)
    if not slots or not types or depth > 8:
        return bad
    for name, typ in zip(slots, types):
        value = getattr(msg, name, None)
        base = typ.split("[")[0]
        label = f"{prefix}{name}"
        if base in ("float32", "float64"):
            if "[" in typ:
                arr = np.asarray(value if value is not None else [], dtype=float)
                if arr.size and not np.all(np.isfinite(arr)):
                    bad.append(label)
            elif value is not None and not math.isfinite(value):
                bad.append(label)
        elif "[" in typ and value is not None and hasattr(value, "__len__") and value and \
                hasattr(value[0], "__slots__"):
            for i, item in enumerate(value):
                bad += _nonfinite_fields(item, f"{label}[{i}].", depth + 1)
        elif hasattr(value, "__slots__") and hasattr(value, "_slot_types"):
            bad += _nonfinite_fields(value, f"{label}.", depth + 1)
    return bad


class ROSManager(Manager):
    """A :class:`Manager` connected to ROS.

    Subscribers are declared in the class attribute :attr:`state_listener`
    (``{"joint_states": JointState}``); each keeps its latest *valid* message,
    read with :meth:`get_state`. A message with NaN or infinity in any float
    field is rejected, counted in :attr:`rejected_msgs` and logged. For
    ``sensor_msgs/JointState`` topics the manager also keeps the latest value
    of every joint *by name* (order and partial messages do not matter), read
    with :meth:`get_joint_positions`.

    Targets are published as ``std_msgs/Float64MultiArray`` on ``target``
    (relative to the node's namespace) by :meth:`publish_target`. A subclass
    that sets :attr:`joint_names` (the order of its target, usually in
    :meth:`setup_solver`) also gets each target published as a
    ``sensor_msgs/JointState`` command on :attr:`command_topic`, in the field
    :attr:`command_field` (``"position"``, ``"velocity"`` or ``"effort"``) —
    what :mod:`optas.ros.simulator` and most robot drivers take — and every
    ``JointState`` that lacks one of these joints is reported by joint name.

    Args:
        rosapi: for ROS 1 the ``rospy`` module; for ROS 2 the ``rclpy`` node.
        rosver: 1 or 2 (ROS 2 follows the same calls on the node; it is not exercised here).
        config_filename: YAML configuration, or ``None``.
        record_solver_perf: record the duration of each solve.
        target_topic: where :meth:`publish_target` publishes.
    """

    #: ``{topic name: message class}`` subscribed when the manager is made.
    state_listener: Dict[str, Any] = {}
    #: joint order of the target; ``None``: no JointState command is published.
    joint_names: Optional[List[str]] = None
    #: JointState field the target goes to.
    command_field: str = "position"
    #: topic of the JointState command.
    command_topic: str = "joint_commands"

    def __init__(self, rosapi: Any, rosver: int, config_filename: Optional[str], record_solver_perf: bool = False,
                 *, target_topic: str = "target"):
        if rosver not in (1, 2):
            raise ValueError(f"rosver must be 1 (rospy) or 2 (an rclpy node), got {rosver!r}")
        self.rosapi = rosapi
        self.rosver = rosver
        self._subscribers: List[Any] = []
        self._publishers: List[Any] = []
        self._lock = threading.Lock()
        self._log_times: Dict[str, float] = {}
        self.msgs: Dict[str, Any] = {}
        self.rejected_msgs: Dict[str, int] = {}
        self.joint_positions: Dict[str, Dict[str, float]] = {}
        self.joint_velocities: Dict[str, Dict[str, float]] = {}
        self.incomplete_msgs: Dict[str, int] = {}
        self.last_incomplete = ""
        super().__init__(config_filename=config_filename, record_solver_perf=record_solver_perf)
        from std_msgs.msg import Float64MultiArray

        self.Float64MultiArray = Float64MultiArray
        self.target_topic = target_topic
        self.target_pub = self.add_publisher(target_topic, Float64MultiArray)
        self._command_pub = None
        if self.joint_names:
            from sensor_msgs.msg import JointState

            if self.command_field not in ("position", "velocity", "effort"):
                raise ValueError(f"command_field must be 'position', 'velocity' or 'effort', "
                                 f"got {self.command_field!r}")
            self._JointState = JointState
            self._command_pub = self.add_publisher(self.command_topic, JointState)
        self.create_state_listener()

    # ---------------------------------------------------------------- logging

    def _log(self, level: str, text: str, throttle: Optional[float] = None, key: str = "") -> None:
        """Log through ROS; with ``throttle``, at most once per ``throttle`` seconds per ``key``."""
        if throttle:
            now = time.monotonic()
            last = self._log_times.get(key or text)
            if last is not None and now - last < throttle:
                return
            self._log_times[key or text] = now
        if self.rosver == 1:
            getattr(self.rosapi, f"log{level}")(text)
        else:
            logger = self.rosapi.get_logger()
            {"info": logger.info, "warn": logger.warning, "err": logger.error}[level](text)

    # ------------------------------------------------------- publish/subscribe

    def add_publisher(self, topic_name: str, msg_type: Any, queue_size: int = 10, **kwargs) -> Any:
        """Create a publisher that :meth:`close` unregisters."""
        if self.rosver == 1:
            pub = self.rosapi.Publisher(topic_name, msg_type, queue_size=queue_size, **kwargs)
        else:
            pub = self.rosapi.create_publisher(msg_type, topic_name, queue_size)
        self._publishers.append(pub)
        return pub

    def add_subscriber(self, topic_name: str, msg_type: Any) -> None:
        """Subscribe to ``topic_name``; its latest valid message is kept for :meth:`get_state`."""
        self.msgs[topic_name] = None
        self.rejected_msgs[topic_name] = 0
        callback = functools.partial(self._callback, topic_name=topic_name)
        if self.rosver == 1:
            sub = self.rosapi.Subscriber(topic_name, msg_type, callback, queue_size=10)
        else:
            sub = self.rosapi.create_subscription(msg_type, topic_name, callback, 10)
        self._subscribers.append(sub)

    def _callback(self, msg: Any, topic_name: str) -> None:
        bad = _nonfinite_fields(msg)
        if bad:
            with self._lock:
                self.rejected_msgs[topic_name] = self.rejected_msgs.get(topic_name, 0) + 1
                n = self.rejected_msgs[topic_name]
            self._log("warn", f"rejected a message on '{topic_name}' with NaN/inf in {', '.join(bad)} "
                              f"({n} rejected so far)", throttle=1.0, key=f"nan:{topic_name}")
            return
        with self._lock:
            self.msgs[topic_name] = msg
            if hasattr(msg, "name") and hasattr(msg, "position") and hasattr(msg, "velocity"):
                self._merge_joint_state(topic_name, msg)

    def _merge_joint_state(self, topic_name: str, msg: Any) -> None:
        pos = self.joint_positions.setdefault(topic_name, {})
        vel = self.joint_velocities.setdefault(topic_name, {})
        names = list(msg.name)
        if msg.position and len(msg.position) != len(names):
            self.rejected_msgs[topic_name] = self.rejected_msgs.get(topic_name, 0) + 1
            self._log("warn", f"rejected a JointState on '{topic_name}': {len(names)} names but "
                              f"{len(msg.position)} positions", throttle=1.0, key=f"len:{topic_name}")
            return
        for i, name in enumerate(names):
            if msg.position:
                pos[name] = float(msg.position[i])
            if len(msg.velocity) == len(names):
                vel[name] = float(msg.velocity[i])
        if self.joint_names:
            got = set(names) if msg.position else set()
            missing = [n for n in self.joint_names if n not in got]
            if missing:
                self.incomplete_msgs[topic_name] = self.incomplete_msgs.get(topic_name, 0) + 1
                never = [n for n in missing if n not in pos]
                self.last_incomplete = (f"JointState on '{topic_name}' lacks joint(s) "
                                        f"{', '.join(repr(m) for m in missing)}"
                                        + (f"; never received: {', '.join(repr(m) for m in never)}" if never
                                           else "; using their last received values"))
                self._log("warn", f"{self.last_incomplete} ({self.incomplete_msgs[topic_name]} such messages)",
                          throttle=1.0, key=f"missing:{topic_name}")

    def get_state(self, topic_name: str) -> Any:
        """The latest valid message on ``topic_name`` (``None`` before the first one)."""
        if topic_name not in self.msgs:
            raise KeyError(f"not subscribed to {topic_name!r}; subscribed topics: {sorted(self.msgs)}")
        return self.msgs[topic_name]

    def missing_joints(self, names: Sequence[str], topic_name: str = "joint_states") -> List[str]:
        """The joints of ``names`` never received on ``topic_name``."""
        with self._lock:
            have = self.joint_positions.get(topic_name, {})
            return [n for n in names if n not in have]

    def get_joint_positions(self, names: Sequence[str], topic_name: str = "joint_states") -> np.ndarray:
        """Latest positions of ``names`` (in that order) from the ``JointState`` messages on ``topic_name``.

        Raises:
            MissingJointError: some joint was never received; the message names them.
        """
        with self._lock:
            have = self.joint_positions.get(topic_name, {})
            missing = [n for n in names if n not in have]
            if missing:
                raise MissingJointError(f"no position received on '{topic_name}' for joint(s) "
                                        f"{', '.join(repr(m) for m in missing)}; received: {sorted(have)}")
            return np.array([have[n] for n in names], dtype=float)

    def is_ready(self) -> bool:
        """True once every topic of :attr:`state_listener` has delivered a valid message."""
        return all(m is not None for m in self.msgs.values())

    def publish_target(self, target: Any) -> None:
        """Publish ``target`` (DM, array or list) on the target topic (and as a JointState command).

        Raises:
            ValueError: the target holds NaN or infinity (nothing is published).
        """
        data = _as_vector(target)
        if not np.all(np.isfinite(data)):
            raise ValueError(f"target has non-finite entries at {np.flatnonzero(~np.isfinite(data)).tolist()}; "
                             "not published")
        names = self.joint_names or []  # set whenever there is a command publisher
        if self._command_pub is not None and data.size != len(names):
            raise ValueError(f"target has {data.size} entries but joint_names lists {len(names)}")
        self.target_pub.publish(self.Float64MultiArray(data=data.tolist()))
        if self._command_pub is not None:
            msg = self._JointState(name=list(names))
            if self.rosver == 1:
                msg.header.stamp = self.rosapi.Time.now()
            setattr(msg, self.command_field, data.tolist())
            self._command_pub.publish(msg)

    def create_state_listener(self) -> None:
        """Subscribe to every topic of :attr:`state_listener`."""
        for topic_name, msg_type in self.state_listener.items():
            if topic_name == "tf2":
                raise NotImplementedError("listening to frames from tf2 is not implemented")
            self.add_subscriber(topic_name, msg_type)

    def close(self) -> None:
        """Unregister every subscriber and publisher this manager made (idempotent)."""
        for handle in self._subscribers + self._publishers:
            try:
                if self.rosver == 1:
                    handle.unregister()
                else:
                    self.rosapi.destroy_subscription(handle) if handle in self._subscribers \
                        else self.rosapi.destroy_publisher(handle)
            except Exception:  # noqa: BLE001 - a node shutting down may already have dropped it
                pass
        self._subscribers, self._publishers = [], []


class ROSController(ROSManager):
    """A controller: each call (``controller()``) resets, solves and publishes the target.

    Args:
        rosapi: as for :class:`ROSManager`.
        rosver: as for :class:`ROSManager`.
        config_filename: as for :class:`ROSManager`.
        record_solver_perf: as for :class:`ROSManager`.
        hz: the rate (Hz) the controller is meant to run at; available as :attr:`hz` and
            :attr:`dt` in :meth:`setup_solver`.
        urdf_string: the robot description (e.g. the ``robot_description`` parameter), or ``None``.
    """

    def __init__(self, rosapi: Any, rosver: int, config_filename: Optional[str], hz: float,
                 urdf_string: Optional[str], record_solver_perf: bool = False, **kwargs):
        if not hz or hz <= 0:
            raise ValueError(f"hz must be a positive rate in Hz, got {hz!r}")
        self.urdf_string = urdf_string
        self.hz = float(hz)
        self.dt = 1.0 / self.hz
        super().__init__(rosapi, rosver, config_filename, record_solver_perf=record_solver_perf, **kwargs)

    def __call__(self) -> None:
        """One control step: :meth:`reset`, :meth:`solve`, then publish :meth:`get_target`.

        Raises:
            SolveFailedError: the solver reported failure; nothing is published.
        """
        self.reset()
        self.solve()
        if not self.did_solve():
            stats: dict = getattr(self.solver, "stats", lambda: {})() or {}
            status = stats.get("return_status", stats.get("status", "unknown status"))
            raise SolveFailedError(f"{type(self).__name__}: solve {self.num_solves} failed ({status}); "
                                   "target not published")
        self.publish_target(self.get_target())


class ROSPlanner(ROSManager):
    """A motion planner: :meth:`plan` resets, solves and returns the plan as a function of time.

    :meth:`get_target` returns the planned trajectory (one column per time
    step); :meth:`plan` interpolates it over :meth:`get_duration` seconds.
    """

    def __init__(self, rosapi: Any, rosver: int, config_filename: Optional[str], record_solver_perf: bool = False,
                 **kwargs):
        self.duration: Optional[float] = None
        super().__init__(rosapi, rosver, config_filename, record_solver_perf=record_solver_perf, **kwargs)

    def set_duration(self, duration: float) -> None:
        """Set the duration of the plan in seconds."""
        duration = float(duration)
        if not duration > 0:
            raise ValueError(f"plan duration must be positive, got {duration}")
        self.duration = duration

    def get_duration(self) -> Optional[float]:
        """Duration of the plan in seconds (``None`` until :meth:`set_duration`)."""
        return self.duration

    def plan(self, **interp_kwargs) -> Callable[[float], np.ndarray]:
        """Reset, solve and interpolate the target over ``[0, duration]``.

        Extra keyword arguments go to ``scipy.interpolate.interp1d`` (e.g. ``kind="cubic"``).

        Raises:
            ValueError: the duration is not set.
            SolveFailedError: the solver reported failure.
        """
        duration = self.get_duration()
        if duration is None:
            raise ValueError(f"{type(self).__name__}: call set_duration() (seconds) before plan()")
        self.reset()
        self.solve()
        if not self.did_solve():
            raise SolveFailedError(f"{type(self).__name__}: planning failed")
        plan: Callable[[float], np.ndarray] = self.solver.interpolate(self.get_target(), duration, **interp_kwargs)
        return plan
