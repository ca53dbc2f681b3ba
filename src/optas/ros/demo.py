"""``optas ros-demo``: a figure-of-eight IK controller driving a PyBullet KUKA iiwa over a real ROS graph.

It starts a roscore on 127.0.0.1 unless one answers at ``ROS_MASTER_URI``,
then the simulator node and the host node as child processes, loads
:class:`optas.ros.figure_eight.FigureEightController` through the host's
``~load`` service, records ``joint_states`` and the controller's reference for
``--duration`` seconds, unloads, stops everything (SIGINT) and prints the
tracking error — the end-effector position from PyBullet's own forward
kinematics of the recorded joint states, against the reference — and the
controller rate the host achieved.
"""

from __future__ import annotations

import argparse
import bisect
import os
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ._common import INSTALL_HINT

#: the iiwa's start configuration (rad): elbow bent, end-effector in front of the robot
HOME = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0]


class PyBulletFK:
    """End-effector positions from PyBullet's own kinematics (a separate DIRECT client).

    Args:
        urdf: the robot's URDF file.
        link: the link whose frame origin is measured (default: the last link).
    """

    def __init__(self, urdf: str, link: Optional[str] = None):
        import pybullet as pb

        self.pb = pb
        self.client = pb.connect(pb.DIRECT)
        self.body = pb.loadURDF(urdf, useFixedBase=True, physicsClientId=self.client)
        self.joints: Dict[str, int] = {}
        links: Dict[str, int] = {}
        for i in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            links[info[12].decode()] = i
            if info[2] in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                self.joints[info[1].decode()] = i
        self.link = link or list(links)[-1]
        self.link_index = links[self.link]

    def position(self, q_by_name: Dict[str, float]) -> np.ndarray:
        """World position (m) of the link frame at the joint positions ``q_by_name``."""
        for name, j in self.joints.items():
            self.pb.resetJointState(self.body, j, q_by_name[name], physicsClientId=self.client)
        state = self.pb.getLinkState(self.body, self.link_index, computeForwardKinematics=True,
                                     physicsClientId=self.client)
        return np.array(state[4])

    def close(self) -> None:
        """Disconnect the PyBullet client."""
        self.pb.disconnect(physicsClientId=self.client)


class Recorder:
    """Records ``joint_states`` (by joint name) and ``figure_eight/reference`` with their stamps.

    Needs an initialised rospy node in this process.
    """

    def __init__(self, joint_states: str = "/joint_states", reference: str = "/figure_eight/reference"):
        import rospy
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import JointState

        self._lock = threading.Lock()
        self.states: List[Tuple[float, Dict[str, float]]] = []
        self.refs: List[Tuple[float, np.ndarray]] = []
        self._subs = [rospy.Subscriber(joint_states, JointState, self._on_state, queue_size=100),
                      rospy.Subscriber(reference, PointStamped, self._on_ref, queue_size=100)]

    def _on_state(self, msg) -> None:
        with self._lock:
            self.states.append((msg.header.stamp.to_sec(), dict(zip(msg.name, msg.position))))

    def _on_ref(self, msg) -> None:
        with self._lock:
            self.refs.append((msg.header.stamp.to_sec(), np.array([msg.point.x, msg.point.y, msg.point.z])))

    def close(self) -> None:
        """Unsubscribe."""
        for s in self._subs:
            s.unregister()

    def tracking_errors(self, fk: PyBulletFK, skip: float = 0.0) -> np.ndarray:
        """For each reference point, the distance (m) to the end-effector at the joint state nearest its stamp."""
        with self._lock:
            states, refs = list(self.states), list(self.refs)
        if not states or not refs:
            return np.zeros(0)
        stamps = [s for s, _ in states]
        t_first = refs[0][0]
        errors = []
        for stamp, r in refs:
            if stamp - t_first < skip or stamp > stamps[-1]:
                continue
            i = bisect.bisect_left(stamps, stamp)
            if i > 0 and (i == len(stamps) or abs(stamps[i - 1] - stamp) < abs(stamps[i] - stamp)):
                i -= 1
            errors.append(float(np.linalg.norm(fk.position(states[i][1]) - r)))
        return np.array(errors)


def _local_port(uri: str) -> Optional[int]:
    """The port of a loopback master URI (``http://127.0.0.1:11312`` → 11312), else ``None``."""
    from urllib.parse import urlparse

    u = urlparse(uri)
    return u.port if u.hostname in ("127.0.0.1", "localhost") else None


def run(duration: float = 10.0, gui: bool = False, hz: float = 50.0, verbose: bool = False) -> int:
    """Run the demo (see the module docstring); returns the exit code."""
    try:
        import rosgraph  # noqa: F401
        import rospy
    except ImportError:
        print(INSTALL_HINT, file=sys.stderr)
        return 1
    from . import client
    from .launch import Roscore, master_online, ros_env, start_node, stop_process
    from .simulator import default_urdf

    core = None
    uri = os.environ.get("ROS_MASTER_URI", "")
    if uri and master_online(uri):
        print(f"using the ROS master at {uri}")
        env = ros_env(uri, os.environ.get("ROS_HOME"), os.environ.get("ROS_IP", "127.0.0.1"))
    else:
        port = _local_port(uri) or 11311
        core = Roscore(port=port if not master_online(f"http://127.0.0.1:{port}") else None).start()
        print(f"started roscore at {core.uri}")
        env = core.env
    os.environ.update({k: env[k] for k in ("ROS_MASTER_URI", "ROS_IP") if k in env})
    if "ROS_HOME" in env:
        os.environ["ROS_HOME"] = env["ROS_HOME"]
    log = None if verbose else open(os.devnull, "w")
    urdf = default_urdf()
    procs = []
    code = 1
    try:
        sim_args = ["--urdf", urdf, "--initial-positions", *map(str, HOME)] + (["--gui"] if gui else [])
        procs.append(start_node("optas.ros.simulator", sim_args, env, log))
        procs.append(start_node("optas.ros.host", ["--hz", str(hz)], env, log))
        rospy.init_node("optas_demo", anonymous=True, disable_signals=True)
        recorder = Recorder()
        ok, text = client.load("optas.ros.figure_eight:FigureEightController", hz=hz, timeout=30.0)
        print(text)
        if not ok:
            return 1
        t0 = time.monotonic()
        while time.monotonic() - t0 < duration:
            time.sleep(0.2)
            if any(p.poll() is not None for p in procs):
                print("a node exited early", file=sys.stderr)
                return 1
        status = client.status()
        ok, text = client.unload()
        print(text)
        recorder.close()
        fk = PyBulletFK(urdf)
        err = recorder.tracking_errors(fk)
        fk.close()
        if err.size == 0:
            print("no reference/joint-state data recorded", file=sys.stderr)
            return 1
        print(f"tracking error (PyBullet end-effector vs reference, {err.size} samples): "
              f"mean {1e3 * err.mean():.1f} mm, max {1e3 * err.max():.1f} mm")
        print(f"controller rate: {status['mean_hz']:.1f} Hz achieved on average (last second "
              f"{status['achieved_hz']:.1f} Hz) of {status['hz']:g} Hz; "
              f"{status['cycles']} cycles, {status['overruns']} overruns, {status['failures']} failures, "
              f"last solve {1e3 * (status.get('solver_duration') or 0):.2f} ms")
        code = 0
    finally:
        rospy.signal_shutdown("demo finished")
        for p in reversed(procs):
            rc = stop_process(p)
            if rc not in (0, -2, None):
                print(f"node {p.args[2]} exited with {rc}", file=sys.stderr)
                code = code or 1
        if core is not None:
            core.stop()
            print("stopped roscore")
        if log is not None:
            log.close()
    return code


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``optas ros-demo [--duration S] [--gui] [--hz HZ] [--verbose]``."""
    parser = argparse.ArgumentParser(prog="optas ros-demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, help="seconds to run the controller (default 10)")
    parser.add_argument("--gui", action="store_true", help="show the PyBullet window")
    parser.add_argument("--hz", type=float, default=50.0, help="controller rate in Hz (default 50)")
    parser.add_argument("--verbose", action="store_true", help="show the nodes' logs")
    args = parser.parse_args(argv)
    try:
        return run(args.duration, args.gui, args.hz, args.verbose)
    except KeyboardInterrupt:  # run() has stopped its processes in its finally block
        print("optas ros-demo: interrupted; everything it started is stopped", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
