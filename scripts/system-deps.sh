#!/usr/bin/env bash
# Debian packages the full test suite needs (ROS 1, headless browser, ...).
# Run as root on a Debian machine; a no-op when everything is already there.
set -euo pipefail
PKGS=(
  # optas.visualize: off-screen VTK rendering (EGL, Mesa software driver) and the browser-view test
  libegl1 libegl-mesa0 libgl1-mesa-dri chromium
  # ROS 1 from Debian: rospy, roscore, message/service types (tests/test_ros*.py, optas ros-demo)
  python3-rospy python3-roslaunch python3-rosmaster python3-rosnode python3-rostopic python3-rosservice
  python3-sensor-msgs python3-std-msgs python3-std-srvs python3-geometry-msgs python3-genpy python3-genmsg
)
missing=()
for p in "${PKGS[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  apt-get update -q
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
