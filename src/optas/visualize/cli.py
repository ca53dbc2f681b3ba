"""``optas view ROBOT.urdf [--plan FILE]``: the browser view (and/or a PNG) from the command line."""

from __future__ import annotations

import argparse


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``optas view`` options to ``parser``."""
    parser.add_argument("urdf", help="robot description (URDF or xacro file)")
    parser.add_argument("--plan", help="plan file (.npz or .json) written by optas.visualize.save_plan; its "
                        "obstacles and the robot's collision balls, if saved, are drawn too")
    parser.add_argument("--port", type=int, default=8080, help="TCP port on 127.0.0.1 (default 8080; 0: any free port)")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to serve on (default 127.0.0.1)")
    parser.add_argument("--png", help="also render the plan (or the robot) off screen to this PNG file")
    parser.add_argument("--no-browser", action="store_true", help="only write --png; do not serve the page")
    parser.add_argument("--trace-link", help="draw the path of this link over the plan")
    parser.add_argument("--paused", action="store_true", help="start with the animation paused")


def cli_view(args: argparse.Namespace) -> int:
    """Run ``optas view`` with parsed ``args``; returns the exit code."""
    import sys

    from .browser import _load_robot, serve
    from .plan import load_plan, make_plan
    from .show import render_plan

    try:
        robot = _load_robot(args.urdf)
        plan = load_plan(args.plan) if args.plan else None
        if args.png:
            p = plan if plan is not None else make_plan(robot, [[0.0]] * robot.ndof if robot.ndof else [[]], [0.0])
            print(f"optas view: wrote {render_plan(robot, p, args.png, trace_link=args.trace_link)}")
        if args.no_browser:
            if not args.png:
                print("optas view: --no-browser without --png does nothing", file=sys.stderr)
                return 2
            return 0
        serve(robot, plan=plan, host=args.host, port=args.port, block=True, trace_link=args.trace_link,
              autoplay=not args.paused)
    except (ValueError, KeyError, FileNotFoundError, ImportError) as e:
        print(f"optas view: {e}", file=sys.stderr)
        return 2
    return 0
