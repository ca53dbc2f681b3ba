"""The browser view: served on 127.0.0.1, loaded by headless Chromium, robot visible in a screenshot.

Needs Debian's ``chromium`` (scripts/system-deps.sh installs it); missing, the test fails.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import optas

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    # WebGL in software: opt in explicitly (the silent fallback is deprecated in Chromium).
    "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
]


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("headless Chromium is missing: run `bash scripts/system-deps.sh` (Debian package chromium)")


def screenshot(url: str, out: Path, size=(900, 650), attempts: int = 3, budget_ms: int = 6000) -> np.ndarray:
    """Headless screenshot of ``url``. Chromium's virtual-time run now and then never
    settles on a page with a live websocket, so a hung run is killed (its whole process
    group) and tried again."""
    import os
    import signal

    from PIL import Image

    errors = []
    for attempt in range(attempts):
        out.unlink(missing_ok=True)  # a run that writes nothing must never hand back an earlier shot
        with tempfile.TemporaryDirectory() as profile:
            cmd = [chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--screenshot={out}",
                   f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}", url]
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    start_new_session=True)
            try:
                _, stderr = proc.communicate(timeout=40)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                _, stderr = proc.communicate()
                errors.append(f"attempt {attempt + 1}: timed out")
                continue
        if out.is_file():
            return np.asarray(Image.open(out).convert("RGB")).astype(int)
        errors.append(f"attempt {attempt + 1}: exit {proc.returncode}: {stderr[-1500:]}")
    pytest.fail("Chromium wrote no screenshot: " + " | ".join(errors))


def _without_notice(img: np.ndarray) -> np.ndarray:
    scene = img.copy()
    scene[:200, :330] = 255  # blank viser's (orange-striped) "software WebGL" notice, top left
    return scene


def orange_pixels(img: np.ndarray) -> int:
    """Pixels of the KUKA's URDF 'Orange' material (1.0, 0.42, 0.04), shaded.

    The viewer fades materials in: on a loaded machine Chromium's virtual time may end while
    the orange is still pale (seen: RGB 240, 175, 130 on the way to 231, 129, 57; in a CI run
    every budget's shot paler still, 237 pixels at the old bounds), so the test is on hue (red
    above blue, green between them), not on saturation. The obstacle's pink has green equal to
    blue, the path is green, the links blue and the grid grey: none of them counts.
    """
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 150) & (r - b > 50) & (g > b + 10) & (g < r - 20)).sum())


def test_browser_view_shows_the_robot_and_plan(tmp_path):
    import pybullet_data

    urdf = str(Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf")
    robot = optas.RobotModel(urdf_filename=urdf)
    Q = np.column_stack([np.deg2rad([0, 30, 0, -60, 0, 45, 0]), np.deg2rad([90, 60, 0, -30, 0, 60, 0])])
    plan_file = optas.visualize.save_plan(str(tmp_path / "plan.json"), robot, Q, [0.0, 2.0],
                                          obstacles=[([0.5, 0.3, 0.6], 0.1)],
                                          paths={"target": [[0.5, 0.5], [-0.3, 0.3], [0.8, 0.8]]})

    with pytest.raises(ValueError, match="loopback"):
        optas.visualize.serve(robot, host="0.0.0.0", block=False)

    view = optas.visualize.serve(urdf, plan=plan_file, port=0, block=False, autoplay=False)
    try:
        assert view.url.startswith("http://127.0.0.1:")
        html = urllib.request.urlopen(view.url, timeout=10).read().decode("utf-8", "replace")
        assert "<script" in html and "https://" not in html  # self-contained page: nothing from the internet
        view.set_time(1.0)  # the plan is playable: halfway through
        # On a loaded machine the page may not have drawn the scene yet when Chromium's
        # virtual time runs out (a blank white shot): look again with a longer budget.
        for budget in (6000, 12000, 20000, 30000):
            img = screenshot(view.url, tmp_path / f"view_{budget}.png", budget_ms=budget)
            if orange_pixels(_without_notice(img)) > 300:
                break
    finally:
        view.stop()
    assert orange_pixels(_without_notice(img)) > 300, "the robot's orange links are not on the page"
    # Background (light) dominates, the scene is not blank.
    assert (np.abs(img - img[5, 5]).sum(axis=2) > 40).mean() > 0.03
