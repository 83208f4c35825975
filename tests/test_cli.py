"""Every script's --help says what each option does and, where it has one, its default."""
import re
import subprocess
import sys

import pytest

from graph_run import ROOT

SCRIPTS = ["launch", "experiment", "inspect_log", "bench", "train_eeg", "collect_offline", "export_calibration",
           "lsl_stream", "foxglove_layout"]


def option_entries(help_text: str) -> list:
    """The option entries of an argparse --help, each a list of its lines."""
    entries = []
    for line in help_text.split("options:\n", 1)[1].splitlines():
        if re.match(r"  -", line):
            entries.append([line])
        elif entries and line.startswith("   "):
            entries[-1].append(line)
    return entries


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_option_has_its_help(script):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / f"{script}.py"), "--help"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    # an entry without help is its invocation alone: one line with no gap before a help text
    bare = [e[0].strip() for e in option_entries(p.stdout) if len(e) == 1 and "  " not in e[0].strip()]
    assert bare == []


def test_the_launcher_help_gives_the_defaults():
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "launch.py"), "--help"], capture_output=True,
                       text=True, timeout=120)
    entries = {e[0].split()[0]: " ".join(" ".join(e).split()) for e in option_entries(p.stdout)}
    assert entries["--accuracy"].endswith("simulated oracle accuracy C (default: 0.7)")
    assert entries["--steps"].endswith("(0: no limit) (default: 0)")  # a default of 0 is still one
    assert "default" not in entries["--gui"] and "default" not in entries["--eeg-file"]  # off, and none
    assert entries["--urdf"].count("default") == 1  # its own wording, not a second "(default: )"
