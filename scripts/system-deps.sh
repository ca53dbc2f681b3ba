#!/usr/bin/env bash
# Debian packages the full test suite needs (ROS 1, headless browser, ...).
# Run as root on a Debian machine; a no-op when everything is already there.
set -euo pipefail
PKGS=(
  # optas.visualize: off-screen VTK rendering (EGL, Mesa software driver) and the browser-view test
  libegl1 libegl-mesa0 libgl1-mesa-dri chromium
)
missing=()
for p in "${PKGS[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  apt-get update -q
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
