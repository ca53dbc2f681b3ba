"""The ``optas`` command: ``optas demo [NAME]``, ``optas demo --list``, ``optas info ROBOT``,
``optas view ROBOT.urdf``."""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Dict, List, Optional, Tuple


def _robot_file(robot: str) -> str:
    """``robot`` itself when it is a file, else the path of the shipped robot of that name (``optas.robots``)."""
    import os

    if os.path.exists(robot) or robot.endswith((".urdf", ".xacro", ".xml")):
        return robot  # RobotModel names a missing file in its error
    from .robots import path

    return path(robot)


def _info(robot_or_path: str) -> int:
    from .exceptions import UnknownRobotError
    from .models import RobotModel

    try:
        path = _robot_file(robot_or_path)
    except UnknownRobotError as e:
        print(f"optas info: {e}", file=sys.stderr)
        return 2
    robot = RobotModel(urdf_filename=path) if not path.endswith(".xacro") else RobotModel(xacro_filename=path)
    tree = robot._tree
    print(f"robot {robot.get_name()!r} from {path}")
    print(f"degrees of freedom: {robot.ndof}")
    print(f"root link: {robot.get_root_link()}")
    print("joints:")
    for j in tree.joints.values():
        extra = ""
        if j.is_moving:
            extra = f" [{j.lower:.4g}, {j.upper:.4g}] vel {j.velocity:.4g}"
        if j.mimic is not None:
            extra += f" mimics {j.mimic.joint} (×{j.mimic.multiplier:g} {j.mimic.offset:+g})"
        print(f"  {j.name:<32} {j.type:<10} {j.parent} -> {j.child}{extra}")
    print("link tree:")

    def walk(link: str, depth: int) -> None:
        print("  " + "  " * depth + link)
        for jn in tree.children.get(link, []):
            walk(tree.joints[jn].child, depth + 1)

    walk(tree.root, 0)
    return 0


def _kinematics_demo() -> int:
    import time

    import numpy as np

    from .models import RobotModel
    from .robots import path

    t0 = time.perf_counter()
    robot = RobotModel(urdf_filename=path("kuka_lwr"))
    ee = "end_effector_ball"
    pos = robot.get_global_link_position_function(ee)
    jac = robot.get_global_link_geometric_jacobian_function(ee)
    q = np.deg2rad([0, 30, 0, -90, 0, -30, 0])
    print(f"KUKA LWR 4: {robot.ndof} DoF, built in {1e3 * (time.perf_counter() - t0):.1f} ms")
    print(f"end-effector {ee!r} at q = {np.round(q, 3).tolist()}: {np.round(pos(q).full().flatten(), 4).tolist()} m")
    print(f"geometric Jacobian:\n{np.round(jac(q).full(), 3)}")
    return 0


def _example_demo(name: str) -> Callable[[List[str]], int]:
    def run(argv: List[str]) -> int:
        import importlib

        code: int = importlib.import_module(f".examples.{name}", __package__).main(argv)
        return code

    return run


def _demos() -> Dict[str, Tuple[str, Callable[[List[str]], int]]]:
    from .examples import EXAMPLES

    demos = {name: (text, _example_demo(name)) for name, text in EXAMPLES.items()}
    demos["kinematics"] = ("forward kinematics and Jacobian of the KUKA LWR 4", lambda argv: _kinematics_demo())
    return demos


def _default_demo(argv: List[str]) -> int:
    """Experiment 2, kept to about a minute: the slow IPOPT + manipulability run is left to
    ``optas demo experiment2``."""
    from .examples import experiment2

    if not any(a.startswith("--manip-solvers") for a in argv):
        quick_ones = [s for s in ("slsqp", "fast") if s in experiment2.solver_factories()]
        argv = ["--manip-solvers", ",".join(quick_ones)] + list(argv)
    return experiment2.main(argv)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the ``optas`` console script."""
    parser = argparse.ArgumentParser(prog="optas", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run an example")
    demo.add_argument("name", nargs="?", default=None,
                      help="an example (default: the paper's experiment 2, figure-of-eight tracking); "
                           "further flags such as --quick, --out DIR, --gui go to the example")
    demo.add_argument("--list", action="store_true", help="list the demos")
    info = sub.add_parser("info", help="describe a robot (URDF/xacro file, or a shipped robot's name)")
    from .robots import names as shipped

    info.add_argument("urdf", metavar="ROBOT", help=f"a URDF or xacro file, or one of {', '.join(shipped())}")
    from .visualize.cli import add_view_arguments  # light: no VTK/viser until the view runs

    add_view_arguments(sub.add_parser("view", help="serve a 3-D browser view of a robot and a plan"))
    sub.add_parser("ros-demo", add_help=False, help="figure-of-eight IK controller on ROS with a PyBullet arm")
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["demo"]:
        # Everything after the demo name (or after ``demo`` when no name is given) goes to the example,
        # so ``optas demo --out DIR`` runs the default demo with ``--out DIR``.
        tail = argv[1:]
        named = bool(tail) and not tail[0].startswith("-")
        head = argv[:2] if named else argv[:1]
        rest = tail[1:] if named else tail
        if "--list" in rest:
            head, rest = head + ["--list"], [a for a in rest if a != "--list"]
        if rest[:1] in (["-h"], ["--help"]) and not named:
            head, rest = head + rest[:1], rest[1:]
        args = parser.parse_args(head)
    else:
        args, rest = parser.parse_known_args(argv)
    if args.command == "ros-demo":
        from .ros.demo import main as ros_demo

        return ros_demo(rest)
    if args.command == "view":
        from .visualize.cli import cli_view

        return cli_view(args)
    if args.command == "info":
        return _info(args.urdf)
    demos = _demos()
    if args.list:
        from .examples import DEFAULT

        for name, (text, _) in demos.items():
            print(f"{name:<20} {text}{'  [default]' if name == DEFAULT else ''}")
        return 0
    if args.name is None:
        return _default_demo(rest)
    if args.name not in demos:
        from .exceptions import closest_names

        print(f"unknown demo {args.name!r}; closest: {closest_names(args.name, demos)}", file=sys.stderr)
        return 2
    return demos[args.name][1](rest)


if __name__ == "__main__":
    sys.exit(main())
