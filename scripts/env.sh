# Source me: the venv (when there is one) and the built workspace.
_BCI_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ -f "$_BCI_ROOT/.venv/bin/activate" ]; then
  source "$_BCI_ROOT/.venv/bin/activate"
  export AMENT_PREFIX_PATH="$_BCI_ROOT/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
fi  # else: a system ROS 2 Jazzy, sourced before this
source "$_BCI_ROOT/ros2_ws/install/setup.bash"
unset _BCI_ROOT
