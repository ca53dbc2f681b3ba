"""Torque control: a velocity-level IK controller, RNEA torques, and PyBullet in torque mode.

Each control cycle a QP (OSQP) picks joint velocities that
move the end-effector towards a target; they are integrated to a joint
reference, turned into desired accelerations by a PD law, and into joint
torques by inverse dynamics, ``robot.rnea(q, qd, qdd)``. PyBullet simulates
the arm in torque mode with its own dynamics, so the loop only closes if the
optas dynamics agree with PyBullet's.

    python -m optas.examples.torque_control [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "torque_control"
KP, KD = 400.0, 40.0  # PD gains on the joint reference (1/s², 1/s)


def velocity_controller(robot: optas.RobotModel, tip: str, dt: float):
    """QP: joint velocities (rad/s) giving end-effector velocity ``v`` (m/s), within limits."""
    builder = optas.OptimizationBuilder(T=1)
    dq = builder.add_decision_variables("dq", robot.ndof)
    qc, v = builder.add_parameter("qc", robot.ndof), builder.add_parameter("v", 3)
    J = robot.get_global_link_linear_jacobian(tip, qc)
    builder.add_cost_term("track", optas.sumsqr(J @ dq - v))
    builder.add_cost_term("damping", 1e-3 * optas.sumsqr(dq))
    vmax = robot.velocity_actuated_joint_limits
    builder.add_bound_inequality_constraint("velocity", -0.5 * vmax, dq, 0.5 * vmax)
    builder.add_bound_inequality_constraint("position", robot.lower_actuated_joint_limits, qc + dt * dq,
                                            robot.upper_actuated_joint_limits)
    return C.qp_solver(builder.build())


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Drive the arm to a target in torque mode; return final error (m) and the RNEA check against PyBullet."""
    urdf, tip = C.kuka_lwr()
    robot = optas.RobotModel(urdf_filename=urdf)
    sim = C.Sim(urdf, robot.actuated_joint_names, gui=gui)
    dt = sim.dt
    controller = velocity_controller(robot, tip, dt)
    rnea = lambda q, qd, qdd: np.asarray(robot.rnea(q, qd, qdd)).flatten()  # noqa: E731

    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    sim.reset(q0)
    sim.torque_mode()
    p0 = sim.link_position(tip)
    goal = p0 + np.array([0.15, -0.2, 0.1])
    duration = 2.0 if quick else 3.0
    q_ref, log_t, log_err, log_tau, rnea_gap = q0.copy(), [], [], [], []
    for k in range(int(duration / dt)):
        q, qd = sim.q(), sim.qd()
        # Outer loop: a proportional end-effector velocity, speed-limited to 0.3 m/s.
        v = 2.0 * (goal - sim.link_position(tip))
        v *= min(1.0, 0.3 / (np.linalg.norm(v) + 1e-12))
        controller.reset_parameters({"qc": q_ref, "v": v})
        dq_ref = np.asarray(controller.solve()["dq"]).flatten()
        q_ref = q_ref + dt * dq_ref
        qdd = KP * (q_ref - q) + KD * (dq_ref - qd)
        tau = rnea(q, qd, qdd)
        if k % 60 == 0:  # PyBullet's own inverse dynamics as the reference
            pb_tau = np.array(sim.pb.calculateInverseDynamics(sim.body, q.tolist(), qd.tolist(), qdd.tolist(),
                                                              physicsClientId=sim.client))
            rnea_gap.append(np.abs(pb_tau - tau).max())
        sim.apply_torques(tau)
        sim.step()
        log_t.append((k + 1) * dt)
        log_err.append(np.linalg.norm(sim.link_position(tip) - goal))
        log_tau.append(tau)
    final_speed = float(np.linalg.norm(sim.qd()))
    sim.close()
    log_tau = np.array(log_tau)

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(log_t, 1e3 * np.array(log_err))
    ax[0].set(ylabel="distance to goal [mm]", yscale="log")
    ax[1].plot(log_t, log_tau, lw=1)
    ax[1].set(xlabel="t [s]", ylabel="RNEA torque [N m]")
    files = [C.save(fig, outdir / "torque_control.png", gui)]
    return {"final_error_m": float(log_err[-1]), "final_joint_speed": final_speed,
            "max_rnea_vs_pybullet_nm": float(max(rnea_gap)), "max_torque_nm": float(np.abs(log_tau).max()),
            "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
