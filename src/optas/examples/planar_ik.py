"""Inverse kinematics (an NLP) and differential IK (a QP) on a planar 3-link arm.

The arm is written as a URDF string below. IK solves for a joint configuration
that puts the tip on a target; differential IK solves, every control cycle, a
QP for joint velocities that move the tip along a circle, and is integrated
forward in time. Both are checked against the arm's analytic forward kinematics.

    python -m optas.examples.planar_ik [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "planar_ik"
LENGTHS = (0.5, 0.4, 0.3)  # link lengths (m)


def planar_urdf(lengths: Sequence[float] = LENGTHS) -> str:
    """URDF of a planar arm: revolute joints about z, links along x, tip link ``tip``."""
    parts = ['<robot name="planar_arm">', '<link name="base"/>']
    parent, offset = "base", 0.0
    for i, length in enumerate(lengths):
        parts.append(f'<link name="link{i}"/>')
        parts.append(
            f'<joint name="joint{i}" type="revolute"><parent link="{parent}"/><child link="link{i}"/>'
            f'<origin xyz="{offset} 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="{-0.75 * np.pi}" upper="{0.75 * np.pi}" velocity="2.0" effort="10"/></joint>')
        parent, offset = f"link{i}", length
    parts.append('<link name="tip"/>')
    parts.append(f'<joint name="tip_joint" type="fixed"><parent link="{parent}"/><child link="tip"/>'
                 f'<origin xyz="{offset} 0 0"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


def analytic_tip(q, lengths: Sequence[float] = LENGTHS) -> np.ndarray:
    """Tip (x, y) by hand: the independent reference for the checks."""
    angles = np.cumsum(np.asarray(q, dtype=float).flatten())
    return np.array([np.dot(lengths, np.cos(angles)), np.dot(lengths, np.sin(angles))])


def solve_ik(robot: optas.RobotModel, target_xy) -> np.ndarray:
    """Joint positions putting the tip on ``target_xy``, closest to a slightly bent posture."""
    name = robot.get_name()
    builder = optas.OptimizationBuilder(T=1, robots=robot)
    q = builder.get_model_state(name, t=0)
    p = builder.add_parameter("target", 2)
    tip = robot.get_global_link_position("tip", q)
    builder.add_equality_constraint("reach", tip[:2], p)
    q_nominal = np.full(robot.ndof, 0.3)  # bent elbow: picks one of the IK branches
    builder.add_cost_term("nominal", optas.sumsqr(q - q_nominal))
    builder.enforce_model_limits(name)
    solver = optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet())
    solver.reset_parameters({"target": target_xy})
    solver.reset_initial_seed({f"{name}/q": q_nominal})
    return np.asarray(solver.solve()[f"{name}/q"]).flatten()


def differential_ik(dt: float):
    """A QP solver for ``dq``: track a tip velocity, stay small, keep the next ``q`` within limits."""
    model = optas.RobotModel(urdf_string=planar_urdf())
    builder = optas.OptimizationBuilder(T=1)
    dq = builder.add_decision_variables("dq", model.ndof)  # joint velocities (rad/s)
    qc = builder.add_parameter("qc", model.ndof)
    v = builder.add_parameter("v", 2)  # desired tip velocity (m/s)
    # The Jacobian is evaluated at the (parameter) current q, so the cost is quadratic in dq: a QP.
    J = model.get_global_link_linear_jacobian("tip", qc)[:2, :]
    builder.add_cost_term("track", optas.sumsqr(J @ dq - v))
    builder.add_cost_term("damping", 1e-4 * optas.sumsqr(dq))
    builder.add_bound_inequality_constraint("limits", model.lower_actuated_joint_limits, qc + dt * dq,
                                            model.upper_actuated_joint_limits)
    opt = builder.build()
    return optas.CasADiSolver(opt).setup("osqp", {"osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8},
                                                  "error_on_fail": False}), type(opt).__name__


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """IK to one target, then differential IK around a circle; return errors (m)."""
    robot = optas.RobotModel(urdf_string=planar_urdf())
    target = np.array([0.6, 0.5])
    q_ik = solve_ik(robot, target)
    ik_error = float(np.linalg.norm(analytic_tip(q_ik) - target))

    dt, duration = 0.01, (2.0 if quick else 6.0)
    solver, problem_type = differential_ik(dt)
    centre, radius, omega = target - np.array([0.15, 0.0]), 0.15, 2 * np.pi / 3.0  # start on the circle
    q, ts, path, ref, qs = q_ik.copy(), [], [], [], []
    for k in range(int(duration / dt)):
        t = k * dt
        desired = centre + radius * np.array([np.cos(omega * (t + dt)), np.sin(omega * (t + dt))])
        # Ask for the velocity that lands on next cycle's target; it also corrects any drift.
        v = (desired - analytic_tip(q)) / dt
        solver.reset_parameters({"qc": q, "v": v})
        dq = np.asarray(solver.solve()["dq"]).flatten()
        q = q + dt * dq
        ts.append(t + dt)
        path.append(analytic_tip(q))
        ref.append(desired)
        qs.append(q)
    path, ref, qs = np.array(path), np.array(ref), np.array(qs)
    errors = np.linalg.norm(path - ref, axis=1)

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot(ref[:, 0], ref[:, 1], "k--", label="target circle")
    ax[0].plot(path[:, 0], path[:, 1], label="tip (differential IK)")
    links = np.vstack([[0, 0]] + [analytic_tip(q_ik[:i + 1], LENGTHS[:i + 1]) for i in range(3)])
    ax[0].plot(links[:, 0], links[:, 1], "o-", color="gray", label="IK solution")
    ax[0].plot(*target, "r*", ms=12, label="IK target")
    ax[0].set(aspect="equal", xlabel="x [m]", ylabel="y [m]")
    ax[0].legend(fontsize=8)
    ax[1].plot(ts, 1e3 * errors)
    ax[1].set(xlabel="t [s]", ylabel="tracking error [mm]")
    files = [C.save(fig, outdir / "planar_ik.png", gui)]
    return {"ik_error_m": ik_error, "q_ik": q_ik.tolist(), "diffik_problem_type": problem_type,
            "diffik_max_error_m": float(errors.max()), "diffik_mean_error_m": float(errors.mean()),
            "within_limits": bool(np.all(np.abs(qs) <= 0.75 * np.pi + 1e-6)), "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
