"""Two robots in one problem: two KUKA arms, placed with base frames, reach for one object.

Each arm is its own ``RobotModel`` (one URDF, two names) given a new root
``world`` by ``add_base_frame``; every position below is then in the world
frame. One IK problem moves both arms so that their end-effectors hold an
object from either side, tool axes facing each other.

    python -m optas.examples.dual_arm [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "dual_arm"
BASES = {"left": [0.0, 0.5, 0.0], "right": [0.0, -0.5, 0.0]}  # base positions in the world (m)


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Solve the two-arm IK, check it with PyBullet; return grasp errors (m)."""
    urdf, tip = C.kuka_lwr()
    arms = {}
    for side, xyz in BASES.items():
        arm = optas.RobotModel(urdf_filename=urdf, name=side)
        arm.add_base_frame("world", xyz=xyz)
        arms[side] = arm
    builder = optas.OptimizationBuilder(T=1, robots=list(arms.values()))
    obj = builder.add_parameter("object", 3)  # object centre (m, world)
    half_width = 0.05  # the arms grip it from ±y
    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    for side, arm in arms.items():
        q = builder.get_model_state(side, t=0)
        sign = 1.0 if side == "left" else -1.0
        grasp = obj + optas.DM([0.0, sign * half_width, 0.0])
        builder.add_equality_constraint(f"{side}_grasp", arm.get_global_link_position(tip, q), grasp)
        # The tool z-axis points at the object: towards −y for the left arm, +y for the right.
        z_axis = arm.get_global_link_rotation(tip, q)[:, 2]
        builder.add_cost_term(f"{side}_facing", optas.sumsqr(z_axis - optas.DM([0.0, -sign, 0.0])))
        builder.add_cost_term(f"{side}_posture", 1e-3 * optas.sumsqr(q - q0))
        builder.enforce_model_limits(side)
    solver = optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet())
    target = np.array([0.55, 0.0, 0.5])
    solver.reset_parameters({"object": target})
    solver.reset_initial_seed({"left/q": q0, "right/q": q0})
    solution = solver.solve()

    errors, facing = {}, {}
    for side, arm in arms.items():
        q = np.asarray(solution[f"{side}/q"]).flatten()
        sim = C.Sim(urdf, arm.actuated_joint_names, base_position=BASES[side])  # its own PyBullet world
        sim.reset(q)
        sign = 1.0 if side == "left" else -1.0
        errors[side] = float(np.linalg.norm(sim.link_position(tip) - (target + [0, sign * half_width, 0])))
        sim.close()
        facing[side] = float(np.asarray(arm.get_global_link_rotation(tip, q))[1, 2] * -sign)
    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(figsize=(5, 4))
    for side, arm in arms.items():
        q = np.asarray(solution[f"{side}/q"]).flatten()
        chain = np.array([np.asarray(arm.get_global_link_position(link, q)).flatten()
                          for link in arm.link_names if link != "world"])
        ax.plot(chain[:, 1], chain[:, 2], "o-", label=f"{side} arm")
    ax.plot(target[1], target[2], "ks", ms=10, label="object")
    ax.set(xlabel="y [m]", ylabel="z [m]", aspect="equal", title="both arms, world frame (y–z view)")
    ax.legend()
    files = [C.save(fig, outdir / "dual_arm.png", gui)]
    return {"solved": solver.did_solve(), "left_error_m": errors["left"], "right_error_m": errors["right"],
            "left_facing": facing["left"], "right_facing": facing["right"], "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
