"""optas.visualize: off-screen VTK renders of real robots (no display), plan files, bad input.

Images are checked by their pixels: the robot is there, it moves between two
configurations, and its colours are the URDF's (or the DAE file's) materials.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import warnings
from pathlib import Path

import numpy as np
import pytest

import optas
from optas.exceptions import ShapeError, UnknownNameError

BG = np.array([255, 255, 255])


def kuka_urdf() -> str:
    import pybullet_data

    path = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"
    assert path.is_file(), f"pybullet_data has no kuka_iiwa/model.urdf ({path})"
    return str(path)


def panda_urdf() -> str:
    """example-robot-data's Panda: DAE visual meshes named by package:// paths, no URDF materials."""
    for key in ("purelib", "platlib"):
        p = (Path(sysconfig.get_paths()[key])
             / "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf")
        if p.is_file():
            return str(p)
    raise FileNotFoundError("example-robot-data is not installed (pip install example-robot-data)")


@pytest.fixture(autouse=True)
def no_display(monkeypatch):
    # The checks run as on CI: no X server, so the Visualizer must pick off-screen rendering.
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.fixture(scope="module")
def kuka():
    return optas.RobotModel(urdf_filename=kuka_urdf())


@pytest.fixture(scope="module")
def panda():
    return optas.RobotModel(urdf_filename=panda_urdf())


def view(**kw):
    kw.setdefault("window_size", (320, 240))
    kw.setdefault("background_color", (1.0, 1.0, 1.0))
    kw.setdefault("camera_position", (2.0, 1.5, 1.3))
    kw.setdefault("camera_focal_point", (0.0, 0.0, 0.5))
    return optas.Visualizer(**kw)


def foreground(img: np.ndarray) -> np.ndarray:
    return np.abs(img.astype(int) - BG).sum(axis=2) > 30


def hue_mask(img: np.ndarray, rgb, tol: float = 0.06) -> np.ndarray:
    """Pixels whose chromaticity (colour with the shading divided out) matches ``rgb``."""
    x = img.astype(float)
    s = x.sum(axis=2, keepdims=True)
    chroma = np.divide(x, s, out=np.zeros_like(x), where=s > 60)
    target = np.asarray(rgb, dtype=float) / np.sum(rgb)
    return (np.abs(chroma - target).max(axis=2) < tol) & (s[..., 0] > 60)


def test_import_stays_light():
    code = ("import sys, optas, optas.visualize as v; v.Plan; "
            "print(sorted(m for m in ('vtk', 'vtkmodules', 'pyvista', 'trimesh', 'viser') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    assert optas.Visualizer is optas.visualize.Visualizer


def test_kuka_obj_meshes_urdf_colours_and_motion(kuka, tmp_path):
    images = []
    for q in (np.zeros(7), np.deg2rad([90, 60, 0, -60, 0, 45, 0])):
        vis = view()
        assert vis.offscreen
        vis.robot(kuka, q)
        path = vis.save(str(tmp_path / "kuka"))  # '.png' is added
        assert path.endswith(".png") and os.path.getsize(path) > 1000
        images.append(vis.screenshot())
    a, b = images
    fa, fb = foreground(a), foreground(b)
    assert fa.mean() > 0.03 and fb.mean() > 0.03, "the robot's pixels are missing"
    assert (fa ^ fb).mean() > 0.02, "the robot did not move between the two configurations"
    # URDF materials: Blue (0.5, 0.7, 1.0), Orange (1.0, 0.42, 0.04), Grey (0.2, 0.2, 0.2).
    for img in images:
        assert hue_mask(img, (0.5, 0.7, 1.0)).sum() > 300
        assert hue_mask(img, (1.0, 0.4235, 0.0392), tol=0.08).sum() > 100


def test_saved_png_matches_screenshot(kuka, tmp_path):
    from PIL import Image

    vis = view()
    vis.robot(kuka, np.zeros(7))
    png = np.asarray(Image.open(vis.save(str(tmp_path / "a.png"))).convert("RGB"))
    assert png.shape == (240, 320, 3)
    assert np.abs(png.astype(int) - vis.screenshot().astype(int)).mean() < 2.0


def test_panda_dae_meshes_from_package_paths(panda):
    images = []
    for q in (np.zeros(panda.ndof), np.r_[1.2, -0.6, 0, -2.2, 0, 1.6, 0.8, np.zeros(panda.ndof - 7)]):
        vis = view(camera_position=(1.8, 1.4, 1.2), camera_focal_point=(0.0, 0.0, 0.4))
        with warnings.catch_warnings():
            warnings.simplefilter("error", optas.visualize.MeshNotFoundWarning)  # every DAE must resolve
            vis.robot(panda, q)
        images.append(vis.screenshot())
    fa, fb = foreground(images[0]), foreground(images[1])
    assert fa.mean() > 0.02 and fb.mean() > 0.02
    assert (fa ^ fb).mean() > 0.01
    # No URDF materials: the DAE files' own colours (white links, dark joints), not the default grey.
    for img in images:
        x = img.astype(int)
        dark = (x.max(axis=2) < 90)
        assert dark.sum() > 100, "the DAE's dark material is missing"


def test_primitives_and_trajectories(kuka):
    vis = view(camera_position=(3.0, 0.0, 1.0), camera_focal_point=(0.0, 0.0, 0.5), window_size=(400, 300))
    vis.grid_floor(num_cells=4, stride=0.5, rgb=[0.5, 0.5, 0.5])
    vis.box(scale=[0.3, 0.3, 0.3], rgb=[0, 0, 1], position=[0, 0.8, 0.5], orientation=[0, 0, 45], euler_degrees=True)
    vis.sphere(0.15, position=[0, -0.8, 0.5], rgb=[1, 0, 0])
    vis.cylinder_urdf(0.1, 0.4, rgb=[0, 1, 0], position=[0, 0.0, 1.2], orientation=[0, 0, 0, 1])
    vis.cylinder(0.05, 0.3, rgb=[1, 0, 1], position=[0, 0.4, 1.2])
    vis.line([0, -1, 0], [0, 1, 0], rgb=[0, 0, 0], linewidth=3)
    vis.link(np.eye(4), axis_scale=0.3, axis_linewidth=3)
    vis.text("optas", position=[0, 0, 1.5], scale=0.05, rgb=[0, 0, 0])
    P = np.vstack([np.zeros(5), np.linspace(-0.6, 0.6, 5), np.full(5, 0.1)])
    vis.sphere_traj(P, radius=0.04, rgb=[1, 1, 0], alpha_spec={"style": "A"})
    img = vis.screenshot()
    assert hue_mask(img, (0, 0, 1)).sum() > 200  # box
    assert hue_mask(img, (1, 0, 0)).sum() > 200  # sphere
    assert hue_mask(img, (0, 1, 0)).sum() > 200  # URDF-style cylinder
    assert hue_mask(img, (1, 0, 1)).sum() > 50  # y-axis cylinder
    assert hue_mask(img, (1, 1, 0), tol=0.1).sum() > 20  # sphere trajectory

    Q = np.column_stack([np.zeros(7), np.deg2rad([90, 60, 0, -60, 0, 45, 0]), np.deg2rad([-90, 45, 0, -45, 0, 0, 0])])
    vis = view()
    actors = vis.robot_traj(kuka, Q, alpha_spec={"style": "B"}, show_links=["lbr_iiwa_link_7"],
                            trace_link="lbr_iiwa_link_7")
    assert len(actors) > 3 * 8
    traj_img = vis.screenshot()
    one = view()
    one.robot(kuka, Q[:, 0])
    assert foreground(traj_img).sum() > 1.3 * foreground(one.screenshot()).sum()

    anim = view()
    anim.robot_traj(kuka, Q, animate=True, duration=1.0)
    assert anim.animate_callbacks and foreground(anim.screenshot()).mean() > 0.02  # saved at its last frame
    with pytest.warns(UserWarning, match="no display"):
        anim.start()  # no display: warns instead of blocking
    vis.reset_camera()


PRIMITIVE_URDF = """<robot name="prims">
  <material name="red"><color rgba="1 0 0 1"/></material>
  <link name="base">
    <visual><origin xyz="0 0 0.1"/><geometry><box size="0.4 0.4 0.2"/></geometry><material name="red"/></visual>
  </link>
  <link name="arm">
    <visual><origin xyz="0 0 0.3"/><geometry><cylinder radius="0.05" length="0.6"/></geometry>
      <material name="green"><color rgba="0 1 0 1"/></material></visual>
    <visual><origin xyz="0 0 0.65"/><geometry><sphere radius="0.08"/></geometry></visual>
    <visual><geometry><mesh filename="meshes/does_not_exist.stl"/></geometry></visual>
  </link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.2"/>
    <axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>"""


def test_urdf_primitives_default_colour_and_missing_mesh():
    robot = optas.RobotModel(urdf_string=PRIMITIVE_URDF)
    vis = view(camera_position=(2.0, 0.0, 0.6), camera_focal_point=(0, 0, 0.4))
    with pytest.warns(optas.visualize.MeshNotFoundWarning, match=r"link 'arm'.*does_not_exist\.stl"):
        vis.robot(robot, [0.0])
    img = vis.screenshot()
    assert hue_mask(img, (1, 0, 0)).sum() > 300  # box, material by name
    assert hue_mask(img, (0, 1, 0)).sum() > 100  # cylinder, inline material
    grey = hue_mask(img, optas.visualize.DEFAULT_RGBA[:3], tol=0.02) & foreground(img)
    assert grey.sum() > 50  # sphere without a material: the default colour

    vis2 = view(camera_position=(2.0, 0.0, 0.6), camera_focal_point=(0, 0, 0.4))
    with pytest.warns(optas.visualize.MeshNotFoundWarning):
        vis2.robot(robot, [1.2])
    assert (foreground(img) ^ foreground(vis2.screenshot())).mean() > 0.01  # the arm moved


def test_bad_input_names_the_problem(kuka):
    vis = view()
    Q = np.zeros((7, 3))
    with pytest.raises(UnknownNameError, match="lbr_iiwa_link_77"):
        vis.robot_traj(kuka, Q, show_links=["lbr_iiwa_link_77"])
    with pytest.raises(UnknownNameError, match="no_such_link"):
        vis.robot_traj(kuka, Q, trace_link="no_such_link")
    with pytest.raises(ShapeError, match="transpose"):
        vis.robot_traj(kuka, Q.T)
    with pytest.raises(ShapeError, match="ndof=7"):
        vis.robot(kuka, np.zeros(6))
    with pytest.raises(ValueError, match="alpha_spec style"):
        vis.robot_traj(kuka, Q, alpha_spec={"style": "Z"})
    with pytest.raises(FileNotFoundError, match="nope.stl"):
        vis.stl("nope.stl")


def test_plan_files_round_trip(kuka, tmp_path):
    viz = optas.visualize
    Q = optas.DM(np.random.default_rng(0).uniform(-1, 1, (7, 6)))
    P = np.random.default_rng(1).uniform(-1, 1, (3, 4))
    for ext in ("npz", "json"):
        f = viz.save_plan(str(tmp_path / f"plan.{ext}"), kuka, Q, np.linspace(0, 2, 6),
                          obstacles=[([0.5, 0, 0.5], 0.1), {"position": [0, 0.5, 0.5], "radius": 0.2}],
                          paths={"target": P})
        plan = viz.load_plan(f)
        assert plan.joint_names == kuka.actuated_joint_names
        np.testing.assert_allclose(plan.Q, np.array(Q))
        np.testing.assert_allclose(plan.obstacles, [[0.5, 0, 0.5, 0.1], [0, 0.5, 0.5, 0.2]])
        np.testing.assert_allclose(plan.paths["target"], P)
        np.testing.assert_allclose(plan.q_at(kuka, 0.2), 0.5 * (np.array(Q)[:, 0] + np.array(Q)[:, 1]))
    # Rows follow joint names, not file order.
    names = kuka.actuated_joint_names[::-1]
    plan = viz.make_plan(names, np.arange(7.0).reshape(7, 1))
    np.testing.assert_allclose(plan.Q_for(kuka)[:, 0], np.arange(7.0)[::-1])
    with pytest.raises(UnknownNameError, match="joint_x"):
        viz.make_plan(["joint_x"], [[0.0]]).Q_for(kuka)
    with pytest.raises(ValueError, match="transpose"):
        viz.make_plan(kuka, np.zeros((5, 7)))
    (tmp_path / "bad.json").write_text('{"Q": [[1]]}')
    with pytest.raises(ValueError, match="joint_names"):
        viz.load_plan(str(tmp_path / "bad.json"))


def test_show_plan_png_and_cli_png(kuka, tmp_path):
    viz = optas.visualize
    Q = np.column_stack([np.zeros(7), np.deg2rad([90, 60, 0, -60, 0, 45, 0])])
    png = viz.show_plan(kuka, Q, obstacles=[([0.4, 0.3, 0.6], 0.1)], png=str(tmp_path / "plan.png"),
                        save=str(tmp_path / "plan.npz"), trace_link="lbr_iiwa_link_7")
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"))
    assert foreground(img).mean() > 0.05
    assert hue_mask(img, (0.5, 0.7, 1.0)).sum() > 300

    from optas.cli import main

    out = tmp_path / "cli.png"
    assert main(["view", kuka_urdf(), "--plan", str(tmp_path / "plan.npz"), "--png", str(out), "--no-browser"]) == 0
    assert out.is_file() and out.stat().st_size > 1000
    assert main(["view", kuka_urdf(), "--plan", str(tmp_path / "missing.npz"), "--no-browser", "--png", str(out)]) == 2
