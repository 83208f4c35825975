#!/usr/bin/env bash
# Bootstrap the project: .venv with the pinned ROS 2 Jazzy wheels and the rest, the
# CMake path fix-up the wheels need, and a colcon build of ros2_ws. Idempotent: each
# step is skipped when its stamp is newer than its inputs.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3.11}"

say() { printf '[setup] %s\n' "$*"; }

# 1. virtual environment with the pinned requirements
if [[ ! -x "$VENV/bin/python" ]]; then
  say "creating $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
if [[ ! -f "$VENV/.requirements.stamp" || requirements.txt -nt "$VENV/.requirements.stamp" ]]; then
  say "installing requirements.txt (first time takes a few minutes)"
  "$VENV/bin/pip" install --quiet -r requirements.txt 2>&1 | grep -v "is ignored: it is neither a file nor a directory" || true
  "$VENV/bin/python" -c "import rclpy, pybullet, torch, mne, mcap" # fail loudly if the install did
  touch "$VENV/.requirements.stamp"
fi

# 2. the wheels' exported CMake targets name the wheel builder's Python; point them at ours
if [[ ! -f "$VENV/.cmake-paths.stamp" || "$VENV/.requirements.stamp" -nt "$VENV/.cmake-paths.stamp" ]]; then
  say "rewriting /opt/python/cp311-cp311 include paths in $VENV/share"
  "$VENV/bin/python" "$ROOT/scripts/fix_cmake_paths.py" "$VENV"
  touch "$VENV/.cmake-paths.stamp"
fi

# 3. colcon build of the workspace, with the venv as the ROS prefix
WS="$ROOT/ros2_ws"
STAMP="$WS/install/.build.stamp"
if [[ ! -f "$STAMP" || -n "$(find "$WS/src" -newer "$STAMP" -type f -print -quit)" \
      || "$VENV/.requirements.stamp" -nt "$STAMP" ]]; then
  say "colcon build in $WS"
  (
    cd "$WS"
    export PATH="$VENV/bin:$PATH" VIRTUAL_ENV="$VENV"
    export CMAKE_PREFIX_PATH="$VENV" AMENT_PREFIX_PATH="$VENV"
    colcon build --merge-install \
      --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
      --event-handlers console_direct- > "$WS/build.log" 2>&1 \
      || { tail -40 "$WS/build.log"; say "colcon build failed, see $WS/build.log"; exit 1; }
  )
  touch "$STAMP"
fi
say "ready: source scripts/env.sh to use the workspace"
