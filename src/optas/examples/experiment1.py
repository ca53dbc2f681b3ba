"""The paper's experiment 1: optimising a 2-D task-space position instead of the full 6-D pose.

The KUKA LWR end-effector is asked to move at a constant velocity sideways in
the horizontal plane until it can no longer follow. Two IK
formulations run the same loop: (i) the full 6-D pose (position and the start
orientation) and (ii) only the two planar coordinates, the height held within
a band by bounds. Freeing the dimensions the task does not need enlarges the
workspace: the 2-D formulation reaches farther. Reach is measured with
PyBullet's forward kinematics: the distance travelled while the planar error
stays below 5 mm.

    python -m optas.examples.experiment1 [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "experiment1"
DIRECTION = np.array([0.0, 1.0, 0.0])  # sideways, in the horizontal plane (unit)
Z_BAND = 0.02  # the 2-D formulation keeps the height within ±2 cm
ERROR_LIMIT = 5e-3  # m: the end-effector "follows" while its planar error is below this


def build_ik(robot: optas.RobotModel, tip: str, six_d: bool) -> optas.CasADiSolver:
    """IK for one step: target position ``pt`` (and orientation ``R0`` with ``six_d``), close to ``qc``."""
    name = robot.get_name()
    builder = optas.OptimizationBuilder(T=1, robots=robot)
    q = builder.get_model_state(name, t=0)
    qc, pt = builder.add_parameter("qc", robot.ndof), builder.add_parameter("pt", 3)
    p = robot.get_global_link_position(tip, q)
    builder.add_cost_term("planar", 100.0 * optas.sumsqr(p[:2] - pt[:2]))
    if six_d:  # position and orientation: 6 dimensions
        R0 = builder.add_parameter("R0", 3, 3)
        builder.add_cost_term("height", 100.0 * (p[2] - pt[2]) ** 2)
        builder.add_cost_term("orientation", 100.0 * optas.sumsqr(robot.get_global_link_rotation(tip, q) - R0))
    else:  # 2 dimensions; the third is only bounded
        builder.add_bound_inequality_constraint("height", pt[2] - Z_BAND, p[2], pt[2] + Z_BAND)
    builder.add_cost_term("stay_close", 1e-3 * optas.sumsqr(q - qc))
    builder.enforce_model_limits(name)
    return optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet())


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Run both formulations; return the reach (m) of each, measured by PyBullet FK."""
    urdf, tip = C.kuka_lwr()
    robot = optas.RobotModel(urdf_filename=urdf)
    name = robot.get_name()
    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    p0 = np.asarray(robot.get_global_link_position(tip, q0)).flatten()
    R0 = np.asarray(robot.get_global_link_rotation(tip, q0))
    step, steps = (0.02, 40) if quick else (0.01, 80)  # m per cycle: constant velocity
    sim = C.Sim(urdf, robot.actuated_joint_names, gui=gui)
    results, paths = {}, {}
    for label, six_d in (("6-D pose", True), ("2-D position", False)):
        solver = build_ik(robot, tip, six_d)
        q, path, reach, following = q0.copy(), [], 0.0, True
        for k in range(1, steps + 1):
            pt = p0 + k * step * DIRECTION
            params = {"qc": q, "pt": pt}
            if six_d:
                params["R0"] = R0
            solver.reset_parameters(params)
            solver.reset_initial_seed({f"{name}/q": q})
            q = np.asarray(solver.solve()[f"{name}/q"]).flatten()
            sim.reset(q)
            p = sim.link_position(tip)
            path.append(p)
            if following and np.linalg.norm((p - pt)[:2]) < ERROR_LIMIT:
                reach = float(np.dot(p - p0, DIRECTION))
            else:
                following = False
        results[label], paths[label] = reach, np.array(path)
    sim.close()

    print("experiment 1: constant planar velocity (sideways), KUKA LWR")
    print(f"{'formulation':<14} {'reach [m]':>10}")
    for label, reach in results.items():
        print(f"{label:<14} {reach:>10.3f}")
    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(figsize=(6, 4))
    targets = p0 + np.outer(step * np.arange(1, steps + 1), DIRECTION)
    ax.plot(targets[:, 0], targets[:, 1], "k--", label="target")
    for label, path in paths.items():
        ax.plot(path[:, 0], path[:, 1], ".-", ms=3, label=f"{label}: reach {results[label]:.3f} m")
    ax.set(xlabel="x [m]", ylabel="y [m]", aspect="equal", title="end-effector, top view (PyBullet FK)")
    ax.legend(fontsize=8)
    files = [C.save(fig, outdir / "reach.png", gui)]
    return {"reach_6d_m": results["6-D pose"], "reach_2d_m": results["2-D position"],
            "max_height_dev_2d_m": float(np.abs(paths["2-D position"][:, 2] - p0[2]).max()), "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
