#!/usr/bin/env bash
# System packages the tests need: EGL/Mesa for headless MuJoCo rendering, and Debian's chromium
# (with the libraries it depends on) for the browser test tests/test_web_e2e.py, which drives
# /usr/bin/chromium through Playwright (`playwright install` is not used).
# Installs only what is missing; needs root (or sudo) the first time on a bare machine.
set -euo pipefail
need=()
for pkg in libegl1 libgl1-mesa-dri libglx-mesa0 chromium fonts-liberation; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if ((${#need[@]})); then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "qp_gaze: installing system packages: ${need[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}"
fi
