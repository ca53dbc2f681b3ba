"""Shared pieces of the ROS nodes: importing rospy, waiting for the master, the LoadManager service type."""

from __future__ import annotations

import os
import sys
import time
from typing import Any, Optional

INSTALL_HINT = (
    "ROS 1's Python packages are not importable. On Debian 12: "
    "apt-get install -y --no-install-recommends python3-rospy python3-roslaunch python3-rosmaster "
    "python3-sensor-msgs python3-std-srvs python3-rostopic python3-rosnode; from a virtual environment "
    "that is not Debian's python, also add a file site-packages/debian-dist.pth containing "
    "/usr/lib/python3/dist-packages (make setup does this)."
)


def import_rospy() -> Any:
    """Import and return ``rospy``, or raise ``ImportError`` saying how to install ROS."""
    try:
        import rospy  # noqa: F401
    except ImportError as e:
        raise ImportError(f"{INSTALL_HINT} ({e})") from None
    return rospy


def master_uri() -> str:
    """The ROS master URI this process will use (``ROS_MASTER_URI``, default ``http://localhost:11311``)."""
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311")


def wait_for_master(node_name: str, timeout: Optional[float] = None, period: float = 0.5) -> bool:
    """Block until the ROS master answers, saying so on stderr every few seconds.

    Returns ``False`` on timeout (``None``: wait forever).
    """
    import rosgraph

    t0 = time.monotonic()
    last_said = None
    while not rosgraph.is_master_online():
        now = time.monotonic()
        if last_said is None or now - last_said >= 5.0:
            print(f"[{node_name}] waiting for the ROS master at {master_uri()} ...", file=sys.stderr, flush=True)
            last_said = now
        if timeout is not None and now - t0 > timeout:
            return False
        time.sleep(period)
    if last_said is not None:
        print(f"[{node_name}] ROS master at {master_uri()} is up after {time.monotonic() - t0:.1f} s",
              file=sys.stderr, flush=True)
    return True


# ------------------------------------------------------------- service types

#: The ``~load`` service of :mod:`optas.ros.host`.
LOAD_MANAGER_SRV = """\
# module: "package.module:Class", "package.module.Class" or "path/to/file.py:Class"
#         (without a class, the one ROSController/ROSPlanner subclass the module defines)
string module
# config: a YAML configuration file for the manager ('' for none)
string config
# hz: rate of a controller (0: the config's 'hz', else the host's ~hz parameter)
float64 hz
---
bool success
string message
"""

_srv_cache: dict = {}


def load_manager_srv() -> Any:
    """The ``optas/LoadManager`` service class, generated with genpy from :data:`LOAD_MANAGER_SRV`.

    No Debian package ships a service whose request carries a string (std_srvs
    has ``Empty``, ``SetBool``, ``Trigger``), so the type is generated at run
    time, as ``catkin`` would at build time, with ROS's own generators
    (``genmsg``/``genpy``, dependencies of ``rospy``).
    """
    if "LoadManager" in _srv_cache:
        return _srv_cache["LoadManager"]
    import genmsg
    import genmsg.gentools
    import genmsg.msg_loader
    import genpy.dynamic

    full_name = "optas/LoadManager"
    context = genmsg.MsgContext.create_default()
    spec = genmsg.msg_loader.load_srv_from_string(context, LOAD_MANAGER_SRV, full_name)
    request_text, response_text = LOAD_MANAGER_SRV.split("---\n")
    request = genpy.dynamic.generate_dynamic(f"{full_name}Request", request_text)[f"{full_name}Request"]
    response = genpy.dynamic.generate_dynamic(f"{full_name}Response", response_text)[f"{full_name}Response"]
    md5 = genmsg.gentools.compute_md5(context, spec)

    cls = type("LoadManager", (object,), {
        "_type": full_name, "_md5sum": md5, "_request_class": request, "_response_class": response,
        "__doc__": LOAD_MANAGER_SRV,
    })
    _srv_cache["LoadManager"] = cls
    return cls
