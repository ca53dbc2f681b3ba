"""A ROS node that hosts one optas controller or planner and loads/unloads it at run time.

``python -m optas.ros.host [--name optas_host] [--hz 50] [ROS remappings]``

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

A controller runs at ``hz`` (the request's, else the config's ``hz``, else
``~hz``): each cycle waits until :meth:`is_ready`, then calls the controller
(``reset`` → ``solve`` → ``publish_target``). A cycle that raises or whose
solve fails is logged (with the traceback the first time), counted, and the
node carries on; the target of a failed solve is not published.

``~status`` (``std_msgs/String``, JSON, latched, about 1 Hz and on every
change) gives the manager, its kind, the target and achieved rates, cycles,
failures and the last error, and messages the manager rejected.

Private parameters: ``~hz`` (default 50), ``~manager`` and ``~config`` (load
this manager at start-up). The robot description given to controllers is
the ``robot_description`` parameter (searched up from the node's namespace).
Ctrl-C (SIGINT) unloads and stops cleanly.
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
from typing import Any, List, Optional, Tuple, Type

from ._common import import_rospy, load_manager_srv, wait_for_master


def resolve_manager_class(spec: str) -> Type:
    """The class named by ``spec`` (see the module docstring); user modules are re-imported on every call.

    Raises:
        ImportError, AttributeError, TypeError: with a message saying what was not found.
    """
    from ..templates import ROSController, ROSPlanner

    spec = spec.strip()
    if not spec:
        raise ValueError("empty module name")
    class_name: Optional[str] = None
    if ":" in spec:
        module_name, class_name = spec.rsplit(":", 1)
    else:
        module_name = spec
    if module_name.endswith(".py") or os.sep in module_name:
        path = os.path.abspath(module_name)
        if not os.path.isfile(path):
            raise ImportError(f"no such file: {path}")
        mod_name = f"optas_user_{os.path.splitext(os.path.basename(path))[0]}"
        spec_obj = importlib.util.spec_from_file_location(mod_name, path)
        module = importlib.util.module_from_spec(spec_obj)
        sys.modules[mod_name] = module
        spec_obj.loader.exec_module(module)
    else:
        try:
            module = _import_fresh(module_name)
        except ModuleNotFoundError:
            if class_name is None and "." in module_name:
                module_name, class_name = module_name.rsplit(".", 1)
                module = _import_fresh(module_name)
            else:
                raise
    if class_name is None:
        found = [obj for _, obj in inspect.getmembers(module, inspect.isclass)
                 if issubclass(obj, (ROSController, ROSPlanner)) and obj.__module__ == module.__name__
                 and not inspect.isabstract(obj)]
        if len(found) != 1:
            raise TypeError(f"module {module_name!r} defines {len(found)} ROSController/ROSPlanner subclasses "
                            f"({[c.__name__ for c in found]}); name one as {module_name}:ClassName")
        return found[0]
    cls = getattr(module, class_name, None)
    if cls is None:
        raise AttributeError(f"module {module_name!r} has no attribute {class_name!r}")
    if not (inspect.isclass(cls) and issubclass(cls, (ROSController, ROSPlanner))):
        raise TypeError(f"{spec} is not a subclass of optas.templates.ROSController or ROSPlanner "
                        "(a plain Manager has no ROS inputs or outputs to host)")
    return cls


def _import_fresh(module_name: str):
    module = sys.modules.get(module_name)
    if module is not None and not module_name.startswith("optas."):
        return importlib.reload(module)
    return importlib.import_module(module_name)


class HostNode:
    """Hosts at most one manager; see the module docstring."""

    def __init__(self, default_hz: float = 50.0):
        self.rospy = rospy = import_rospy()
        from std_msgs.msg import String
        from std_srvs.srv import Trigger, TriggerResponse

        self.String = String
        self.TriggerResponse = TriggerResponse
        self.default_hz = float(rospy.get_param("~hz", default_hz))
        LoadManager = load_manager_srv()
        self.LoadManagerResponse = LoadManager._response_class
        self._lock = threading.RLock()  # guards load/unload/plan
        self._stats_lock = threading.Lock()
        self.manager = None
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
                      f"{rospy.resolve_name('~plan')}")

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

    def status(self) -> dict:
        """The status as a dict (what ``~status`` publishes)."""
        m = self.manager
        with self._stats_lock:
            out = {"manager": self.manager_spec, "kind": self.kind, "hz": self.hz, "achieved_hz": round(self.achieved_hz, 2),
                   "cycles": self.cycles, "failures": self.failures, "last_error": self.last_error,
                   "overruns": self.overruns, "waiting_for": self.waiting_for, "streaming": self.streaming,
                   "mean_hz": 0.0}
            if self.cycles > 1 and self.last_cycle_t > self.first_cycle_t:
                out["mean_hz"] = round((self.cycles - 1) / (self.last_cycle_t - self.first_cycle_t), 2)
        if m is not None:
            out["num_solves"] = m.num_solves
            out["solver_duration"] = m.get_solver_duration()
            out["rejected_msgs"] = dict(getattr(m, "rejected_msgs", {}))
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

    def load(self, spec: str, config: str = "", hz: float = 0.0) -> Tuple[bool, str]:
        """Load the manager ``spec`` (unloading the current one); returns ``(success, message)``."""
        from ..templates import ROSController

        rospy = self.rospy
        with self._lock:
            note = ""
            if self.manager is not None:
                note = f" (replaced {self.manager_spec})"
                self.unload()
            try:
                cls = resolve_manager_class(spec)
                config_file = config or None
                if config_file and not os.path.isfile(config_file):
                    raise FileNotFoundError(f"manager configuration file not found: {config_file}")
                t0 = time.perf_counter()
                if issubclass(cls, ROSController):
                    from ..templates import load_config

                    rate = float(hz) if hz and hz > 0 else float(load_config(config_file).get("hz", self.default_hz))
                    key = rospy.search_param("robot_description")
                    urdf = rospy.get_param(key) if key else None
                    manager = cls(rospy, 1, config_file, rate, urdf, record_solver_perf=True)
                    kind = "controller"
                else:
                    rate = float(hz) if hz and hz > 0 else self.default_hz
                    manager = cls(rospy, 1, config_file, record_solver_perf=True)
                    kind = "planner"
                setup_s = time.perf_counter() - t0
            except Exception as e:  # noqa: BLE001 - any error in user code is reported to the caller
                msg = f"could not load {spec!r}: {type(e).__name__}: {e}"
                rospy.logerr(msg + "\n" + traceback.format_exc())
                self.publish_status()
                return False, msg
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
        ok, text = self.load(req.module, req.config, req.hz)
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


def main(argv: Optional[List[str]] = None) -> int:
    """Run the host node (``python -m optas.ros.host --help``)."""
    rospy = import_rospy()
    args_in = rospy.myargv(sys.argv if argv is None else ["host"] + list(argv))[1:]
    parser = argparse.ArgumentParser(prog="python -m optas.ros.host", description=__doc__.split("\n\n")[0])
    parser.add_argument("--name", default="optas_host", help="node name (default optas_host)")
    parser.add_argument("--hz", type=float, default=50.0, help="default controller rate in Hz (default 50)")
    parser.add_argument("--manager", default="", help="manager to load at start-up (module[:Class])")
    parser.add_argument("--config", default="", help="YAML configuration of --manager")
    args = parser.parse_args(args_in)

    if not wait_for_master(args.name):
        return 1
    rospy.init_node(args.name)
    node = HostNode(default_hz=args.hz)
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
