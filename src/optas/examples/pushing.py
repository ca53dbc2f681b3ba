"""Non-prehensile pushing with complementarity constraints, then the arm tracks the pusher.

Planner: a box slides quasi-statically on a table, pushed at a point on its
back face. State ``[x, y, θ, s]`` (box pose, contact offset ``s`` along the
face); controls ``[f_n, f_t, ṡ⁺, ṡ⁻]``. The contact may slide along the face
(``ṡ⁺``/``ṡ⁻ > 0``) only when the force is on the edge of the friction cone:
``(μ f_n − f_t) · ṡ⁺ = 0`` and ``(μ f_n + f_t) · ṡ⁻ = 0``, complementarity
constraints, relaxed to a small band so that an interior-point solver copes.
Tracker: a differential-IK QP per cycle moves the KUKA end-effector along the
planned pusher path; PyBullet's forward kinematics measures the result.

    python -m optas.examples.pushing [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import numpy as np

import optas
from optas.examples import _common as C

NAME = "pushing"
A = 0.05  # half side of the box (m); contact on the face x = −A (box frame)
MU = 0.3  # pusher–box friction coefficient
C2 = (0.6 * A) ** 2  # limit-surface constant of a square box (m²)
RELAX = 1e-5  # complementarity band


def box_twist(u, s):
    """Body twist ``[vx, vy, ω]`` of the box for contact forces ``u[:2]`` at offset ``s`` (quasi-static)."""
    fn, ft = u[0], u[1]
    # Wrench on the box from a force (fn, ft) at (−A, s): torque = −A·ft − s·fn.
    tau = -A * ft - s * fn
    return optas.vertcat(fn, ft, tau / C2)


def plan_push(T: int, dt: float, goal: np.ndarray):
    """Plan the push; return states (4×T), controls (4×T−1) and the solver."""
    state = optas.TaskModel("box", 4, time_derivs=[0])
    control = optas.TaskModel("contact", 4, time_derivs=[0], symbol="u")  # the last column goes unused
    builder = optas.OptimizationBuilder(T=T, tasks=[state, control])
    X, U = builder.get_model_states("box"), builder.get_model_states("contact")[:, : T - 1]
    g = builder.add_parameter("goal", 3)
    builder.initial_configuration("box", [0.0, 0.0, 0.0, 0.0])
    for k in range(T - 1):
        x, u = X[:, k], U[:, k]
        v = box_twist(u, x[3])
        c, s = optas.cos(x[2]), optas.sin(x[2])
        xdot = optas.vertcat(c * v[0] - s * v[1], s * v[0] + c * v[1], v[2], u[2] - u[3])
        builder.add_equality_constraint(f"dynamics_{k}", X[:, k + 1], x + dt * xdot)
    fn, ft, sp, sm = U[0, :], U[1, :], U[2, :], U[3, :]
    cone_p, cone_m = MU * fn - ft, MU * fn + ft
    builder.add_geq_inequality_constraint("friction_cone", optas.vertcat(cone_p, cone_m), 0.0)
    builder.add_bound_inequality_constraint("slide_rates", 0.0, optas.vertcat(sp, sm), 0.2)
    builder.add_bound_inequality_constraint("complementarity", 0.0,
                                            optas.vertcat(cone_p * sp, cone_m * sm), RELAX)
    builder.add_bound_inequality_constraint("contact_on_face", -0.8 * A, X[3, :], 0.8 * A)
    builder.add_bound_inequality_constraint("push_force", 0.0, fn, 0.5)
    builder.add_cost_term("terminal", 100.0 * optas.sumsqr(X[:3, -1] - g))
    builder.add_cost_term("effort", 1e-2 * optas.sumsqr(U))
    solver = optas.CasADiSolver(builder.build()).setup("ipopt", C.ipopt_quiet(**{"ipopt.max_iter": 1000}))
    solver.reset_parameters({"goal": goal})
    s = np.linspace(0, 1, T)
    seed = np.vstack([np.outer(goal, s), np.zeros((1, T))])
    solver.reset_initial_seed({"box/y": seed, "contact/u": np.full((4, T), 0.01)})
    sol = solver.solve()
    return np.asarray(sol["box/y"]), np.asarray(sol["contact/u"])[:, : T - 1], solver


def pusher_position(x: np.ndarray) -> np.ndarray:
    """World (x, y) of the contact point for box state(s) ``x`` (4×N)."""
    c, s = np.cos(x[2]), np.sin(x[2])
    return np.vstack([x[0] + c * (-A) - s * x[3], x[1] + s * (-A) + c * x[3]])


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """Plan the push, re-simulate it, track the pusher with the arm; return errors (m)."""
    T, dt = (20, 0.15) if quick else (30, 0.1)
    goal = np.array([0.15, 0.05, 0.4])
    X, U, solver = plan_push(T, dt, goal)
    # Re-integrate the controls on our own (numpy): do the planned states follow from them?
    x, sim_x = np.zeros(4), [np.zeros(4)]
    for k in range(T - 1):
        fn, ft, sp, sm = U[:, k]
        tau = -A * ft - x[3] * fn
        v = np.array([fn, ft, tau / C2])
        c, s = np.cos(x[2]), np.sin(x[2])
        x = x + dt * np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2], sp - sm])
        sim_x.append(x)
    sim_x = np.array(sim_x).T
    cone = np.vstack([MU * U[0] - U[1], MU * U[0] + U[1]])
    compl = np.abs(cone * U[2:4]).max()

    # The arm: a differential-IK QP per cycle, end-effector at table height over the pusher path.
    urdf, tip = C.kuka_lwr()
    robot = optas.RobotModel(urdf_filename=urdf)
    builder = optas.OptimizationBuilder(T=1)
    dq = builder.add_decision_variables("dq", robot.ndof)
    qc, v = builder.add_parameter("qc", robot.ndof), builder.add_parameter("v", 3)
    J = robot.get_global_link_linear_jacobian(tip, qc)
    Jw = robot.get_global_link_angular_geometric_jacobian(tip, qc)
    builder.add_cost_term("track", optas.sumsqr(J @ dq - v) + 1e-2 * optas.sumsqr(Jw @ dq))
    builder.add_cost_term("damping", 1e-4 * optas.sumsqr(dq))
    builder.add_bound_inequality_constraint("limits", robot.lower_actuated_joint_limits, qc + 0.01 * dq,
                                            robot.upper_actuated_joint_limits)
    tracker = C.qp_solver(builder.build())
    q = np.deg2rad(C.KUKA_Q0_DEG)
    p0 = np.asarray(robot.get_global_link_position(tip, q)).flatten()
    pusher = pusher_position(X) - pusher_position(X[:, :1])  # relative to its start
    plan = solver.interpolate(np.vstack([pusher, np.zeros((1, T))]), (T - 1) * dt)
    sim = C.Sim(urdf, robot.actuated_joint_names, gui=gui)
    errors, ee = [], []
    ctrl_dt = 0.01
    for k in range(int(round((T - 1) * dt / ctrl_dt))):
        target = p0 + plan((k + 1) * ctrl_dt).flatten()
        p = np.asarray(robot.get_global_link_position(tip, q)).flatten()
        tracker.reset_parameters({"qc": q, "v": (target - p) / ctrl_dt})
        q = q + ctrl_dt * np.asarray(tracker.solve()["dq"]).flatten()
        sim.reset(q)
        ee.append(sim.link_position(tip))
        errors.append(np.linalg.norm(ee[-1] - target))
    sim.close()
    ee = np.array(ee)

    outdir = C.output_dir(NAME, out)
    plt = C.pyplot(gui)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    corners = np.array([[-A, -A], [A, -A], [A, A], [-A, A], [-A, -A]]).T
    for k in range(0, T, max(1, T // 6)):
        c, s = np.cos(X[2, k]), np.sin(X[2, k])
        box = np.array([[c, -s], [s, c]]) @ corners + X[:2, k:k + 1]
        ax[0].plot(box[0], box[1], color="tab:blue", alpha=0.3 + 0.7 * k / T)
    ax[0].plot(X[0], X[1], label="box centre (plan)")
    ax[0].plot(*pusher_position(X), label="pusher (plan)")
    ax[0].plot(sim_x[0], sim_x[1], "k:", label="re-simulated")
    ax[0].set(aspect="equal", xlabel="x [m]", ylabel="y [m]", title="push plan")
    ax[0].legend(fontsize=8)
    ax[1].plot(np.arange(len(errors)) * ctrl_dt, 1e3 * np.array(errors))
    ax[1].set(xlabel="t [s]", ylabel="end-effector error [mm]", title="arm tracking the pusher (PyBullet FK)")
    files = [C.save(fig, outdir / "pushing.png", gui)]
    return {"solved": solver.did_solve(), "goal_error": float(np.linalg.norm(X[:3, -1] - goal)),
            "resimulation_error": float(np.abs(sim_x - X).max()), "max_complementarity": float(compl),
            "min_friction_cone": float(cone.min()), "arm_max_error_m": float(max(errors)), "files": files}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
