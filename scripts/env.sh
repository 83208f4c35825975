# Source me: the venv and the built workspace on PATH, PYTHONPATH and AMENT_PREFIX_PATH.
_BCI_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$_BCI_ROOT/.venv/bin/activate"
export AMENT_PREFIX_PATH="$_BCI_ROOT/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
source "$_BCI_ROOT/ros2_ws/install/setup.bash"
unset _BCI_ROOT
