"""A ROS node that hosts one optas controller or planner and loads/unloads it at run time.

``python -m optas.ros.host [--name optas_host] [--hz 50] [--allow MODULE[:Class]]... [--allow-dir DIR]...
[ROS remappings]``

Services (relative to the node, e.g. ``/optas_host/load``):

- ``~load`` (``optas/LoadManager``: ``module``, ``config``, ``hz`` →
  ``success``, ``message``): import the module, make the
  :class:`~optas.templates.ROSController` or :class:`~optas.templates.ROSPlanner`
  subclass it names (with the YAML config) and start it. A manager already
  loaded is unloaded first. ``module`` is ``package.module:Class``,
  ``package.module.Class`` or ``path/to/file.py:Class``.
- ``~unload`` (``std_srvs/Trigger``): stop and drop the manager.
- ``~plan`` (``std_srvs/Trigger``): a planner plans now and then streams its
  interpolated trajectory with ``publish_target`` at ``hz`` until its duration
  has passed.

Only what the operator allowed is loaded (:mod:`optas.ros.allowlist`): ROS 1
has no authentication, so anyone who reaches the master can call ``~load``.
The list is set at start-up — ``--allow`` (module, ``module:Class`` or
``file.py[:Class]``), ``--allow-dir`` (``.py`` files and configuration files
below it), the ``~allowed`` and ``~allowed_dirs`` parameters, what
``--manager``/``--config`` name, and the examples of :mod:`optas.ros` unless
``--no-examples`` — and a request outside it is refused before anything is
imported or executed; the current manager keeps running. A request's
``config`` must lie in an allowed directory and is read within bounds
(:mod:`optas.ros.limits`: size, nesting, expanded aliases, plain YAML); its
``hz`` must be in (0, 1000]. Messages on the topics a hosted manager
subscribes to through the ``rosapi`` the host gives it (its
``state_listener``, ``add_subscriber``) are dropped when an array or string
in them is absurdly long (``--max-msg-array``, ``--max-msg-bytes``) and
counted with the NaN ones.

A controller runs at ``hz`` (the request's, else the config's ``hz``, else
``~hz``): each cycle waits until :meth:`is_ready`, then calls the controller
(``reset`` → ``solve`` → ``publish_target``). A cycle that raises or whose
solve fails is logged (with the traceback the first time), counted, and the
node carries on; the target of a failed solve is not published.

``~status`` (``std_msgs/String``, JSON, latched, about 1 Hz and on every
change) gives the manager, its kind, the target and achieved rates, cycles,
failures and the last error, messages the manager rejected (``rejected_msgs``,
of which ``oversize_msgs`` for their size), the requests refused
(``refused``, ``last_refused``) and the allowlist (``allowed``).

Private parameters: ``~hz`` (default 50), ``~manager`` and ``~config`` (load
this manager at start-up), ``~allowed`` and ``~allowed_dirs`` (lists, or
comma-separated strings). All are read once at start-up: anyone on the graph
can set parameters, so later changes are ignored. The robot description
given to controllers is the ``robot_description`` parameter (searched up from
the node's namespace). Ctrl-C (SIGINT) unloads and stops cleanly.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import inspect
import json
import os
import sys
import threading
import time
import traceback
from typing import Any, Dict, List, Optional, Tuple, Type

from ..exceptions import InputLimitError, NotAllowedError
from ._common import import_rospy, load_manager_srv, wait_for_master
from .allowlist import (
    EXAMPLE_MODULES,
    HOW_TO_EXTEND,
    Allowlist,
    Target,
    check_file_location,
    check_module_location,
    split_entries,
)
from .limits import BoundedROS, Limits, read_config


def resolve_manager_class(spec: str, allowlist: Allowlist) -> Type:
    """The class named by ``spec`` (see the module docstring), if ``allowlist`` admits it.

    ``spec`` is checked against ``allowlist`` before anything is imported or
    executed; user modules are re-imported on every call.

    Raises:
        NotAllowedError: the list does not admit ``spec`` (nothing was imported), or the
            class it found is not one the list names.
        ValueError: ``spec`` is neither a module name nor a path.
        ImportError, AttributeError, TypeError: with a message saying what was not found.
    """
    targets = allowlist.admit(spec)
    for i, target in enumerate(targets):
        try:
            module = _load_module(target)
        except ModuleNotFoundError as e:
            if i + 1 < len(targets) and e.name == target.module:
                continue  # ``pkg.mod.Class``: not a module, so try it as class Class of pkg.mod
            raise
        cls = _pick_class(module, target)
        if not allowlist.class_allowed(target, cls.__name__):
            raise NotAllowedError(f"{spec!r} is not allowed: {cls.__name__} is not a class the list names. "
                                  f"Allowed here: {allowlist.describe()}. {HOW_TO_EXTEND}")
        return cls
    raise AssertionError("unreachable: admit() returns at least one target")


def _load_module(target: Target):
    if target.is_file:
        check_file_location(target.path)
        if not os.path.isfile(target.path):
            raise ImportError(f"no such file: {target.path}")
        mod_name = f"optas_user_{os.path.splitext(os.path.basename(target.path))[0]}"
        spec_obj = importlib.util.spec_from_file_location(mod_name, target.path)
        if spec_obj is None or spec_obj.loader is None:
            raise ImportError(f"cannot load {target.path!r} as a Python module")
        module = importlib.util.module_from_spec(spec_obj)
        sys.modules[mod_name] = module
        spec_obj.loader.exec_module(module)
        return module
    check_module_location(target.module)
    return _import_fresh(target.module)


def _pick_class(module, target: Target) -> Type:
    from ..templates import ROSController, ROSPlanner

    name = target.label()
    if target.class_name is None:
        found = [obj for _, obj in inspect.getmembers(module, inspect.isclass)
                 if issubclass(obj, (ROSController, ROSPlanner)) and obj.__module__ == module.__name__
                 and not inspect.isabstract(obj)]
        if len(found) != 1:
            raise TypeError(f"{name} defines {len(found)} ROSController/ROSPlanner subclasses "
                            f"({[c.__name__ for c in found]}); name one as {name}:ClassName")
        return found[0]
    cls = getattr(module, target.class_name, None)
    if cls is None:
        raise AttributeError(f"{target.path or 'module ' + repr(target.module)} has no attribute "
                             f"{target.class_name!r}")
    if not (inspect.isclass(cls) and issubclass(cls, (ROSController, ROSPlanner))):
        raise TypeError(f"{name} is not a subclass of optas.templates.ROSController or ROSPlanner "
                        "(a plain Manager has no ROS inputs or outputs to host)")
    return cls


def _import_fresh(module_name: str):
    module = sys.modules.get(module_name)
    if module is not None and not module_name.startswith("optas."):
        return importlib.reload(module)
    return importlib.import_module(module_name)


class HostNode:
    """Hosts at most one manager; see the module docstring."""

    def __init__(self, default_hz: float = 50.0, allowlist: Optional[Allowlist] = None,
                 limits: Limits = Limits()):
        self.rospy = rospy = import_rospy()
        self.allowlist = allowlist if allowlist is not None else Allowlist()
        self.limits = limits
        # what hosted managers get as rospy: their subscribers drop oversize messages
        self.rosapi = BoundedROS(rospy, limits, self._on_oversize)
        self.refused = 0
        self.last_refused = ""
        from std_msgs.msg import String
        from std_srvs.srv import Trigger, TriggerResponse

        self.String = String
        self.TriggerResponse = TriggerResponse
        self.default_hz = float(rospy.get_param("~hz", default_hz))
        LoadManager = load_manager_srv()
        self.LoadManagerResponse = LoadManager._response_class
        self._lock = threading.RLock()  # guards load/unload/plan
        self._stats_lock = threading.Lock()
        self.manager: Any = None  # an instance of whichever allowlisted class is loaded
        self.manager_spec = ""
        self.kind = ""
        self.hz = 0.0
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._reset_stats()
        self.status_pub = rospy.Publisher("~status", String, queue_size=1, latch=True)
        self.services = [
            rospy.Service("~load", LoadManager, self._on_load),
            rospy.Service("~unload", Trigger, self._on_unload),
            rospy.Service("~plan", Trigger, self._on_plan),
        ]
        self._status_timer = rospy.Timer(rospy.Duration(1.0), lambda _evt: self.publish_status())
        self.publish_status()
        rospy.loginfo(f"optas host ready: services {rospy.resolve_name('~load')}, {rospy.resolve_name('~unload')}, "
                      f"{rospy.resolve_name('~plan')}; it loads only: {self.allowlist.describe()}")

    # ------------------------------------------------------------ status

    def _reset_stats(self) -> None:
        with self._stats_lock:
            self.cycles = 0
            self.failures = 0
            self.consecutive_failures = 0
            self.last_error = ""
            self.achieved_hz = 0.0
            self.overruns = 0
            self.waiting_for = ""
            self.streaming = False
            self.first_cycle_t: Optional[float] = None
            self.last_cycle_t: Optional[float] = None
            self.oversize_msgs: Dict[str, int] = {}
            self.last_oversize = ""

    def status(self) -> dict:
        """The status as a dict (what ``~status`` publishes)."""
        m = self.manager
        with self._stats_lock:
            out: Dict[str, Any] = {"manager": self.manager_spec, "kind": self.kind, "hz": self.hz,
                   "achieved_hz": round(self.achieved_hz, 2),
                   "cycles": self.cycles, "failures": self.failures, "last_error": self.last_error,
                   "overruns": self.overruns, "waiting_for": self.waiting_for, "streaming": self.streaming,
                   "mean_hz": 0.0, "refused": self.refused, "last_refused": self.last_refused,
                   "allowed": self.allowlist.describe(), "oversize_msgs": dict(self.oversize_msgs),
                   "last_oversize": self.last_oversize}
            first, last = self.first_cycle_t, self.last_cycle_t
            if self.cycles > 1 and first is not None and last is not None and last > first:
                out["mean_hz"] = round((self.cycles - 1) / (last - first), 2)
        if m is not None:
            out["num_solves"] = m.num_solves
            out["solver_duration"] = m.get_solver_duration()
            rejected = dict(getattr(m, "rejected_msgs", {}))
            for topic, n in out["oversize_msgs"].items():
                rejected[topic] = rejected.get(topic, 0) + n
            out["rejected_msgs"] = rejected
            out["incomplete_msgs"] = dict(getattr(m, "incomplete_msgs", {}))
            out["last_incomplete"] = getattr(m, "last_incomplete", "")
        return out

    def publish_status(self) -> None:
        """Publish the status once."""
        try:
            self.status_pub.publish(self.String(data=json.dumps(self.status())))
        except self.rospy.ROSException:
            pass

    # ------------------------------------------------------- load/unload

    def _on_oversize(self, topic: str, why: str) -> None:
        with self._stats_lock:
            self.oversize_msgs[topic] = self.oversize_msgs.get(topic, 0) + 1
            self.last_oversize = f"{topic}: {why}"
            n = self.oversize_msgs[topic]
        self.rospy.logwarn_throttle(1.0, f"rejected a message on '{topic}': {why} ({n} rejected so far)")

    def _refuse(self, spec: str, e: BaseException, caller: str) -> Tuple[bool, str]:
        msg = f"refused {spec!r}: {e}"
        with self._stats_lock:
            self.refused += 1
            self.last_refused = msg
        self.rospy.logwarn(f"{msg} (requested by {caller or 'this process'})")
        self.publish_status()
        return False, msg

    def _check_hz(self, hz: Any, what: str, zero_ok: bool) -> float:
        """``hz`` as a float in (0, max_hz] (or 0 when ``zero_ok``), else an error saying whose it is."""
        try:
            rate = float(hz)
        except (TypeError, ValueError):
            raise ValueError(f"{what} hz must be a number, got {hz!r}") from None
        if not (0.0 < rate <= self.limits.max_hz or (zero_ok and rate == 0.0)):  # also false for NaN
            raise InputLimitError(f"{what} hz {rate!r} is outside (0, {self.limits.max_hz:g}] Hz"
                                  + (" (0: the config's hz, else ~hz)" if zero_ok else ""))
        return rate

    def _rate(self, hz: float, config: Dict[str, Any]) -> float:
        """The rate: the request's ``hz`` (checked already), else the config's ``hz``, else ``~hz``."""
        if hz > 0:
            return float(hz)
        return self._check_hz(config.get("hz", self.default_hz), "the configuration's", zero_ok=False)

    def load(self, spec: str, config: str = "", hz: float = 0.0, caller: str = "") -> Tuple[bool, str]:
        """Load the manager ``spec`` (unloading the current one); returns ``(success, message)``.

        ``spec`` and ``config`` are checked against the allowlist and the limits
        first; a request they refuse leaves the current manager running, and so
        does one whose module cannot be imported.
        """
        from ..templates import ROSController

        rospy = self.rospy
        with self._lock:
            try:  # nothing of the request has run yet: a refusal here is counted in ~status
                self.allowlist.admit(spec)
                hz = self._check_hz(hz, "the request's", zero_ok=True)
                config_file = self.allowlist.admit_config(config) if config else None
                config_dict = read_config(config_file, self.limits) if config_file else {}
            except (NotAllowedError, InputLimitError, ValueError, FileNotFoundError) as e:
                return self._refuse(spec, e, caller)
            try:
                cls = resolve_manager_class(spec, self.allowlist)
                # a planner's rate is that of its stream: the config's hz is the controller's
                rate = self._rate(hz, config_dict if issubclass(cls, ROSController) else {})
            except NotAllowedError as e:
                return self._refuse(spec, e, caller)
            except Exception as e:  # noqa: BLE001 - any error in user code is reported to the caller
                return self._fail(spec, e)
            note = ""
            if self.manager is not None:
                note = f" (replaced {self.manager_spec})"
                self.unload()
            try:
                t0 = time.perf_counter()
                if issubclass(cls, ROSController):
                    key = rospy.search_param("robot_description")
                    urdf = rospy.get_param(key) if key else None
                    manager = cls(self.rosapi, 1, config_file, rate, urdf, record_solver_perf=True)
                    kind = "controller"
                else:
                    manager = cls(self.rosapi, 1, config_file, record_solver_perf=True)
                    kind = "planner"
                setup_s = time.perf_counter() - t0
            except Exception as e:  # noqa: BLE001 - any error in user code is reported to the caller
                return self._fail(spec, e)
            self._reset_stats()
            self.manager, self.manager_spec, self.kind, self.hz = manager, spec, kind, rate
            self._stop.clear()
            if kind == "controller":
                self._thread = threading.Thread(target=self._control_loop, name="optas-controller", daemon=True)
                self._thread.start()
            text = f"loaded {kind} {cls.__module__}.{cls.__name__} (set up in {setup_s:.2f} s" + \
                   (f", {rate:g} Hz)" if kind == "controller" else ")") + note
            rospy.loginfo(text)
            self.publish_status()
            return True, text

    def _fail(self, spec: str, e: BaseException) -> Tuple[bool, str]:
        msg = f"could not load {spec!r}: {type(e).__name__}: {e}"
        self.rospy.logerr(msg + "\n" + traceback.format_exc())
        self.publish_status()
        return False, msg

    def unload(self) -> Tuple[bool, str]:
        """Stop and drop the current manager; returns ``(success, message)``."""
        with self._lock:
            if self.manager is None:
                return False, "no manager loaded"
            self._stop.set()
            if self._thread is not None and self._thread is not threading.current_thread():
                self._thread.join(timeout=5.0)
                if self._thread.is_alive():
                    self.rospy.logwarn("the controller thread did not stop within 5 s (a solve is still running)")
            self._thread = None
            manager, spec = self.manager, self.manager_spec
            try:
                manager.close()
            except Exception as e:  # noqa: BLE001
                self.rospy.logwarn(f"closing {spec}: {e}")
            self.manager, self.manager_spec, self.kind, self.hz = None, "", "", 0.0
            text = f"unloaded {spec} after {manager.num_solves} solves"
            self.rospy.loginfo(text)
            self.publish_status()
            return True, text

    def _on_load(self, req):
        caller = getattr(req, "_connection_header", {}).get("callerid", "")
        ok, text = self.load(req.module, req.config, req.hz, caller=caller)
        return self.LoadManagerResponse(success=ok, message=text)

    def _on_unload(self, _req):
        ok, text = self.unload()
        return self.TriggerResponse(success=ok, message=text)

    # ----------------------------------------------------------- control

    def _record_failure(self, manager, e: BaseException) -> None:
        with self._stats_lock:
            self.failures += 1
            self.consecutive_failures += 1
            self.last_error = f"{type(e).__name__}: {e}"
            first = self.failures == 1
            n = self.failures
        if first:
            self.rospy.logerr(f"{self.manager_spec}: cycle failed: {self.last_error}\n{traceback.format_exc()}")
        else:
            self.rospy.logerr_throttle(2.0, f"{self.manager_spec}: {n} failed cycles so far; last: {self.last_error}")

    def _control_loop(self) -> None:
        from ..templates import MissingJointError

        manager = self.manager
        period = 1.0 / self.hz
        next_tick = time.monotonic()
        window_t, window_n = time.monotonic(), 0
        rospy = self.rospy
        while not self._stop.is_set() and not rospy.is_shutdown():
            why = ""
            try:
                ready = manager.is_ready()
            except MissingJointError as e:
                ready, why = False, str(e)
            except Exception as e:  # noqa: BLE001
                ready = False
                self._record_failure(manager, e)
            if not ready:
                silent = [t for t, m in getattr(manager, "msgs", {}).items() if m is None]
                waiting = why or (f"a first message on {', '.join(silent)}" if silent else "") \
                    or getattr(manager, "last_incomplete", "") or "is_ready() to return True"
                with self._stats_lock:
                    self.waiting_for = waiting
                rospy.loginfo_throttle(2.0, f"{self.manager_spec} is waiting for {waiting}")
            else:
                try:
                    manager()
                    with self._stats_lock:
                        self.cycles += 1
                        self.consecutive_failures = 0
                        self.waiting_for = ""
                        self.last_cycle_t = time.monotonic()
                        if self.first_cycle_t is None:
                            self.first_cycle_t = self.last_cycle_t
                    window_n += 1
                except MissingJointError as e:
                    with self._stats_lock:
                        self.waiting_for = str(e)
                    rospy.logwarn_throttle(2.0, f"{self.manager_spec}: {e}")
                except Exception as e:  # noqa: BLE001 - user code: report and keep serving
                    self._record_failure(manager, e)
            now = time.monotonic()
            if now - window_t >= 1.0:
                with self._stats_lock:
                    self.achieved_hz = window_n / (now - window_t)
                window_t, window_n = now, 0
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                with self._stats_lock:
                    self.overruns += 1
                if delay < -period:
                    next_tick = time.monotonic()

    # -------------------------------------------------------------- plan

    def _on_plan(self, _req):
        with self._lock:
            manager = self.manager
            if manager is None or self.kind != "planner":
                return self.TriggerResponse(success=False, message=f"no planner loaded ({self.kind or 'nothing'} is)")
            if not manager.is_ready():
                return self.TriggerResponse(success=False, message="planner not ready (waiting for its state topics)")
            try:
                t0 = time.perf_counter()
                plan = manager.plan()
                dt = time.perf_counter() - t0
            except Exception as e:  # noqa: BLE001
                self._record_failure(manager, e)
                self.publish_status()
                return self.TriggerResponse(success=False, message=f"planning failed: {type(e).__name__}: {e}")
            duration = float(manager.get_duration())
            self._stop.set()
            if self._thread is not None:
                self._thread.join(timeout=2.0)
            self._stop.clear()
            self._thread = threading.Thread(target=self._stream, args=(manager, plan, duration),
                                            name="optas-plan-stream", daemon=True)
            self._thread.start()
            with self._stats_lock:
                self.cycles += 1
            return self.TriggerResponse(success=True, message=f"planned in {dt:.3f} s; streaming {duration:g} s "
                                                               f"at {self.hz:g} Hz")

    def _stream(self, manager, plan, duration: float) -> None:
        with self._stats_lock:
            self.streaming = True
        self.publish_status()
        t0 = time.monotonic()
        period = 1.0 / self.hz
        while not self._stop.is_set() and not self.rospy.is_shutdown():
            t = min(time.monotonic() - t0, duration)
            try:
                manager.publish_target(plan(t))
            except Exception as e:  # noqa: BLE001
                self._record_failure(manager, e)
                break
            if t >= duration:
                break
            self._stop.wait(period)
        with self._stats_lock:
            self.streaming = False
        self.publish_status()

    def shutdown(self) -> None:
        """Unload and stop the services (called on ROS shutdown)."""
        if self.manager is not None:
            self.unload()
        self._status_timer.shutdown()
        for s in self.services:
            s.shutdown()


def build_allowlist(args: argparse.Namespace, rospy: Any) -> Allowlist:
    """The host's allowlist from its command line and private parameters (read once, here)."""
    spec = rospy.get_param("~manager", args.manager)
    config = rospy.get_param("~config", args.config)
    return Allowlist(entries=[*args.allow, *split_entries(rospy.get_param("~allowed", [])), *([spec] if spec else [])],
                     dirs=[*args.allow_dir, *split_entries(rospy.get_param("~allowed_dirs", []))],
                     config_files=[config] if config else [], examples=not args.no_examples)


def main(argv: Optional[List[str]] = None) -> int:
    """Run the host node (``python -m optas.ros.host --help``)."""
    rospy = import_rospy()
    args_in = rospy.myargv(sys.argv if argv is None else ["host"] + list(argv))[1:]
    parser = argparse.ArgumentParser(prog="python -m optas.ros.host", description=__doc__.split("\n\n")[0])
    parser.add_argument("--name", default="optas_host", help="node name (default optas_host)")
    parser.add_argument("--hz", type=float, default=50.0, help="default controller rate in Hz (default 50)")
    parser.add_argument("--manager", default="", help="manager to load at start-up (module[:Class]); allowed")
    parser.add_argument("--config", default="", help="YAML configuration of --manager; allowed")
    parser.add_argument("--allow", action="append", default=[], metavar="MODULE[:Class]|FILE.py[:Class]",
                        help="allow ~load to load this module (and its submodules), class or file; repeatable, "
                             "or comma-separated")
    parser.add_argument("--allow-dir", action="append", default=[], metavar="DIR",
                        help="allow ~load to load .py files and read configuration files below DIR "
                             "(symlinks resolved); repeatable")
    parser.add_argument("--no-examples", action="store_true",
                        help="do not allow the example controllers of optas.ros (" + ", ".join(EXAMPLE_MODULES) + ")")
    parser.add_argument("--max-config-bytes", type=int, default=Limits.config_bytes,
                        help=f"largest configuration file (default {Limits.config_bytes})")
    parser.add_argument("--max-msg-array", type=int, default=Limits.msg_array,
                        help=f"longest array in a message a manager receives (default {Limits.msg_array})")
    parser.add_argument("--max-msg-bytes", type=int, default=Limits.msg_bytes,
                        help=f"longest byte array or string in such a message (default {Limits.msg_bytes})")
    args = parser.parse_args(args_in)
    try:
        limits = Limits(config_bytes=args.max_config_bytes, msg_array=args.max_msg_array,
                        msg_bytes=args.max_msg_bytes)
    except ValueError as e:
        parser.error(str(e))

    if not wait_for_master(args.name):
        return 1
    rospy.init_node(args.name)
    try:
        allowlist = build_allowlist(args, rospy)
    except ValueError as e:
        rospy.logfatal(f"the host's allowlist: {e}")
        rospy.signal_shutdown("bad allowlist")
        return 2
    node = HostNode(default_hz=args.hz, allowlist=allowlist, limits=limits)
    rospy.on_shutdown(node.shutdown)
    spec = rospy.get_param("~manager", args.manager)
    if spec:
        ok, text = node.load(spec, rospy.get_param("~config", args.config))
        if not ok:
            rospy.logerr(text)
    rospy.spin()
    rospy.loginfo("host stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
