#!/usr/bin/env bash
# What the test suite needs beyond the venv: Debian's Xvfb and Mesa's software GL, on which
# the subject-view tests open the pybullet window. Installed once; a no-op after.
set -euo pipefail
command -v Xvfb >/dev/null && exit 0
PACKAGES="xvfb libgl1 libgl1-mesa-dri libx11-6"
if [[ $(id -u) -ne 0 ]] || ! command -v apt-get >/dev/null; then
  echo "[setup] Xvfb is missing and cannot be installed here: apt-get install $PACKAGES" >&2
  exit 1
fi
echo "[setup] installing $PACKAGES (Debian)"
export DEBIAN_FRONTEND=noninteractive
apt-get install -y -q --no-install-recommends $PACKAGES >/dev/null \
  || { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends $PACKAGES >/dev/null; }
