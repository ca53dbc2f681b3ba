"""A ROS node that simulates one robot in PyBullet.

``python -m optas.ros.simulator [--urdf FILE] [--gui] [--rate HZ] [ROS remappings]``

- publishes ``joint_states`` (``sensor_msgs/JointState``: every revolute and
  prismatic joint, position, velocity and applied effort) once per simulation
  step, at ``rate`` Hz of wall-clock time;
- subscribes to ``joint_commands`` (``sensor_msgs/JointState``, joints by name,
  any subset, any order): a message with ``position`` is a position command
  (with ``velocity`` as the feed-forward velocity when given), one with only
  ``velocity`` a velocity command, one with only ``effort`` a torque command.
  Velocity and torque commands older than ``command_timeout`` seconds fall back
  to holding the current position. Commands with unknown joints, mismatched
  lengths, more entries than the robot has joints or NaN/inf are rejected,
  counted and logged;
- publishes ``~status`` (``std_msgs/String``, JSON, latched, 1 Hz): steps,
  achieved rate, commands accepted and rejected, the last rejection;
- sets ``robot_description`` to the URDF text when it is not set yet.

Private parameters (``_name:=value`` on the command line or ``rosparam``)
override the flags: ``~urdf``, ``~gui``, ``~rate``, ``~fixed_base``,
``~initial_positions`` (a list in joint order or a ``{joint: value}`` dict),
``~command_timeout``. Ctrl-C (SIGINT) stops the node cleanly.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence, Union

import numpy as np

from ._common import import_rospy, wait_for_master


def default_urdf() -> str:
    """PyBullet's KUKA iiwa (``pybullet_data/kuka_iiwa/model.urdf``)."""
    import pybullet_data

    return os.path.join(pybullet_data.getDataPath(), "kuka_iiwa", "model.urdf")


class PyBulletRobot:
    """One robot in a PyBullet world (DIRECT or GUI), stepped by the caller.

    Args:
        urdf: path of the URDF file.
        gui: open the PyBullet window instead of the headless DIRECT mode.
        rate: simulation steps per second (the physics time step is ``1/rate``).
        fixed_base: fix the robot's root link to the world.
    """

    def __init__(self, urdf: str, gui: bool = False, rate: float = 240.0, fixed_base: bool = True):
        import pybullet as pb

        if not os.path.isfile(urdf):
            raise FileNotFoundError(f"URDF not found: {urdf}")
        self.pb = pb
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        pb.setGravity(0, 0, -9.81, physicsClientId=self.client)
        pb.setTimeStep(1.0 / rate, physicsClientId=self.client)
        self.body = pb.loadURDF(urdf, useFixedBase=fixed_base, physicsClientId=self.client)
        self.index: Dict[str, int] = {}
        self.max_force: List[float] = []
        self.max_velocity: List[float] = []
        for i in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            if info[2] in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                self.index[info[1].decode()] = i
                self.max_force.append(float(info[10]) if info[10] > 0 else 500.0)
                self.max_velocity.append(float(info[11]) if info[11] > 0 else 10.0)
        self.joint_names: List[str] = list(self.index)
        self.joint_indices: List[int] = list(self.index.values())
        self._torque_mode = False

    def reset(self, positions: Union[Sequence[float], np.ndarray]) -> None:
        """Put the joints at ``positions`` (joint order), at rest, and hold them there."""
        for j, q in zip(self.joint_indices, positions):
            self.pb.resetJointState(self.body, j, float(q), 0.0, physicsClientId=self.client)
        self.command_position(np.asarray(positions, dtype=float))

    def state(self):
        """``(positions, velocities, efforts)`` of the joints, each a list in joint order."""
        states = self.pb.getJointStates(self.body, self.joint_indices, physicsClientId=self.client)
        return [s[0] for s in states], [s[1] for s in states], [s[3] for s in states]

    def _leave_torque_mode(self) -> None:
        self._torque_mode = False

    def command_position(self, q: np.ndarray, qd: Optional[np.ndarray] = None) -> None:
        """Position control (PyBullet's motors) towards ``q`` with optional target velocity ``qd``."""
        self._leave_torque_mode()
        kwargs = {} if qd is None else {"targetVelocities": list(qd)}
        self.pb.setJointMotorControlArray(self.body, self.joint_indices, self.pb.POSITION_CONTROL,
                                          targetPositions=list(q), forces=self.max_force,
                                          physicsClientId=self.client, **kwargs)

    def command_velocity(self, qd: np.ndarray) -> None:
        """Velocity control towards ``qd``."""
        self._leave_torque_mode()
        self.pb.setJointMotorControlArray(self.body, self.joint_indices, self.pb.VELOCITY_CONTROL,
                                          targetVelocities=list(qd), forces=self.max_force,
                                          physicsClientId=self.client)

    def command_torque(self, tau: np.ndarray) -> None:
        """Apply joint torques ``tau`` (the motors are switched off first)."""
        if not self._torque_mode:
            self.pb.setJointMotorControlArray(self.body, self.joint_indices, self.pb.VELOCITY_CONTROL,
                                              forces=[0.0] * len(self.joint_indices), physicsClientId=self.client)
            self._torque_mode = True
        self.pb.setJointMotorControlArray(self.body, self.joint_indices, self.pb.TORQUE_CONTROL,
                                          forces=list(tau), physicsClientId=self.client)

    def step(self) -> None:
        """Advance the physics by one time step."""
        self.pb.stepSimulation(physicsClientId=self.client)

    def close(self) -> None:
        """Disconnect from PyBullet."""
        try:
            self.pb.disconnect(physicsClientId=self.client)
        except Exception:  # noqa: BLE001 - already disconnected
            pass


class _Command:
    """The latest accepted command: mode, full vectors in the simulator's joint order, arrival time."""

    def __init__(self, mode: str, values: np.ndarray, velocities: Optional[np.ndarray], stamp: float):
        self.mode, self.values, self.velocities, self.stamp = mode, values, velocities, stamp


class SimulatorNode:
    """The ROS side of :class:`PyBulletRobot`: see the module docstring."""

    def __init__(self, urdf: str, gui: bool, rate: float, fixed_base: bool, initial_positions,
                 command_timeout: float):
        self.rospy = rospy = import_rospy()
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self.JointState = JointState
        self.rate = float(rate)
        self.command_timeout = float(command_timeout)
        self.robot = PyBulletRobot(urdf, gui=gui, rate=self.rate, fixed_base=fixed_base)
        n = len(self.robot.joint_names)
        q0 = np.zeros(n)
        if isinstance(initial_positions, dict):
            unknown = [k for k in initial_positions if k not in self.robot.index]
            if unknown:
                raise ValueError(f"~initial_positions names unknown joint(s) {unknown}; "
                                 f"joints: {self.robot.joint_names}")
            for k, v in initial_positions.items():
                q0[self.robot.joint_names.index(k)] = float(v)
        elif initial_positions:
            if len(initial_positions) != n:
                raise ValueError(f"~initial_positions has {len(initial_positions)} values for {n} joints "
                                 f"{self.robot.joint_names}")
            q0[:] = [float(v) for v in initial_positions]
        self.robot.reset(q0)
        self._hold = q0.copy()
        self._last_q = q0.copy()
        self._lock = threading.Lock()
        self._command: Optional[_Command] = None
        self.accepted = 0
        self.rejected = 0
        self.last_rejection = ""
        self._log_times: Dict[str, float] = {}
        self.steps = 0
        self._achieved_hz = 0.0

        if not rospy.has_param("robot_description"):
            with open(urdf) as f:
                rospy.set_param("robot_description", f.read())
        rospy.set_param("~joint_names", self.robot.joint_names)
        self.pub = rospy.Publisher("joint_states", JointState, queue_size=10)
        self.status_pub = rospy.Publisher("~status", String, queue_size=1, latch=True)
        self.String = String
        self.sub = rospy.Subscriber("joint_commands", JointState, self._on_command, queue_size=10)
        rospy.loginfo(f"simulating {os.path.basename(urdf)} ({n} joints: {', '.join(self.robot.joint_names)}) "
                      f"at {self.rate:g} Hz, {'GUI' if gui else 'DIRECT'}; publishing "
                      f"{rospy.resolve_name('joint_states')}, commands on {rospy.resolve_name('joint_commands')}")

    # ------------------------------------------------------------- commands

    def _reject(self, why: str) -> None:
        with self._lock:
            self.rejected += 1
            self.last_rejection = why
            n = self.rejected
            now = time.monotonic()
            if now - self._log_times.get(why, -1e9) < 1.0:  # the same complaint at most once a second
                return
            self._log_times[why] = now
        self.rospy.logwarn(f"rejected a joint command: {why} ({n} rejected so far)")

    def _on_command(self, msg) -> None:
        n = len(self.robot.joint_names)
        # bounded before any per-entry work: a message of 10^6 names must not cost 10^6 look-ups or log lines
        sizes = {f: len(getattr(msg, f)) for f in ("name", "position", "velocity", "effort")}
        if any(size > n for size in sizes.values()):
            big = ", ".join(f"{size} {f}" for f, size in sizes.items() if size > n)
            return self._reject(f"{big} entries, more than the robot's {n} joints")
        names = list(msg.name)
        unknown = [nm for nm in names if nm not in self.robot.index]
        if not names:
            return self._reject("no joint names")
        if unknown:
            return self._reject(f"unknown joint(s) {', '.join(repr(u) for u in unknown)}; "
                                f"joints: {self.robot.joint_names}")
        fields = {f: list(getattr(msg, f)) for f in ("position", "velocity", "effort")}
        for f, v in fields.items():
            if v and len(v) != len(names):
                return self._reject(f"{len(names)} names but {len(v)} {f} values")
            if v and not all(math.isfinite(x) for x in v):
                bad = [names[i] for i, x in enumerate(v) if not math.isfinite(x)]
                return self._reject(f"non-finite {f} for joint(s) {', '.join(bad)}")
        if fields["position"]:
            mode = "position"
        elif fields["velocity"]:
            mode = "velocity"
        elif fields["effort"]:
            mode = "effort"
        else:
            return self._reject("no position, velocity or effort values")
        idx = [self.robot.joint_names.index(nm) for nm in names]
        with self._lock:
            prev = self._command
            pos = self._last_q  # PyBullet is only called from the simulation thread
            if mode == "position":
                base = prev.values.copy() if prev is not None and prev.mode == mode else np.array(pos)
                base[idx] = fields["position"]
                qd = None
                if fields["velocity"]:
                    qd = prev.velocities.copy() if prev is not None and prev.velocities is not None \
                        and prev.mode == mode else np.zeros(len(base))
                    qd[idx] = fields["velocity"]
                self._command = _Command(mode, base, qd, time.monotonic())
            else:
                base = prev.values.copy() if prev is not None and prev.mode == mode else np.zeros(len(self._hold))
                base[idx] = fields[mode]
                self._command = _Command(mode, base, None, time.monotonic())
            self.accepted += 1

    def _apply_command(self) -> None:
        with self._lock:
            cmd = self._command
            if cmd is not None and cmd.mode != "position" and time.monotonic() - cmd.stamp > self.command_timeout:
                self.rospy.logwarn(f"no {cmd.mode} command for {self.command_timeout:g} s; holding position")
                self._hold = self._last_q.copy()
                self._command = cmd = _Command("position", self._hold.copy(), None, time.monotonic())
        if cmd is None:
            return
        if cmd.mode == "position":
            self.robot.command_position(cmd.values, cmd.velocities)
        elif cmd.mode == "velocity":
            self.robot.command_velocity(cmd.values)
        else:
            self.robot.command_torque(cmd.values)

    # ----------------------------------------------------------------- loop

    def _publish_status(self) -> None:
        with self._lock:
            status = {"steps": self.steps, "rate": self.rate, "achieved_hz": round(self._achieved_hz, 2),
                      "joint_names": self.robot.joint_names, "commands_accepted": self.accepted,
                      "commands_rejected": self.rejected, "last_rejection": self.last_rejection,
                      "mode": self._command.mode if self._command else "hold"}
        self.status_pub.publish(self.String(data=json.dumps(status)))

    def spin(self) -> None:
        """Step, publish and pace at ``rate`` Hz until ROS shuts down."""
        rospy = self.rospy
        period = 1.0 / self.rate
        next_tick = time.monotonic()
        window_t, window_n = time.monotonic(), 0
        last_status = 0.0
        msg = self.JointState(name=list(self.robot.joint_names))
        while not rospy.is_shutdown():
            self._apply_command()
            self.robot.step()
            q, qd, tau = self.robot.state()
            with self._lock:
                self._last_q = np.array(q)
            msg.header.stamp = rospy.Time.now()
            msg.header.seq = self.steps
            msg.position, msg.velocity, msg.effort = q, qd, tau
            try:
                self.pub.publish(msg)
            except rospy.ROSException:
                break
            self.steps += 1
            window_n += 1
            now = time.monotonic()
            if now - window_t >= 1.0:
                self._achieved_hz = window_n / (now - window_t)
                window_t, window_n = now, 0
            if now - last_status >= 1.0:
                self._publish_status()
                last_status = now
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:  # fell behind (e.g. the machine was busy): do not try to catch up
                next_tick = time.monotonic()

    def close(self) -> None:
        """Unregister and disconnect PyBullet."""
        self.sub.unregister()
        self.robot.close()


def main(argv: Optional[List[str]] = None) -> int:
    """Run the simulator node (``python -m optas.ros.simulator --help``)."""
    rospy = import_rospy()
    args_in = rospy.myargv(sys.argv if argv is None else ["simulator"] + list(argv))[1:]
    parser = argparse.ArgumentParser(prog="python -m optas.ros.simulator", description=__doc__.split("\n\n")[0])
    parser.add_argument("--urdf", default=None, help="URDF file (default: pybullet_data's kuka_iiwa/model.urdf)")
    parser.add_argument("--gui", action="store_true", help="open the PyBullet window (default: headless DIRECT)")
    parser.add_argument("--rate", type=float, default=240.0, help="simulation rate in Hz (default 240)")
    parser.add_argument("--name", default="optas_sim", help="node name (default optas_sim)")
    parser.add_argument("--initial-positions", type=float, nargs="*", default=None, help="joint positions, joint order")
    parser.add_argument("--command-timeout", type=float, default=0.5,
                        help="seconds after which velocity/torque commands stop (default 0.5)")
    args = parser.parse_args(args_in)

    if not wait_for_master(args.name):
        return 1
    rospy.init_node(args.name, disable_signals=False)
    node = None
    try:
        node = SimulatorNode(
            urdf=rospy.get_param("~urdf", args.urdf or default_urdf()),
            gui=bool(rospy.get_param("~gui", args.gui)),
            rate=float(rospy.get_param("~rate", args.rate)),
            fixed_base=bool(rospy.get_param("~fixed_base", True)),
            initial_positions=rospy.get_param("~initial_positions", args.initial_positions),
            command_timeout=float(rospy.get_param("~command_timeout", args.command_timeout)),
        )
        node.spin()
    except (FileNotFoundError, ValueError) as e:
        rospy.logfatal(str(e))
        return 2
    except rospy.ROSInterruptException:
        pass
    finally:
        if node is not None:
            node.close()
    rospy.loginfo("simulator stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
