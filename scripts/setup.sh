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
  # the pinned set is checked on CPython 3.11 only: step 2 rewrites the cp311 wheel builder's paths, and on 3.12
  # pip finds no wheel of pybullet 3.2.7 (it would compile it) nor a binary set of colcon's dependencies
  if ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' > /dev/null 2>&1; then
    found=$("$PY" -c 'import sys; print("Python", sys.version.split()[0])' 2>/dev/null) \
      || found="not found, or not a Python"
    say "needs Python 3.11 (the pinned wheels and the CMake fix-up are for CPython 3.11); $PY: $found"
    say "install it (your distribution's python3.11, or: uv python install 3.11) and run again with"
    say "PYTHON=/path/to/python3.11 if it is not python3.11 on PATH; with ROS 2 Jazzy from apt (Python 3.12),"
    say "see the README's \"With a system ROS 2 Jazzy install\""
    exit 1
  fi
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
