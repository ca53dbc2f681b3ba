#!/usr/bin/env bash
# The package as pip users get it: build a wheel and an sdist, install the wheel alone (no extras)
# in a fresh virtual environment, and run optas there on a shipped robot, away from the checkout.
# Exits non-zero when any step fails.   Usage: bash scripts/check_wheel.sh [PYTHON]
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${1:-${PYTHON:-python3}}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

echo "* building the wheel and the sdist (python -m build)"
"$PYTHON" -m venv "$work/tools"
"$work/tools/bin/pip" install -q --upgrade pip build
"$work/tools/bin/python" -m build --outdir "$work/dist" . > "$work/build.log" 2>&1 || { cat "$work/build.log"; exit 1; }
if grep -i "warning" "$work/build.log" | grep -iv "^\s*$" | grep -i "license\|deprecat"; then
  echo "! the build warns about the package metadata (above)"; exit 1
fi
wheel=$(ls "$work"/dist/*.whl)
sdist=$(ls "$work"/dist/*.tar.gz)
echo "  $(basename "$wheel"), $(basename "$sdist")"
tar -tzf "$sdist" > "$work/sdist.txt"  # a listing first: grep -q on a pipe would stop tar early (pipefail)
for f in optas/robots/kuka_lwr.urdf; do
  "$work/tools/bin/python" -c "import sys, zipfile; sys.exit('$f' not in zipfile.ZipFile('$wheel').namelist())" \
    || { echo "! $f is not in the wheel"; exit 1; }
  grep -q "src/$f" "$work/sdist.txt" || { echo "! src/$f is not in the sdist"; exit 1; }
done

echo "* installing the wheel alone in a fresh venv"
"$PYTHON" -m venv "$work/user"
"$work/user/bin/pip" install -q "$wheel"

cd "$work"  # nothing of the checkout on the path
echo "* optas info kuka_lwr"
"$work/user/bin/optas" info kuka_lwr | tee "$work/info.txt"
grep -q "degrees of freedom: 7" "$work/info.txt"
grep -q "end_effector_ball" "$work/info.txt"
grep -q "$work/user/" "$work/info.txt"  # the file read is the installed one

echo "* optas demo kinematics"
"$work/user/bin/optas" demo kinematics | tee "$work/fk.txt"
grep -q "end-effector 'end_effector_ball'" "$work/fk.txt"

echo "* forward kinematics from Python"
"$work/user/bin/python" - <<'PY'
import sys

import numpy as np

import optas

robot = optas.RobotModel(urdf_filename=optas.robots.path("kuka_lwr"))
# Stretched out (q = 0) the LWR 4 stands along +z: 0.31 + 0.40 + 0.39 + 0.078 m to the flange,
# then 0.2323 m of the paper's tool to the ball tip.
p = robot.get_global_link_position("end_effector_ball", np.zeros(7)).full().ravel()
assert np.allclose(p, [0.0, 0.0, 1.4103], atol=1e-9), p
heavy = sorted(m for m in ("vtk", "pybullet", "matplotlib", "rospy", "osqp", "cvxopt") if m in sys.modules)
assert not heavy, f"import optas loaded optional packages: {heavy}"
print(f"  optas {optas.__version__}: tip at {p.round(4).tolist()} m at q = 0")
PY
echo "wheel check passed"
