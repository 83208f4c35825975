#!/usr/bin/env bash
# What the test suite needs beyond the venv, from Debian: Xvfb and Mesa's software GL (the
# subject-view tests open the pybullet window there) and iproute2 (the multi-host tests make
# network namespaces). Installed once; a no-op after.
set -euo pipefail
PACKAGES=""
command -v Xvfb >/dev/null || PACKAGES="$PACKAGES xvfb libgl1 libgl1-mesa-dri libx11-6"
command -v ip >/dev/null || PACKAGES="$PACKAGES iproute2"
[[ -z "$PACKAGES" ]] && exit 0
if [[ $(id -u) -ne 0 ]] || ! command -v apt-get >/dev/null; then
  echo "[setup] missing for the tests and not installable here: apt-get install$PACKAGES" >&2
  exit 1
fi
echo "[setup] installing$PACKAGES (Debian)"
export DEBIAN_FRONTEND=noninteractive
apt-get install -y -q --no-install-recommends $PACKAGES >/dev/null \
  || { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends $PACKAGES >/dev/null; }
