"""The bootstrap (scripts/setup.sh) refuses an interpreter the pinned wheels cannot install into,
saying which one it found, before it creates anything."""
import shutil
import subprocess

from graph_run import ROOT

# stands for a Python 3.12 (Ubuntu 24.04's, the one ROS 2 Jazzy from apt uses): setup's version
# check exits 1, its version query prints the version
PYTHON_312 = """#!/bin/sh
case "$2" in *version_info*) exit 1 ;; *) echo "Python 3.12.3" ;; esac
"""


def test_setup_refuses_a_python_other_than_3_11_and_creates_nothing(tmp_path):
    (tmp_path / "scripts").mkdir()
    shutil.copy(ROOT / "scripts" / "setup.sh", tmp_path / "scripts")
    fake = tmp_path / "python3.12"
    fake.write_text(PYTHON_312)
    fake.chmod(0o755)
    for python, found in ((fake, "Python 3.12.3"), (tmp_path / "none", "not found, or not a Python")):
        p = subprocess.run(["bash", str(tmp_path / "scripts" / "setup.sh")], env={"PATH": "/usr/bin:/bin",
                           "PYTHON": str(python)}, capture_output=True, text=True, timeout=30)
        assert p.returncode == 1, p.stdout + p.stderr
        assert "needs Python 3.11" in p.stdout and f"{python}: {found}" in p.stdout, p.stdout
        assert "With a system ROS 2 Jazzy install" in p.stdout
    assert not (tmp_path / ".venv").exists()
