"""Start and stop a roscore and optas nodes as child processes (used by ``optas ros-demo`` and the tests)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from typing import IO, Dict, List, Optional, Union


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def ros_env(master_uri: str, ros_home: Optional[str] = None, ip: str = "127.0.0.1") -> Dict[str, str]:
    """A copy of ``os.environ`` pointing ROS at ``master_uri`` on loopback (and at ``ros_home`` for logs)."""
    env = dict(os.environ)
    env["ROS_MASTER_URI"] = master_uri
    env["ROS_IP"] = ip
    env.pop("ROS_HOSTNAME", None)
    if ros_home:
        env["ROS_HOME"] = ros_home
    env["PYTHONUNBUFFERED"] = "1"
    return env


def master_online(uri: str) -> bool:
    """True when a ROS master answers at ``uri``."""
    import rosgraph

    return bool(rosgraph.is_master_online(master_uri=uri))


class Roscore:
    """A ``roscore`` child process on ``host:port`` with its own ``ROS_HOME`` (a temporary directory).

    Use as a context manager, or :meth:`start` / :meth:`stop`. ``port=None``
    picks a free port.
    """

    def __init__(self, port: Optional[int] = None, host: str = "127.0.0.1", ros_home: Optional[str] = None,
                 log: Union[int, IO, None] = subprocess.DEVNULL):
        self.host = host
        self.port = int(port) if port else free_port(host)
        self.uri = f"http://{host}:{self.port}"
        self._tmp: Optional[tempfile.TemporaryDirectory] = None
        if not ros_home:
            self._tmp = tempfile.TemporaryDirectory(prefix="optas-ros-home-")
            ros_home = self._tmp.name
        self.ros_home = ros_home
        self.env = ros_env(self.uri, self.ros_home, host)
        self.log = log
        self.proc: Optional[subprocess.Popen] = None

    def start(self, timeout: float = 20.0) -> "Roscore":
        """Start roscore and wait until the master answers."""
        exe = shutil.which("roscore")
        if exe is None:
            raise FileNotFoundError("roscore not found on PATH; on Debian: apt-get install python3-roslaunch "
                                    "python3-rosmaster")
        self.proc = subprocess.Popen([exe, "-p", str(self.port)], env=self.env, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        t0 = time.monotonic()
        while not master_online(self.uri):
            if self.proc.poll() is not None:
                raise RuntimeError(f"roscore exited with code {self.proc.returncode} (port {self.port})")
            if time.monotonic() - t0 > timeout:
                self.stop()
                raise TimeoutError(f"roscore on {self.uri} did not come up within {timeout:g} s")
            time.sleep(0.1)
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop roscore (SIGINT, then SIGKILL after ``timeout``) and remove its temporary ROS_HOME."""
        if self.proc is not None:
            stop_process(self.proc, timeout)
            self.proc = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> "Roscore":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def start_node(module: str, args: List[str], env: Dict[str, str], log: Union[int, IO, None] = None,
               python: Optional[str] = None) -> subprocess.Popen:
    """Run ``python -m module args...`` as a child process in its own process group."""
    return subprocess.Popen([python or sys.executable, "-m", module, *args], env=env, stdout=log,
                            stderr=subprocess.STDOUT if log is not None else None, start_new_session=True,
                            text=True)


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT ``proc`` (a ROS node's Ctrl-C), wait up to ``timeout`` s, then SIGKILL; return its exit code."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except (ProcessLookupError, PermissionError):
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(5)
    return proc.returncode
