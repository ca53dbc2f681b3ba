"""Client of :mod:`optas.ros.host`: load, unload, plan and status, from Python or the command line.

``python -m optas.ros.client load optas.ros.figure_eight:FigureEightController [--config c.yaml] [--hz 50]``
``python -m optas.ros.client unload | plan | status  [--host /optas_host]``

The ``optas/LoadManager`` type is generated at run time (see
:func:`optas.ros._common.load_manager_srv`), so ``rosservice call`` cannot
build its request; ``unload`` and ``plan`` are ``std_srvs/Trigger`` and also
work with ``rosservice call /optas_host/unload``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import List, Optional, Tuple

from ._common import import_rospy, load_manager_srv


def _call(name: str, srv, timeout: float, *args, **kwargs):
    rospy = import_rospy()
    rospy.wait_for_service(name, timeout=timeout)
    return rospy.ServiceProxy(name, srv)(*args, **kwargs)


def load(module: str, config: str = "", hz: float = 0.0, host: str = "/optas_host",
         timeout: float = 10.0) -> Tuple[bool, str]:
    """Ask the host to load ``module`` (``package.module:Class``); returns ``(success, message)``."""
    resp = _call(f"{host}/load", load_manager_srv(), timeout, module=module, config=config, hz=float(hz))
    return bool(resp.success), str(resp.message)


def unload(host: str = "/optas_host", timeout: float = 10.0) -> Tuple[bool, str]:
    """Ask the host to unload its manager; returns ``(success, message)``."""
    from std_srvs.srv import Trigger

    resp = _call(f"{host}/unload", Trigger, timeout)
    return bool(resp.success), str(resp.message)


def plan(host: str = "/optas_host", timeout: float = 10.0) -> Tuple[bool, str]:
    """Ask the host's planner to plan and stream; returns ``(success, message)``."""
    from std_srvs.srv import Trigger

    resp = _call(f"{host}/plan", Trigger, timeout)
    return bool(resp.success), str(resp.message)


def status(host: str = "/optas_host", timeout: float = 5.0) -> dict:
    """The host's latest ``~status`` (needs an initialised rospy node in this process)."""
    rospy = import_rospy()
    from std_msgs.msg import String

    msg = rospy.wait_for_message(f"{host}/status", String, timeout=timeout)
    out: dict = json.loads(msg.data)
    return out


def main(argv: Optional[List[str]] = None) -> int:
    """Command-line client; exit code 0 on success."""
    parser = argparse.ArgumentParser(prog="python -m optas.ros.client", description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=["load", "unload", "plan", "status"])
    parser.add_argument("module", nargs="?", default="")
    parser.add_argument("--config", default="")
    parser.add_argument("--hz", type=float, default=0.0)
    parser.add_argument("--host", default="/optas_host")
    args = parser.parse_args(argv)
    rospy = import_rospy()
    if args.command == "status":
        rospy.init_node("optas_client", anonymous=True, disable_signals=True)
        print(json.dumps(status(args.host), indent=2))
        return 0
    if args.command == "load":
        if not args.module:
            parser.error("load needs a module")
        ok, text = load(args.module, args.config, args.hz, args.host)
    else:
        ok, text = (unload if args.command == "unload" else plan)(args.host)
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
