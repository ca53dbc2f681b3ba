"""Helpers shared by the examples: command-line flags, output folders, progress, robots, PyBullet.

Every example module has ``run(quick=False, out=None, gui=False) -> dict`` (the
metrics the tests check) and ``main(argv=None) -> int``. Nothing here is needed
to use optas; it only keeps the examples short.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

KUKA_Q0_DEG = [0.0, 30.0, 0.0, -90.0, 0.0, -30.0, 0.0]


def kuka_lwr() -> Tuple[str, str]:
    """``(urdf path, end-effector link)`` of the paper's KUKA LWR 4, as optas ships it.

    ``$OPTAS_KUKA_URDF`` (and ``$OPTAS_KUKA_EE``, default ``end_effector_ball``)
    runs the examples on another description instead.
    """
    env = os.environ.get("OPTAS_KUKA_URDF")
    if env:
        return env, os.environ.get("OPTAS_KUKA_EE", "end_effector_ball")
    from optas.robots import path

    return path("kuka_lwr"), "end_effector_ball"


def parse_args(argv: Optional[Sequence[str]], description: str) -> argparse.Namespace:
    """The flags every example takes: ``--quick``, ``--out DIR``, ``--gui``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--quick", action="store_true", help="shorter run (used by the test suite)")
    parser.add_argument("--out", default=None, help="folder for plots (default: out/<example>/)")
    parser.add_argument("--gui", action="store_true", help="open PyBullet and matplotlib windows")
    parser.add_argument("--render", action="store_true", help="save a 3-D rendering of the final plan (PNG)")
    parser.add_argument("--view", action="store_true",
                        help="save the 3-D rendering and show the plan in the browser view (127.0.0.1)")
    parser.add_argument("--port", type=int, default=8080, help="port of the browser view (with --view)")
    return parser.parse_args(argv)


def output_dir(name: str, out: Optional[str]) -> Path:
    """``out`` or ``./out/<name>/``, created."""
    path = Path(out) if out else Path.cwd() / "out" / name
    path.mkdir(parents=True, exist_ok=True)
    return path


def pyplot(gui: bool = False):
    """matplotlib.pyplot, off-screen (Agg) unless ``gui``."""
    import matplotlib

    if not gui:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: Path, gui: bool = False) -> str:
    """Write ``fig`` to ``path`` (PNG); show it too with ``gui``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    if gui:
        import matplotlib.pyplot as plt

        plt.show()
    import matplotlib.pyplot as plt

    plt.close(fig)
    return str(path)


class Progress:
    """A one-line progress counter on stderr for long loops (silent when not a terminal)."""

    def __init__(self, label: str, total: int, every: int = 50):
        self.label, self.total, self.every = label, total, max(1, every)
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, k: int) -> None:
        if k % self.every == 0 or k == self.total:
            elapsed = time.perf_counter() - self.t0
            line = f"{self.label}: {k}/{self.total} ({elapsed:.1f} s)"
            if self.tty:
                sys.stderr.write("\r" + line + ("\n" if k == self.total else ""))
            elif k == self.total:
                sys.stderr.write(line + "\n")
            sys.stderr.flush()


def ipopt_quiet(**extra) -> dict:
    """IPOPT options without console output."""
    opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
    opts.update(extra)
    return opts


def sqp_quiet(**extra) -> dict:
    """CasADi sqpmethod options (QP subproblems by qrqp) without console output."""
    opts = {"qpsol": "qrqp", "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "print_iteration": False, "print_header": False, "print_status": False, "print_time": False,
            "error_on_fail": False}
    opts.update(extra)
    return opts


def qp_solver(problem):
    """A set-up QP solver: ``optas.OSQPSolver`` (quiet), or CasADi's osqp plugin where that class is absent."""
    import optas

    try:
        return optas.OSQPSolver(problem).setup(settings={"polishing": False})  # polishing only prints here
    except (AttributeError, ImportError):
        return optas.CasADiSolver(problem).setup("osqp", {"osqp": {"verbose": False}, "error_on_fail": False})


# ---------------------------------------------------------------- PyBullet


def pybullet_urdf(path: str) -> str:
    """A copy of ``path`` PyBullet can load: meshes it cannot find are dropped, the others made absolute."""
    tree = ET.parse(path)
    base = Path(path).resolve().parent
    for link in tree.getroot().iter("link"):
        for tag in ("visual", "collision"):
            for element in list(link.findall(tag)):
                mesh = element.find("geometry/mesh")
                if mesh is None:
                    continue
                filename = base / mesh.get("filename", "")
                if filename.is_file():
                    mesh.set("filename", str(filename))  # the copy lives in a temporary folder
                else:
                    link.remove(element)
    handle = tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False)
    tree.write(handle.name)
    handle.close()
    return handle.name


class Sim:
    """A PyBullet world (DIRECT unless ``gui``) with one fixed-base robot, joints matched by name."""

    def __init__(self, urdf: str, joint_names: List[str], gui: bool = False, base_position=(0, 0, 0),
                 gravity: float = -9.81, dt: float = 1.0 / 240.0):
        import pybullet as pb

        self.pb = pb
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        pb.setGravity(0, 0, gravity, physicsClientId=self.client)
        pb.setTimeStep(dt, physicsClientId=self.client)
        self.dt = dt
        self._tmp = pybullet_urdf(urdf)
        self.body = pb.loadURDF(self._tmp, basePosition=list(base_position), useFixedBase=True,
                                flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.client)
        index = {pb.getJointInfo(self.body, i, physicsClientId=self.client)[1].decode(): i
                 for i in range(pb.getNumJoints(self.body, physicsClientId=self.client))}
        self.links = {pb.getJointInfo(self.body, i, physicsClientId=self.client)[12].decode(): i
                      for i in index.values()}
        self.joints = [index[n] for n in joint_names]

    def reset(self, q) -> None:
        """Teleport the joints to ``q`` (rad), velocities zero."""
        for j, v in zip(self.joints, np.asarray(q, dtype=float).flatten()):
            self.pb.resetJointState(self.body, j, float(v), 0.0, physicsClientId=self.client)

    def q(self) -> np.ndarray:
        """Joint positions (rad)."""
        return np.array([s[0] for s in self.pb.getJointStates(self.body, self.joints, physicsClientId=self.client)])

    def qd(self) -> np.ndarray:
        """Joint velocities (rad/s)."""
        return np.array([s[1] for s in self.pb.getJointStates(self.body, self.joints, physicsClientId=self.client)])

    def link_position(self, link: str) -> np.ndarray:
        """World position (m) of ``link``'s frame as PyBullet computes it."""
        state = self.pb.getLinkState(self.body, self.links[link], computeForwardKinematics=True,
                                     physicsClientId=self.client)
        return np.array(state[4])

    def position_control(self, q, qd=None, gain: float = 0.3) -> None:
        """Command joint positions (rad), and velocities (rad/s) when given, to PyBullet's PD controller."""
        n = len(self.joints)
        qd = np.zeros(n) if qd is None else np.asarray(qd, dtype=float).flatten()
        self.pb.setJointMotorControlArray(self.body, self.joints, self.pb.POSITION_CONTROL,
                                          targetPositions=np.asarray(q, dtype=float).flatten().tolist(),
                                          targetVelocities=qd.tolist(), positionGains=[gain] * n,
                                          velocityGains=[1.0] * n, physicsClientId=self.client)

    def torque_mode(self) -> None:
        """Release the default velocity motors so that commanded torques act alone."""
        self.pb.setJointMotorControlArray(self.body, self.joints, self.pb.VELOCITY_CONTROL,
                                          forces=[0.0] * len(self.joints), physicsClientId=self.client)

    def apply_torques(self, tau) -> None:
        """Command joint torques (N m)."""
        self.pb.setJointMotorControlArray(self.body, self.joints, self.pb.TORQUE_CONTROL,
                                          forces=np.asarray(tau, dtype=float).flatten().tolist(),
                                          physicsClientId=self.client)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps."""
        for _ in range(n):
            self.pb.stepSimulation(physicsClientId=self.client)

    def add_obstacle(self, obstacle) -> int:
        """A static PyBullet body for an :mod:`optas.collision` obstacle with numbers (a box, a sphere or
        a capsule, world frame, metres); returns its body id."""
        from scipy.spatial.transform import Rotation

        pb, kind = self.pb, obstacle.kind
        orientation = [0.0, 0.0, 0.0, 1.0]
        if kind == "box":
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=obstacle.numbers("half_extents").tolist(),
                                            physicsClientId=self.client)
            position = obstacle.numbers("position")
            orientation = Rotation.from_matrix(obstacle.numbers("rotation")).as_quat().tolist()
        elif kind == "sphere":
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=float(obstacle.numbers("radius")),
                                            physicsClientId=self.client)
            position = obstacle.numbers("position")
        elif kind == "capsule":
            p0, p1 = obstacle.numbers("p0"), obstacle.numbers("p1")
            axis = p1 - p0
            length = float(np.linalg.norm(axis))
            shape = pb.createCollisionShape(pb.GEOM_CAPSULE, radius=float(obstacle.numbers("radius")),
                                            height=length, physicsClientId=self.client)
            position = 0.5 * (p0 + p1)
            if length > 0:  # PyBullet's capsule lies along its z axis
                orientation = Rotation.align_vectors([axis / length], [[0.0, 0.0, 1.0]])[0].as_quat().tolist()
        else:
            raise ValueError(f"Sim.add_obstacle: no PyBullet shape for a {kind} here")
        return int(pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=shape, basePosition=list(position),
                                      baseOrientation=orientation, physicsClientId=self.client))

    def link_index(self, link: str) -> int:
        """PyBullet's index of a link (-1 for the base)."""
        if link in self.links:
            return self.links[link]
        return -1

    def clearance(self, links: Sequence[str], bodies: Sequence[int], pairs: Sequence[Tuple[str, str]] = (),
                  reach: float = 1.0) -> float:
        """The smallest signed distance (m, PyBullet's collision shapes of the URDF) of ``links`` to the
        ``bodies`` and between the link ``pairs``, at the current joints; ``reach`` caps what is looked at."""
        pb, best = self.pb, reach
        for link in links:
            for body in bodies:
                for c in pb.getClosestPoints(self.body, body, reach, linkIndexA=self.link_index(link),
                                             physicsClientId=self.client):
                    best = min(best, c[8])
        for a, b in pairs:
            for c in pb.getClosestPoints(self.body, self.body, reach, linkIndexA=self.link_index(a),
                                         linkIndexB=self.link_index(b), physicsClientId=self.client):
                best = min(best, c[8])
        return float(best)

    def close(self) -> None:
        """Disconnect and remove the temporary URDF."""
        self.pb.disconnect(self.client)
        try:
            os.unlink(self._tmp)
        except OSError:
            pass


def report(name: str, metrics: Dict[str, object], files: Sequence[str] = ()) -> None:
    """Print an example's metrics and the files it wrote."""
    print(f"[{name}]")
    for key, value in metrics.items():
        if key.startswith("_") or key == "files":
            continue
        if isinstance(value, float):
            value = f"{value:.6g}"
        print(f"  {key}: {value}")
    for f in files:
        print(f"  wrote {f}")


def plan_view(robot, Q, t=None, obstacles=None, paths=None, trace_link: Optional[str] = None) -> dict:
    """What ``--render``/``--view`` show of a planning example: its robot, joint plan (ndof×N,
    rad), times (s), spherical obstacles ``[(centre, radius), ...]`` (m) and target paths (3×M, m)."""
    return {"robot": robot, "Q": np.asarray(Q, dtype=float), "t": t, "obstacles": obstacles,
            "paths": paths, "trace_link": trace_link}


def show_result(name: str, view: dict, out: Optional[str], browser: bool, port: int = 8080) -> str:
    """Render ``view`` (from :func:`plan_view`) to ``<out>/plan_3d.png``; serve it with ``browser``."""
    from optas.visualize import show_plan

    png = str(output_dir(name, out) / "plan_3d.png")
    if browser:
        print(f"[{name}] browser view on http://127.0.0.1:{port}/ (Ctrl-C to stop)")
    show_plan(view["robot"], view["Q"], view.get("t"), obstacles=view.get("obstacles"), paths=view.get("paths"),
              png=png, browser=browser, port=port, trace_link=view.get("trace_link"),
              save=str(output_dir(name, out) / "plan.npz"), geometry=view.get("geometry"))
    return png


def example_main(name: str, run: Callable[..., dict], argv: Optional[Sequence[str]], description: str) -> int:
    """Parse the common flags, call ``run`` and print its metrics; with ``--render``/``--view`` show
    its plan in 3-D (examples without a plan say so); return 0."""
    args = parse_args(argv, description)
    metrics = run(quick=args.quick, out=args.out, gui=args.gui)
    view = metrics.pop("view", None)
    files = list(metrics.get("files", ()))
    if args.render or args.view:
        if view is None:
            print(f"[{name}] has no joint plan to show in 3-D", file=sys.stderr)
        else:
            files.append(show_result(name, view, args.out, browser=args.view, port=args.port))
    report(name, metrics, files)
    return 0
