#!/usr/bin/env bash
# System packages the tests need: EGL/Mesa for headless MuJoCo rendering.
# Installs only what is missing; needs root (or sudo) the first time on a bare machine.
set -euo pipefail
need=()
for pkg in libegl1 libgl1-mesa-dri libglx-mesa0; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if ((${#need[@]})); then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "qp_gaze: installing system packages: ${need[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}"
fi
