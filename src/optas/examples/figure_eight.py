"""Figure-of-eight trajectory planning on the 7-DoF KUKA arm, played back in PyBullet.

One NLP plans the whole motion: ``T`` joint configurations whose end-effector
positions follow a figure of eight, smooth joint velocities, joint limits and
the start configuration. The plan is then interpolated and sent to PyBullet's
position controllers; PyBullet's own forward kinematics measures the result.

    python -m optas.examples.figure_eight [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import List, Optional, Sequence, Union

import numpy as np

import optas
from optas.examples import _common as C

NAME = "figure_eight"


def figure_eight(p0: np.ndarray, t: Union[np.ndarray, Sequence[float]], duration: float) -> np.ndarray:
    """3×N targets: one figure of eight in the y–z plane through ``p0`` (m), period ``duration`` (s)."""
    s = 2 * np.pi * np.asarray(t) / duration
    return np.asarray(p0).reshape(3, 1) + np.vstack([0 * s, 0.15 * np.sin(s), 0.075 * np.sin(2 * s)])


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False,
        param_joints: Optional[List[str]] = None, name: str = NAME) -> dict:
    """Plan, play back, plot; return tracking errors (m) and limit checks.

    ``param_joints``: joint names held as parameters (not optimised) at their start value.
    """
    urdf, tip = C.kuka_lwr()
    T, duration = (30, 4.0) if quick else (80, 8.0)
    dt = duration / (T - 1)
    robot = optas.RobotModel(urdf_filename=urdf, time_derivs=[0, 1], param_joints=param_joints or [])
    rname = robot.get_name()
    builder = optas.OptimizationBuilder(T=T, robots=[robot])

    targets = builder.add_parameter("targets", 3, T)
    q0_param = builder.add_parameter("q0", robot.ndof)
    # Full joint trajectory: decision joints and parameter joints merged in URDF order.
    Q = builder.get_robot_states_and_parameters(rname)
    P = robot.get_global_link_position_function(tip, n=T)(Q)
    builder.add_cost_term("track", optas.sumsqr(P - targets))
    dQ = builder.get_model_states(rname, time_deriv=1)
    builder.add_cost_term("smooth", 1e-4 * optas.sumsqr(dQ[:, 1:] - dQ[:, :-1]))
    builder.integrate_model_states(rname, time_deriv=1, dt=dt)
    builder.initial_configuration(rname, robot.extract_optimized_dimensions(q0_param))
    builder.enforce_model_limits(rname, time_deriv=0)
    builder.enforce_model_limits(rname, time_deriv=1)
    solver = optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet())

    q0 = np.deg2rad(C.KUKA_Q0_DEG)
    p0 = np.asarray(robot.get_global_link_position(tip, q0)).flatten()
    times = np.linspace(0.0, duration, T)
    ref = figure_eight(p0, times, duration)
    params = {"targets": ref, "q0": q0}
    if robot.num_param_joints:  # held joints stay at their start value all along
        params[robot.state_parameter_name(0)] = np.tile(robot.extract_parameter_dimensions(q0).full(), (1, T))
    solver.reset_parameters(params)
    solver.reset_initial_seed({f"{rname}/q": np.tile(q0[:, None], (1, T))})
    solution = solver.solve()
    plan = np.asarray(solution[f"{rname}/q"])

    # Independent checks in PyBullet: FK at the knots, then closed-loop playback.
    sim = C.Sim(urdf, robot.actuated_joint_names, gui=gui)
    knots = []
    for k in range(T):
        sim.reset(plan[:, k])
        knots.append(sim.link_position(tip))
    knots = np.array(knots).T
    sim.reset(plan[:, 0])
    traj = solver.interpolate(plan, duration)
    steps = int(round(duration / sim.dt))
    played, played_ref = [], []
    for i in range(steps + 1):
        t = i * sim.dt
        # Velocity feed-forward (finite difference of the interpolated plan) removes most of the lag.
        qd = (traj(min(t + sim.dt, duration)) - traj(t)) / sim.dt
        sim.position_control(traj(min(t + sim.dt, duration)), qd)
        sim.step()
        played.append(sim.link_position(tip))
        played_ref.append(figure_eight(p0, [t + sim.dt], duration).flatten())
    sim.close()
    played, played_ref = np.array(played).T, np.array(played_ref).T

    lo = robot.lower_actuated_joint_limits.full().flatten()
    up = robot.upper_actuated_joint_limits.full().flatten()
    outdir = C.output_dir(name, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(ref[1], ref[2], "k--", label="target")
    ax.plot(knots[1], knots[2], "o", ms=3, label="plan (PyBullet FK)")
    ax.plot(played[1], played[2], lw=1, label="PyBullet playback")
    ax.set(xlabel="y [m]", ylabel="z [m]", aspect="equal", title="end-effector path")
    ax.legend(fontsize=8)
    files = [C.save(fig, outdir / "path.png", gui)]
    fig, axes = plt.subplots(robot.ndof, 1, figsize=(6, 1.3 * robot.ndof), sharex=True)
    for j, a in enumerate(axes):
        a.plot(times, plan[j], label="plan")
        a.axhline(lo[j], color="r", ls=":"), a.axhline(up[j], color="r", ls=":")
        a.set_ylabel(f"q{j} [rad]", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    files.append(C.save(fig, outdir / "joints.png", gui))
    return {"solved": solver.did_solve(),
            "plan_max_error_m": float(np.linalg.norm(knots - ref, axis=0).max()),
            "playback_max_error_m": float(np.linalg.norm(played - played_ref, axis=0).max()),
            "within_limits": bool(np.all(plan >= lo[:, None] - 1e-6) and np.all(plan <= up[:, None] + 1e-6)),
            "held_joint_motion_rad": float(np.ptp(plan[robot.parameter_joint_indexes], axis=1).max())
            if robot.num_param_joints else 0.0,
            "files": files,
            "view": C.plan_view(robot, plan, times, paths={"target": ref}, trace_link=tip)}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
