"""optas.ros on a real ROS 1 graph: roscore, the PyBullet simulator node and the host node as processes.

The tracking error is measured here, with this test's own PyBullet client,
from the joint states the simulator publishes — never from what the nodes
say about themselves. Each module run uses its own roscore on a free
loopback port and a temporary ROS_HOME.

The host's allowlist and input bounds (issue 14) are checked on the same
graph, with a host ``sec_host`` of its own: every module or file a refused
request names writes a marker file when it runs, and the markers must stay
absent (allowed code writes its marker, so the check can fail).
"""

import json
import logging
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

try:
    import rosgraph
    import rospy
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
except ImportError as e:  # in CI a missing ROS is a failure, not a skip
    from optas.ros._common import INSTALL_HINT

    raise ImportError(f"{INSTALL_HINT} ({e})") from None

from optas.ros import client
from optas.ros.demo import HOME
from optas.ros.launch import Roscore, free_port, ros_env, start_node, stop_process
from optas.ros.simulator import default_urdf

pytestmark = pytest.mark.filterwarnings("ignore:notifyAll:DeprecationWarning")  # inside Debian's rospy

FIG8 = "optas.ros.figure_eight:FigureEightController"
JOINTS = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
HZ = 50.0


class Collector:
    """Every message on a topic with its arrival time."""

    def __init__(self, topic, msg_type):
        self.items = []
        self._lock = threading.Lock()
        self.sub = rospy.Subscriber(topic, msg_type, self._cb, queue_size=1000)

    def _cb(self, msg):
        with self._lock:
            self.items.append((time.monotonic(), msg))

    def clear(self):
        with self._lock:
            self.items = []

    def msgs(self):
        with self._lock:
            return [m for _, m in self.items]

    def count_since(self, t):
        with self._lock:
            return sum(1 for s, _ in self.items if s >= t)

    def close(self):
        self.sub.unregister()


def wait_until(pred, timeout=10.0, period=0.05):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = pred()
        if value:
            return value
        time.sleep(period)
    return pred()


def wait_for(pred, what, timeout=10.0, period=0.05, details=None):
    """``pred()``'s first true value; fails saying what was awaited, for how long, and ``details()`` if given."""
    value = wait_until(pred, timeout, period)
    assert value, f"waited {timeout:g} s for {what}, in vain" + (f"; {details()}" if details else "")
    return value


def status(node):
    return json.loads(rospy.wait_for_message(f"/{node}/status", String, timeout=5.0).data)


def wait_status(node, pred, timeout=8.0):
    last = {}

    def check():
        nonlocal last
        last = status(node)
        return pred(last)

    wait_until(check, timeout, period=0.2)
    return last


class PyBulletFK:
    """This test's own forward kinematics: PyBullet, link frame origin of the iiwa's last link."""

    def __init__(self):
        import pybullet as pb

        self.pb = pb
        self.cid = pb.connect(pb.DIRECT)
        self.body = pb.loadURDF(default_urdf(), useFixedBase=True, physicsClientId=self.cid)
        self.idx = {pb.getJointInfo(self.body, i, physicsClientId=self.cid)[1].decode(): i
                    for i in range(pb.getNumJoints(self.body, physicsClientId=self.cid))}
        self.ee = pb.getNumJoints(self.body, physicsClientId=self.cid) - 1

    def __call__(self, names, positions):
        for n, q in zip(names, positions):
            self.pb.resetJointState(self.body, self.idx[n], q, physicsClientId=self.cid)
        return np.array(self.pb.getLinkState(self.body, self.ee, computeForwardKinematics=True,
                                             physicsClientId=self.cid)[4])

    def close(self):
        self.pb.disconnect(physicsClientId=self.cid)


SEC_CONTROLLER = '''
import pathlib
pathlib.Path({marker!r}).write_text("ran")  # proof that this module's top-level code ran
import optas
from optas.templates import Manager, ROSController


class Tiny(ROSController):
    """No state topics: always ready. One QP variable."""

    def setup_solver(self):
        task = optas.TaskModel("y", 1, time_derivs=[0])
        b = optas.OptimizationBuilder(T=1, tasks=[task])
        b.add_cost_term("c", optas.sumsqr(b.get_model_state("y", 0) - 1.0))
        return optas.CasADiSolver(b.build()).setup("qrqp", {{"print_iter": False, "print_header": False,
                                                            "print_info": False}})

    def is_ready(self):
        return True

    def reset(self):
        pass

    def get_target(self):
        return self.solution["y/y"]


class Other(Tiny):
    pass


class Plain(Manager):
    def setup_solver(self):
        return None

    def is_ready(self):
        return True

    def reset(self):
        pass

    def get_target(self):
        return [0.0]
'''


def _security_tree(tmp_path_factory):
    """Files for sec_host: code it may load, code it must not, configurations good and bad; markers say what ran.

    sec_host allows: the package ``sec_pkg`` (--allow), the class ``sec_ok:Tiny`` (the ~allowed parameter)
    and the directory ``allowed`` (--allow-dir). Modules on its PYTHONPATH outside that list, files outside
    ``allowed``, and links or ``..`` out of it must never run.
    """
    t = type("SecurityTree", (), {})()
    t.allowed, t.outside, t.pkgs, t.markers = (tmp_path_factory.mktemp(n) for n in
                                               ("sec-allowed", "sec-outside", "sec-pkgs", "sec-markers"))

    def code(path, marker):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(SEC_CONTROLLER.format(marker=str(t.markers / marker)))

    code(t.pkgs / "sec_evil.py", "sec_evil")
    code(t.pkgs / "sec_pkgevil.py", "sec_pkgevil")  # shares a prefix with the allowed sec_pkg
    (t.pkgs / "sec_pkg").mkdir()
    (t.pkgs / "sec_pkg" / "__init__.py").write_text("")
    code(t.pkgs / "sec_pkg" / "ctrl.py", "sec_pkg.ctrl")
    code(t.pkgs / "sec_ok.py", "sec_ok")
    code(t.allowed / "good.py", "good")
    code(t.outside / "evil.py", "outside_evil")
    (t.allowed / "link.py").symlink_to(t.outside / "evil.py")
    (t.allowed / "linkdir").symlink_to(t.outside, target_is_directory=True)
    (t.allowed / "ok.yaml").write_text("hz: 20\n")
    (t.outside / "c.yaml").write_text("hz: 20\n")
    (t.allowed / "c_link.yaml").symlink_to(t.outside / "c.yaml")
    (t.allowed / "big.yaml").write_text("hz: 20\nk: [" + "1, " * 30000 + "1]\n")  # 90 kB
    (t.allowed / "bomb.yaml").write_text("hz: 20\na: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
        f"{n}: &{n} [{', '.join([f'*{p}'] * 9)}]\n" for p, n in zip("abcdefg", "bcdefgh")))
    (t.allowed / "tag.yaml").write_text(f"hz: 20\nx: !!python/object/apply:os.system [touch {t.markers}/yaml_tag]\n")
    return t


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    logs = tmp_path_factory.mktemp("ros-logs")
    controllers = tmp_path_factory.mktemp("controllers")  # the only directory fault_host may load files from
    sec = _security_tree(tmp_path_factory)
    core = Roscore(log=open(logs / "roscore.log", "w")).start()
    saved = {k: os.environ.get(k) for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME", "ROS_HOSTNAME")}
    os.environ.pop("ROS_HOSTNAME", None)
    os.environ.update({k: core.env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME")})
    rospy.init_node("optas_test", anonymous=True, disable_signals=True)
    logging.getLogger("rospy").setLevel(logging.WARNING)  # keep connection chatter out of failure reports
    rospy.set_param("/sec_host/allowed", ["sec_ok:Tiny"])  # read once, when sec_host starts
    fake = ["joint_states:=/fake/joint_states", "joint_commands:=/fake/joint_commands", "target:=/fake/target",
            "figure_eight/reference:=/fake/reference"]
    procs = {
        "sim": start_node("optas.ros.simulator", ["--initial-positions", *map(str, HOME)], core.env,
                          open(logs / "sim.log", "w")),
        "host": start_node("optas.ros.host", ["--hz", str(HZ)], core.env, open(logs / "host.log", "w")),
        "fault": start_node("optas.ros.host", ["--name", "fault_host", "--hz", str(HZ), "--allow-dir", str(controllers),
                                               *fake], core.env, open(logs / "fault.log", "w")),
        "sec": start_node("optas.ros.host", ["--name", "sec_host", "--allow", "sec_pkg",
                                             "--allow-dir", str(sec.allowed), "target:=/sec/target"],
                          dict(core.env, PYTHONPATH=str(sec.pkgs)), open(logs / "sec.log", "w")),
    }
    for srv in ("/optas_host/load", "/fault_host/load", "/sec_host/load"):
        rospy.wait_for_service(srv, timeout=30.0)
    rospy.wait_for_message("/joint_states", JointState, timeout=30.0)
    g = type("Graph", (), {"core": core, "procs": procs, "logs": logs, "controllers": controllers, "sec": sec})()
    yield g
    codes = {name: stop_process(p) for name, p in procs.items()}
    core.stop()
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    assert codes == {"sim": 0, "host": 0, "fault": 0, "sec": 0}, f"nodes did not stop cleanly on SIGINT: {codes}"


def test_venv_sees_rospy_without_shadowing_our_packages():
    import casadi
    import yaml

    for mod in (np, casadi, yaml, rospy):
        assert os.path.exists(mod.__file__)
    for mod in (np, casadi, yaml):
        assert not mod.__file__.startswith("/usr/lib/python3/"), f"{mod.__name__} comes from Debian: {mod.__file__}"
    assert sys.path.index("/usr/lib/python3/dist-packages") > max(
        i for i, p in enumerate(sys.path) if p.endswith("site-packages") and "dist-packages" not in p)


def test_controller_tracks_figure_eight_in_pybullet(graph, capsys):
    states, refs, cmds = (Collector("/joint_states", JointState), Collector("/figure_eight/reference", PointStamped),
                          Collector("/joint_commands", JointState))
    ok, text = client.load(FIG8, hz=HZ)
    assert ok, text
    t0 = time.monotonic()
    wait_for(lambda: refs.count_since(0) > 0, "a first message on /figure_eight/reference after loading", 10.0)
    t_start = time.monotonic()
    time.sleep(6.5)  # a little more than one period (6 s) of the figure of eight
    t_end = time.monotonic()
    n_cmds = cmds.count_since(t_start) - cmds.count_since(t_end)
    ok, text = client.unload()
    assert ok, text
    for c in (states, refs, cmds):
        c.close()

    js = states.msgs()
    stamps = np.array([m.header.stamp.to_sec() for m in js])
    fk = PyBulletFK()
    errors, ref_pts, ee_pts = [], [], []
    for r in refs.msgs():
        s = r.header.stamp.to_sec()
        if s > stamps[-1]:
            continue
        m = js[int(np.argmin(np.abs(stamps - s)))]
        p = fk(m.name, m.position)
        ref = np.array([r.point.x, r.point.y, r.point.z])
        errors.append(np.linalg.norm(p - ref))
        ref_pts.append(ref)
        ee_pts.append(p)
    fk.close()
    errors, ref_pts, ee_pts = np.array(errors), np.array(ref_pts), np.array(ee_pts)
    rate = n_cmds / (t_end - t_start)
    with capsys.disabled():
        print(f"\n[ros] figure-eight tracking over {len(errors)} samples (PyBullet FK of /joint_states): "
              f"mean {1e3 * errors.mean():.1f} mm, max {1e3 * errors.max():.1f} mm; "
              f"commands received at {rate:.1f} Hz (target {HZ:g} Hz); load+first cycle {t_start - t0:.2f} s")
    assert len(errors) > 200
    # the reference really is a figure of eight (y ±0.15 m, z ±0.08 m), and the arm really followed it
    assert np.ptp(ref_pts[:, 1]) > 0.25 and np.ptp(ref_pts[:, 2]) > 0.12
    assert np.ptp(ee_pts[:, 1]) > 0.25 and np.ptp(ee_pts[:, 2]) > 0.12
    assert errors.mean() < 0.015 and errors.max() < 0.03
    assert rate > 0.8 * HZ


def test_load_unload_reload(graph):
    cmds = Collector("/joint_commands", JointState)
    ok, text = client.load(FIG8)
    assert ok and "50 Hz" in text, text
    wait_for(lambda: cmds.count_since(0) > 10, "10 commands on /joint_commands after loading", 10.0)
    ok, text = client.unload()
    assert ok and "unloaded" in text
    time.sleep(0.2)
    t = time.monotonic()
    time.sleep(0.5)
    assert cmds.count_since(t) == 0, "commands kept coming after unload"
    assert client.unload() == (False, "no manager loaded")

    ok, text = client.load("no_such_module_xyz:Thing")
    assert not ok and "no_such_module_xyz" in text and "not allowed" in text, text
    ok, text = client.load("optas.ros.figure_eight:NoSuchClass")
    assert not ok and "has no attribute 'NoSuchClass'" in text, text
    ok, text = client.load("optas.ros.figure_eight:figure_eight")
    assert not ok and "ROSController" in text, text

    t = time.monotonic()
    ok, text = client.load(FIG8)
    assert ok, text
    wait_for(lambda: cmds.count_since(t) > 10, "10 commands on /joint_commands after the reload", 10.0)
    ok, text = client.load(FIG8)  # loading over a loaded manager replaces it
    assert ok and "replaced" in text
    assert client.unload()[0]
    cmds.close()
    st = status("optas_host")
    assert st["manager"] == "" and st["failures"] == 0 and st["refused"] >= 1, st


def _fake_state(names, positions):
    return JointState(name=list(names), position=list(positions), velocity=[0.0] * len(names))


def test_joint_states_by_name_missing_joint_and_nan(graph):
    pub = rospy.Publisher("/fake/joint_states", JointState, queue_size=10)
    cmds = Collector("/fake/joint_commands", JointState)
    ok, text = client.load(FIG8, host="/fault_host")
    assert ok, text
    wait_for(lambda: pub.get_num_connections() > 0, "fault_host's controller to subscribe to /fake/joint_states", 5.0)

    # 1. a joint never received: the controller waits and says which one, nothing is commanded
    partial = [(n, q) for n, q in zip(JOINTS, HOME) if n != "lbr_iiwa_joint_3"]
    for _ in range(20):
        pub.publish(_fake_state(*zip(*partial)))
        time.sleep(0.02)
    st = wait_status("fault_host", lambda s: "lbr_iiwa_joint_3" in s["waiting_for"])
    assert "lbr_iiwa_joint_3" in st["waiting_for"], st
    assert cmds.count_since(0) == 0 and st["failures"] == 0

    # 2. every joint, in reverse order: mapped by name
    for _ in range(25):
        pub.publish(_fake_state(JOINTS[::-1], HOME[::-1]))
        time.sleep(0.02)
    wait_for(lambda: cmds.count_since(0) > 5, "5 commands on /fake/joint_commands once every joint was sent", 5.0,
             details=lambda: status("fault_host"))
    first = cmds.msgs()[0]
    got = dict(zip(first.name, first.position))
    assert all(abs(got[n] - q) < 0.11 for n, q in zip(JOINTS, HOME)), got  # one cycle's step from the state

    # 3. a later message lacking a joint: reported by name, the last value is kept, no crash
    for _ in range(10):
        pub.publish(_fake_state(*zip(*partial)))
        time.sleep(0.02)
    st = wait_status("fault_host", lambda s: s.get("incomplete_msgs", {}).get("joint_states", 0) >= 1)
    assert "lbr_iiwa_joint_3" in st["last_incomplete"], st

    # 4. NaN: rejected, counted, reported; never turned into a command
    bad = list(HOME)
    bad[1] = float("nan")
    for _ in range(5):
        pub.publish(_fake_state(JOINTS, bad))
        time.sleep(0.02)
    st = wait_status("fault_host", lambda s: s.get("rejected_msgs", {}).get("joint_states", 0) >= 5)
    assert st["rejected_msgs"]["joint_states"] >= 5, st
    assert st["failures"] == 0 and graph.procs["fault"].poll() is None
    assert all(all(math.isfinite(v) for v in m.position) for m in cmds.msgs())

    # 5. an absurd size (10^6 positions): rejected before the manager sees it, counted with the NaN ones
    nan_rejected = st["rejected_msgs"]["joint_states"]
    pub.publish(JointState(name=JOINTS, position=[0.0] * 10**6))
    st = wait_status("fault_host", lambda s: s["oversize_msgs"].get("joint_states", 0) >= 1)
    assert st["oversize_msgs"] == {"joint_states": 1}, st
    assert "position: 1000000 entries (at most 100000)" in st["last_oversize"], st
    assert st["rejected_msgs"]["joint_states"] == nan_rejected + 1, st
    assert st["failures"] == 0 and graph.procs["fault"].poll() is None
    assert all(len(m.position) == 7 for m in cmds.msgs())
    assert client.unload("/fault_host")[0]
    cmds.close()
    pub.unregister()
    assert "rejected a message on 'joint_states' with NaN/inf in position" in (graph.logs / "fault.log").read_text()


def test_simulator_commands_and_rejections(graph):
    cmd = rospy.Publisher("/joint_commands", JointState, queue_size=10)
    wait_for(lambda: cmd.get_num_connections() > 0, "the simulator to subscribe to /joint_commands", 5.0)
    before = status("optas_sim")

    def joint(name):
        m = rospy.wait_for_message("/joint_states", JointState, timeout=5.0)
        assert all(math.isfinite(v) for v in m.position)
        return dict(zip(m.name, m.position))[name]

    # position command for one joint only, by name
    cmd.publish(JointState(name=["lbr_iiwa_joint_1"], position=[0.4]))
    wait_for(lambda: abs(joint("lbr_iiwa_joint_1") - 0.4) < 0.02, "joint 1 to reach 0.4 rad", 5.0,
             details=lambda: f"joint 1 at {joint('lbr_iiwa_joint_1'):.3f} rad")
    # velocity command: joint 7 turns at 0.5 rad/s while commands keep coming
    q7 = joint("lbr_iiwa_joint_7")
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.0:
        cmd.publish(JointState(name=["lbr_iiwa_joint_7"], velocity=[0.5]))
        time.sleep(0.05)
    moved = joint("lbr_iiwa_joint_7") - q7
    assert 0.3 < moved < 0.7, moved
    # torque command: zero torques, the arm sags under gravity
    q2 = joint("lbr_iiwa_joint_2")
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.4:
        cmd.publish(JointState(name=JOINTS, effort=[0.0] * 7))
        time.sleep(0.05)
    assert abs(joint("lbr_iiwa_joint_2") - q2) > 0.05
    # rejected: NaN, unknown joint, length mismatch, an absurd size (10^6 positions)
    cmd.publish(JointState(name=JOINTS, position=[float("nan")] + list(HOME[1:])))
    cmd.publish(JointState(name=["no_such_joint"], position=[0.0]))
    cmd.publish(JointState(name=JOINTS, position=[0.0, 0.0]))
    cmd.publish(JointState(name=JOINTS, position=[0.0] * 10**6))
    st = wait_status("optas_sim", lambda s: s["commands_rejected"] >= before["commands_rejected"] + 4)
    assert st["commands_rejected"] >= before["commands_rejected"] + 4, st
    log = (graph.logs / "sim.log").read_text()
    assert "non-finite position for joint(s) lbr_iiwa_joint_1" in log and "'no_such_joint'" in log
    assert "names but 2 position" in log and "1000000 position entries, more than the robot's 7 joints" in log
    # back home
    cmd.publish(JointState(name=JOINTS, position=list(HOME)))
    wait_for(lambda: abs(joint("lbr_iiwa_joint_2") - HOME[1]) < 0.02, "joint 2 back home", 5.0,
             details=lambda: f"joint 2 at {joint('lbr_iiwa_joint_2'):.3f} rad, home {HOME[1]}")
    cmd.unregister()


FAULTY = '''
import optas
from optas.templates import ROSController


class Tiny(ROSController):
    """No state topics: always ready. One QP variable."""

    def setup_solver(self):
        task = optas.TaskModel("y", 1, time_derivs=[0])
        b = optas.OptimizationBuilder(T=1, tasks=[task])
        y = b.get_model_state("y", 0)
        b.add_cost_term("c", optas.sumsqr(y - 1.0))
        self.constrain(b, y)
        return optas.CasADiSolver(b.build()).setup("ipopt", {"print_time": False, "ipopt.print_level": 0,
                                                             "ipopt.max_iter": 20})

    def constrain(self, b, y):
        pass

    def is_ready(self):
        return True

    def reset(self):
        pass

    def get_target(self):
        return self.solution["y/y"]


class RaisingController(Tiny):
    def solve(self):
        raise RuntimeError("boom in solve")


class InfeasibleController(Tiny):
    def constrain(self, b, y):
        b.add_geq_inequality_constraint("lo", y * y, 4.0)
        b.add_leq_inequality_constraint("hi", y * y, 1.0)
'''


def test_failing_controllers_are_reported_and_unloadable(graph):
    path = graph.controllers / "faulty.py"
    path.write_text(FAULTY)
    targets = Collector("/fake/target", Float64MultiArray)

    ok, text = client.load(f"{path}:RaisingController", host="/fault_host")
    assert ok, text
    st = wait_status("fault_host", lambda s: s["failures"] >= 5)
    assert st["failures"] >= 5 and "boom in solve" in st["last_error"], st
    assert client.load(f"{path}:RaisingController", host="/fault_host")[0]  # still serving: reload works
    ok, text = client.unload("/fault_host")
    assert ok, text

    ok, text = client.load(f"{path}:InfeasibleController", host="/fault_host")
    assert ok, text
    st = wait_status("fault_host", lambda s: s["failures"] >= 2)
    assert "SolveFailedError" in st["last_error"] and st["cycles"] == 0, st
    assert client.unload("/fault_host")[0]
    assert targets.count_since(0) == 0, "a failed solve's target was published"
    targets.close()
    log = (graph.logs / "fault.log").read_text()
    assert "Traceback" in log and "boom in solve" in log


PLANNER = '''
import numpy as np
import optas
from sensor_msgs.msg import JointState
from optas.templates import ROSPlanner
from optas.ros.simulator import default_urdf


class JointPlanner(ROSPlanner):
    """Plan a smooth joint-space move of joint 1 by +0.3 rad from the current state (T=20)."""

    state_listener = {"joint_states": JointState}

    def setup_solver(self):
        robot = optas.RobotModel(urdf_filename=default_urdf(), time_derivs=[0, 1])
        self.name = robot.get_name()
        self.joint_names = list(robot.actuated_joint_names)
        T, self.duration_s = 20, float(self.config.get("duration", 1.0))
        b = optas.OptimizationBuilder(T=T, robots=[robot])
        qc = b.add_parameter("qc", robot.ndof)
        qg = b.add_parameter("qg", robot.ndof)
        b.fix_configuration(self.name, qc)
        b.add_equality_constraint("goal", b.get_model_state(self.name, -1), qg)
        b.integrate_model_states(self.name, 1, self.duration_s / (T - 1))
        b.add_cost_term("v", optas.sumsqr(b.get_model_states(self.name, 1)))
        self.set_duration(self.duration_s)
        return optas.CasADiSolver(b.build()).setup("qrqp", {"print_iter": False, "print_header": False,
                                                           "print_info": False})

    def reset(self):
        qc = self.get_joint_positions(self.joint_names)
        self.solver.reset_parameters({"qc": qc, "qg": qc + np.r_[0.3, np.zeros(6)]})

    def get_target(self):
        return self.solution[f"{self.name}/q"]
'''


def test_planner_plans_on_request_and_streams(graph):
    path = graph.controllers / "planner.py"
    path.write_text(PLANNER)
    pub = rospy.Publisher("/fake/joint_states", JointState, queue_size=10)
    cmds = Collector("/fake/joint_commands", JointState)
    ok, text = client.load(f"{path}:JointPlanner", host="/fault_host")
    assert ok, text
    wait_for(lambda: pub.get_num_connections() > 0, "the planner to subscribe to /fake/joint_states", 5.0)
    for _ in range(10):
        pub.publish(_fake_state(JOINTS, HOME))
        time.sleep(0.02)
    ok, text = client.plan("/fault_host")
    assert ok and "streaming 1 s" in text, text
    time.sleep(1.6)
    msgs = cmds.msgs()
    assert 30 <= len(msgs) <= 70, len(msgs)  # 1 s at 50 Hz
    first, last = (dict(zip(m.name, m.position)) for m in (msgs[0], msgs[-1]))
    assert abs(first["lbr_iiwa_joint_1"] - HOME[0]) < 0.03
    assert abs(last["lbr_iiwa_joint_1"] - (HOME[0] + 0.3)) < 1e-6
    assert abs(last["lbr_iiwa_joint_4"] - HOME[3]) < 1e-6
    assert client.unload("/fault_host")[0]
    assert client.plan("/fault_host")[0] is False
    cmds.close()
    pub.unregister()


def _markers(sec):
    return sorted(p.name for p in sec.markers.iterdir())


def _keeps_running(node, spec):
    """The host still runs ``spec`` and its cycles still advance."""
    st = status(node)
    assert st["manager"] == spec, st
    later = wait_status(node, lambda s: s["cycles"] > st["cycles"], timeout=5.0)
    assert later["manager"] == spec and later["cycles"] > st["cycles"], (st, later)


def test_host_loads_only_what_its_operator_allowed(graph):
    sec = graph.sec
    a, o = sec.allowed, sec.outside
    st0 = status("sec_host")
    assert "sec_pkg" in st0["allowed"] and "sec_ok:Tiny" in st0["allowed"] and str(a) in st0["allowed"], st0
    # allowed: a file in the allowed directory, a module under --allow sec_pkg, a class from ~allowed
    for spec, marker in ((f"{a}/good.py:Tiny", "good"), ("sec_pkg.ctrl:Tiny", "sec_pkg.ctrl"),
                         ("sec_ok:Tiny", "sec_ok")):
        ok, text = client.load(spec, host="/sec_host")
        assert ok and "loaded controller" in text, text
        assert marker in _markers(sec), (spec, _markers(sec))  # the markers do appear when code runs
    assert _markers(sec) == ["good", "sec_ok", "sec_pkg.ctrl"]

    refusals = [
        "sec_evil:Tiny",  # on the host's sys.path, not in the list: importing it would run it
        "sec_evil",
        "sec_pkgevil:Tiny",  # the prefix sec_pkg must not admit sec_pkgevil
        "sec_ok:Other",  # only sec_ok:Tiny is allowed
        "os:system",
        "optas.templates:ROSController",
        f"{o}/evil.py:Tiny",  # outside the allowed directory
        f"{a}/../{o.name}/evil.py:Tiny",  # a '..' escape
        f"{a}/link.py:Tiny",  # a symlink out of it
        f"{a}/linkdir/evil.py:Tiny",  # a symlinked directory out of it
        "/etc/passwd:X",
    ]
    for spec in refusals:
        ok, text = client.load(spec, host="/sec_host")
        assert not ok and text.startswith(f"refused {spec!r}: ") and "is not allowed" in text, text
        assert "--allow MODULE[:Class]" in text and "--allow-dir DIR" in text and str(a) in text, text
    assert _markers(sec) == ["good", "sec_ok", "sec_pkg.ctrl"], "refused code ran"
    st = wait_status("sec_host", lambda s: s["refused"] == st0["refused"] + len(refusals))
    assert st["refused"] == st0["refused"] + len(refusals) and "/etc/passwd" in st["last_refused"], st
    _keeps_running("sec_host", "sec_ok:Tiny")  # a refused request does not touch the running controller

    # allowed code that names no controller: an error (not a refusal), and the controller still runs
    (a / "plain.py").write_text(SEC_CONTROLLER.format(marker=str(sec.markers / "plain")))
    ok, text = client.load(f"{a}/plain.py:Plain", host="/sec_host")
    assert not ok and "could not load" in text and "ROSController" in text, text
    _keeps_running("sec_host", "sec_ok:Tiny")
    assert status("sec_host")["refused"] == st["refused"]
    log = (graph.logs / "sec.log").read_text()
    assert "refused 'sec_evil:Tiny'" in log and "requested by /optas_test" in log
    assert client.unload("/sec_host")[0]


def test_host_reads_configs_only_from_allowed_places_within_bounds(graph):
    sec = graph.sec
    a, o = sec.allowed, sec.outside
    spec = f"{a}/good.py:Tiny"
    ok, text = client.load(spec, config=str(a / "ok.yaml"), host="/sec_host")
    assert ok and "20 Hz" in text, text
    st0 = status("sec_host")
    bad = [(o / "c.yaml", "not in an allowed directory"),
           (f"{a}/../{o.name}/c.yaml", "not in an allowed directory"),
           (a / "c_link.yaml", "not in an allowed directory"),
           ("/etc/hostname", "not in an allowed directory"),
           (a / "big.yaml", "bytes, more than the 65536 bytes a configuration may have"),
           (a / "bomb.yaml", "more than 100000 values once its aliases are expanded"),
           (a / "tag.yaml", "no tag may construct an object"),
           (a / "missing.yaml", "not found")]
    for config, why in bad:
        ok, text = client.load(f"{a}/good.py:Tiny", config=str(config), hz=30, host="/sec_host")
        assert not ok and text.startswith(f"refused {spec!r}: ") and why in text, (config, text)
    for hz in (1e9, float("nan"), float("inf"), -5.0):
        ok, text = client.load(spec, hz=hz, host="/sec_host")
        assert not ok and "hz" in text and "outside (0, 1000] Hz" in text, (hz, text)
    assert "yaml_tag" not in _markers(sec), "a YAML tag ran a command"
    st = wait_status("sec_host", lambda s: s["refused"] == st0["refused"] + len(bad) + 4)
    assert st["refused"] == st0["refused"] + len(bad) + 4 and st["hz"] == 20.0, st
    _keeps_running("sec_host", spec)
    assert client.unload("/sec_host")[0]


def test_host_start_up_flags(graph, tmp_path):
    """--manager/--config are the operator's (allowed), --no-examples drops the examples, and a directory
    everyone may write to stops the host at start-up."""
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    boot, config = tmp_path / "boot.py", tmp_path / "boot.yaml"
    boot.write_text(SEC_CONTROLLER.format(marker=str(tmp_path / "boot_ran")))
    config.write_text("hz: 20\n")
    logs = {n: tmp_path / f"{n}.log" for n in ("bad", "boot")}
    procs = {"bad": start_node("optas.ros.host", ["--name", "bad_host", "--allow-dir", str(shared)], graph.core.env,
                               open(logs["bad"], "w")),
             "boot": start_node("optas.ros.host", ["--name", "boot_host", "--no-examples", "--manager", f"{boot}:Tiny",
                                                   "--config", str(config), "target:=/boot/target"], graph.core.env,
                                open(logs["boot"], "w"))}
    try:
        assert procs["bad"].wait(timeout=60) == 2, logs["bad"].read_text()
        assert f"refusing to allow directory {shared}: {shared} is writable by every user" in logs["bad"].read_text()
        rospy.wait_for_service("/boot_host/load", timeout=30.0)
        st = wait_status("boot_host", lambda s: s["cycles"] > 0, timeout=10.0)
        assert st["manager"] == f"{boot}:Tiny" and st["hz"] == 20.0 and st["cycles"] > 0, st
        assert (tmp_path / "boot_ran").exists()
        assert "optas.ros.figure_eight" not in st["allowed"], st
        for spec in (FIG8, f"{boot}:Other"):
            ok, text = client.load(spec, host="/boot_host")
            assert not ok and "is not allowed" in text, text
        _keeps_running("boot_host", f"{boot}:Tiny")
        assert stop_process(procs["boot"]) == 0, logs["boot"].read_text()
    finally:
        for p in procs.values():
            stop_process(p)


def test_nodes_wait_for_the_master_then_connect(tmp_path):
    port = free_port()
    env = ros_env(f"http://127.0.0.1:{port}", str(tmp_path / "ros_home"))
    logs = {n: tmp_path / f"{n}.log" for n in ("host", "sim")}
    procs = {"host": start_node("optas.ros.host", ["--name", "late_host"], env, open(logs["host"], "w")),
             "sim": start_node("optas.ros.simulator", ["--name", "late_sim", "joint_states:=/late/joint_states"],
                               env, open(logs["sim"], "w"))}
    try:
        wait_for(lambda: all("waiting for the ROS master" in p.read_text() for p in logs.values()),
                 "both nodes to say they wait for the master", 20.0,
                 details=lambda: {n: p.read_text() for n, p in logs.items()})
        assert all(p.poll() is None for p in procs.values())
        with Roscore(port=port, ros_home=str(tmp_path / "ros_home")) as core:
            master = rosgraph.Master("/optas_test_probe", master_uri=core.uri)

            def connected():
                try:
                    master.lookupService("/late_host/load")
                except Exception:  # noqa: BLE001 - not registered yet
                    return False
                return any(t == "/late/joint_states" for t, _ in master.getPublishedTopics(""))

            wait_for(connected, "/late_host/load and /late/joint_states on the late master", 20.0,
                     details=lambda: {n: p.read_text() for n, p in logs.items()})
            assert all("is up" in p.read_text() for p in logs.values())
            codes = {n: stop_process(p) for n, p in procs.items()}
            assert codes == {"host": 0, "sim": 0}, codes
    finally:
        for p in procs.values():
            stop_process(p)


def test_ros_demo_command(tmp_path):
    port = free_port()
    env = ros_env(f"http://127.0.0.1:{port}", str(tmp_path / "ros_home"))
    exe = Path(sys.executable).with_name("optas")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "optas.cli"]
    out = subprocess.run(cmd + ["ros-demo", "--duration", "3"], env=env, capture_output=True, text=True, timeout=90)
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"started roscore at http://127.0.0.1:{port}" in out.stdout
    assert "tracking error" in out.stdout and "controller rate" in out.stdout and "stopped roscore" in out.stdout
    assert not rosgraph.is_master_online(master_uri=f"http://127.0.0.1:{port}")
