"""Run a script inside the workspace environment (venv + built ros2_ws), sourcing it if needed."""
import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def reenter(script: str) -> None:
    """Re-execute `script` through scripts/env.sh once; a no-op when already inside it."""
    if "BCI_ENV" in os.environ:
        return
    os.environ["BCI_ENV"] = "1"
    path = pathlib.Path(script).resolve()
    cmd = f'source "{ROOT}/scripts/env.sh" && exec python "{path}" "$@"'
    os.execvp("bash", ["bash", "-c", cmd, path.name, *sys.argv[1:]])
