"""Point the ROS wheels' exported CMake files at this interpreter's include dirs.

The PyPI ROS 2 wheels were built under /opt/python/cp311-cp311 and their exported
targets name that Python's headers and numpy's; CMake refuses to generate while those
directories do not exist. Rewriting is idempotent: a second run finds nothing to change.
"""
import pathlib
import sys
import sysconfig

import numpy

BUILDER_NUMPY = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
BUILDER_PYTHON = "/opt/python/cp311-cp311/include/python3.11"


def main(prefix: str) -> int:
    replacements = {BUILDER_NUMPY: numpy.get_include(), BUILDER_PYTHON: sysconfig.get_paths()["include"]}
    changed = 0
    for path in pathlib.Path(prefix, "share").rglob("*.cmake"):
        text = path.read_text()
        new = text
        for old, real in replacements.items():
            new = new.replace(old, real)
        if new != text:
            path.write_text(new)
            changed += 1
    print(f"[setup] rewrote {changed} CMake files")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
