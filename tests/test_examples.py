"""Every example and both paper experiments run (shortened with quick=True) and produce good results.

Results are checked against independent references: PyBullet's forward
kinematics and inverse dynamics, the planar arm's analytic kinematics, the
analytic minimum time, TracIK, and re-simulation of planned controls.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest


def _run(name: str, tmp_path, **kw) -> dict:
    import importlib

    return importlib.import_module(f"optas.examples.{name}").run(quick=True, out=str(tmp_path), **kw)


def test_code_example(tmp_path):
    m = _run("code_example", tmp_path)
    assert m["solved"]
    assert m["goal_error_m"] < 5e-3
    assert m["min_clearance_m"] > -1e-6  # outside the sphere at every step
    assert m["start_error_m"] < 1e-6


def test_planar_ik(tmp_path):
    m = _run("planar_ik", tmp_path)
    assert m["ik_error_m"] < 1e-6
    assert m["diffik_problem_type"] == "QuadraticCostLinearConstraints"
    assert m["diffik_max_error_m"] < 1e-3
    assert m["within_limits"]


@pytest.mark.parametrize("name", ["figure_eight", "figure_eight_param"])
def test_figure_eight(tmp_path, name):
    m = _run(name, tmp_path)
    assert m["solved"]
    assert m["plan_max_error_m"] < 2e-3
    assert m["playback_max_error_m"] < 1e-2
    assert m["within_limits"]
    assert m["held_joint_motion_rad"] == 0.0


def test_dual_arm(tmp_path):
    m = _run("dual_arm", tmp_path)
    assert m["solved"]
    assert max(m["left_error_m"], m["right_error_m"]) < 1e-4
    assert min(m["left_facing"], m["right_facing"]) > 0.95


def test_point_mass_planner(tmp_path):
    m = _run("point_mass_planner", tmp_path)
    assert m["solved"]
    assert m["final_error_m"] < 1e-6 and m["start_error_m"] < 1e-6
    assert m["min_clearance_m"] > -1e-6
    assert m["max_speed_axis"] <= 1.0 + 1e-6
    assert m["euler_residual"] < 1e-6


def test_point_mass_mpc(tmp_path):
    m = _run("point_mass_mpc", tmp_path)
    assert m["cycles"] > 0 and m["failed_cycles"] == []  # every cycle solved, but for the drift below
    # the plant's drift (2 mm a step) took the measured state into the 2 cm margin in a few cycles: named,
    # by the amount inside (0 < amount ≤ the margin's (r + 2 cm)² − r²), never a solver failure
    margin_rows = (0.25 + 0.02) ** 2 - 0.25 ** 2
    for _, status in m["measured_in_margin_cycles"]:
        amount = float(status.split("avoid[0] by ")[1].split(";")[0])
        assert 0 < amount <= margin_rows, status
    assert len(m["measured_in_margin_cycles"]) < 0.1 * m["cycles"]
    assert m["final_goal_error_m"] < 0.02  # reached the second goal
    assert m["min_clearance_m"] > 0.0  # never touched the moving obstacle


def test_measured_state_mpc(tmp_path):
    m = _run("measured_state_mpc", tmp_path)
    assert m["cycles"] == 400 and m["failed_cycles"] == []
    assert m["goals_reached"] == m["goals"] == 4
    assert m["min_clearance_m"] > -1e-6  # the plant never entered the obstacle


def test_arm_mpc(tmp_path):
    m = _run("arm_mpc", tmp_path)
    n = m["cycles"]
    assert m["ipopt_solved"] == m["auto_solved"] == m["real_time_solved"] == n  # every cycle of all three
    assert m["auto_converged"] == n and m["real_time_converged"] < n  # one step rarely converges
    # converged SQP reaches IPOPT's optimum (or a better one) on every cycle of IPOPT's loop, the reference;
    # two closed loops are not compared: one cycle where they pick different local optima parts them for good
    # (the first cycle, from a constant seed, ends 3.7e-5 above IPOPT's cost: sqpmethod's tol_du of 1e-6 on a
    # flat cost, its end effector within 1e-5 m of IPOPT's)
    assert m["auto_worst_cost_gap_on_ipopt_loop"] < 1e-4
    assert m["real_time_max_from_auto_m"] < 5e-3  # one step per cycle stays within mm of converged SQP's loop
    assert abs(m["real_time_mean_error_m"] - m["ipopt_mean_error_m"]) <= 0.1 * m["ipopt_mean_error_m"]
    assert m["ipopt_min_clearance_m"] > -1e-6 and m["auto_min_clearance_m"] > -1e-6
    assert m["real_time_min_clearance_m"] > -1e-3  # the obstacle violated by at most 1 mm


def test_ik_dataset(tmp_path):
    import trac_ik  # noqa: F401  (the test extra installs pytracik: a missing one must fail, not skip)
    m = _run("ik_dataset", tmp_path, targets=150, engines=("serial", "threads"))
    assert m["targets"] == 150 and m["answers_identical"]
    assert min(m["reached"].values()) >= 0.95
    assert [r[0] for r in m["rows"]][-1].startswith("TracIK")
    data = np.load(m["files"][1])
    assert data["q"].shape == (150, 7) and data["reached"].mean() >= 0.95


def test_mixed_integer(tmp_path):
    m = _run("mixed_integer", tmp_path)
    assert m["solved"]
    assert m["problem_type"].startswith("MixedInteger")
    assert m["integrality_gap"] < 1e-6
    assert m["max_penetration_m"] < 1e-6
    assert m["final_error_m"] < 1e-6


def test_pushing(tmp_path):
    m = _run("pushing", tmp_path)
    assert m["solved"]
    assert m["goal_error"] < 1e-2
    assert m["resimulation_error"] < 1e-5
    assert m["max_complementarity"] <= 1e-5 + 1e-7
    assert m["min_friction_cone"] > -1e-6
    assert m["arm_max_error_m"] < 1e-3


def test_sphere_collision(tmp_path):
    m = _run("sphere_collision", tmp_path)
    assert m["solved"]
    assert m["min_gap_m"] > -1e-5
    assert m["goal_error_m"] < 2e-2
    assert len(m["links"]) >= 3


def test_collision_ik(tmp_path):
    """Every answer reaches its target and clears the scene and the arm itself by the margin, as
    PyBullet measures with the URDF's own shapes (not the fitted balls the solver saw)."""
    m = _run("collision_ik", tmp_path)
    assert m["solved"] == m["targets"]
    assert m["min_clearance_m"] >= 0.01 - 1e-5
    assert m["max_reach_error_m"] < 1e-5
    assert "elastic" in m["picked"]


def test_collision_plan(tmp_path):
    """Plans whose straight line hits an obstacle: clear by the margin at every state and clear between
    the states (PyBullet, four interpolated states between each two)."""
    m = _run("collision_plan", tmp_path)
    assert m["clear_plans"] == m["plans"] == m["solved"]
    assert m["min_clearance_states_m"] >= 0.01 - 1e-5
    assert m["min_clearance_between_m"] >= 0.0


def test_torque_control(tmp_path):
    m = _run("torque_control", tmp_path)
    assert m["max_rnea_vs_pybullet_nm"] < 1e-6
    assert m["final_error_m"] < 1e-2


def test_minimum_time(tmp_path):
    m = _run("minimum_time", tmp_path)
    assert m["solved"]
    assert abs(m["duration_s"] - m["analytic_s"]) / m["analytic_s"] < 0.08
    assert m["final_position_error_m"] < 1e-6 and m["final_speed"] < 1e-6
    assert m["max_accel"] <= 2.0 + 1e-6


def test_experiment1_2d_reaches_farther(tmp_path):
    m = _run("experiment1", tmp_path)
    assert m["reach_2d_m"] > m["reach_6d_m"] + 0.05
    assert m["max_height_dev_2d_m"] <= 0.02 + 1e-4


def test_experiment2(tmp_path, capsys):
    import trac_ik  # noqa: F401  (the test extra installs pytracik: a missing one must fail, not skip)
    m = _run("experiment2", tmp_path, cycles=60)
    results = m["results"]
    assert ("tracik", False) in results
    for (solver, manip), r in results.items():
        assert r["within_limits"], (solver, manip)
        assert r["solved_frac"] == 1.0, (solver, manip)
        # 1 mm per axis on the linearised position: sqrt(3) mm plus linearisation error
        assert r["max_error_m"] < 3e-3, (solver, manip)
    assert {"ipopt", "sqpmethod"} <= {s for s, _ in results}
    assert "solve time per cycle" in capsys.readouterr().out
    assert len(m["files"]) == 3


def test_cli_demo_list_and_example():
    out = subprocess.run([sys.executable, "-m", "optas.cli", "demo", "--list"], capture_output=True, text=True,
                         check=True).stdout
    from optas.examples import EXAMPLES

    for name in EXAMPLES:
        assert name in out
    bad = subprocess.run([sys.executable, "-m", "optas.cli", "demo", "no_such_demo"], capture_output=True, text=True)
    assert bad.returncode == 2 and "closest" in bad.stderr


def test_cli_runs_an_example(tmp_path):
    r = subprocess.run([sys.executable, "-m", "optas.cli", "demo", "planar_ik", "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "planar_ik.png").is_file()


def test_render_option_saves_a_3d_view_of_the_plan(tmp_path):
    from PIL import Image

    from optas.examples import sphere_collision

    assert sphere_collision.main(["--quick", "--render", "--out", str(tmp_path)]) == 0
    img = np.asarray(Image.open(tmp_path / "plan_3d.png").convert("RGB")).astype(int)
    # The red obstacle sphere is drawn, and the scene is not blank.
    red = (img[..., 0] > 150) & (img[..., 1] < 0.6 * img[..., 0]) & (img[..., 2] < 0.6 * img[..., 0])
    assert red.sum() > 200
    assert (tmp_path / "plan.npz").is_file()  # the plan, for `optas view ROBOT --plan plan.npz`
