"""Every script starts from a plain shell, and its --help says what each option does and, where
it has one, its default."""
import re
import subprocess
import sys

import pytest

from graph_run import BASE_PYTHON, PLAIN_SHELL, ROOT

SCRIPTS = ["launch", "experiment", "inspect_log", "bench", "train_eeg", "collect_offline", "export_calibration",
           "lsl_stream", "foxglove_layout"]


def help_of(script: str) -> subprocess.CompletedProcess:
    """`python3 scripts/<script>.py --help` from a shell with neither the venv nor ROS sourced."""
    return subprocess.run([str(BASE_PYTHON), str(ROOT / "scripts" / f"{script}.py"), "--help"],
                          capture_output=True, text=True, env=PLAIN_SHELL, timeout=120)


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
def test_every_script_starts_and_every_option_has_its_help(script):
    p = help_of(script)
    assert p.returncode == 0, p.stderr
    # an entry without help is its invocation alone: one line with no gap before a help text
    bare = [e[0].strip() for e in option_entries(p.stdout) if len(e) == 1 and "  " not in e[0].strip()]
    assert bare == []


def test_the_launcher_help_gives_the_defaults():
    p = help_of("launch")
    entries = {e[0].split()[0]: " ".join(" ".join(e).split()) for e in option_entries(p.stdout)}
    assert entries["--accuracy"].endswith("simulated oracle accuracy C (default: 0.7)")
    assert entries["--steps"].endswith("(0: no limit) (default: 0)")  # a default of 0 is still one
    assert "default" not in entries["--gui"] and "default" not in entries["--eeg-file"]  # off, and none
    assert entries["--urdf"].count("default") == 1  # its own wording, not a second "(default: )"


@pytest.mark.parametrize("script, args", [("collect_offline", ["--sessions", "1"]),
                                          ("export_calibration", ["runs/none"]),
                                          ("experiment", ["hf", "--quick"])])
def test_an_output_folder_that_cannot_be_made_is_refused_before_any_work(tmp_path, script, args):
    (tmp_path / "notes").write_text("a file where --out names a folder")
    out = tmp_path / "notes" / "out"
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / f"{script}.py"), *args, "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert f"{script}.py: error: --out: cannot write {out}" in p.stderr


@pytest.mark.parametrize("script, args, named", [
    ("train_eeg", ["--epochs", "0"], "--epochs 0: an EEGNet trains for 1 or more"),  # wrote an untrained model
    ("train_eeg", ["--folds", "1"], "--folds 1: 0 (no cross-validation) or 2 and more"),
    ("lsl_stream", ["--chunk", "0"], "--chunk 0: must be >= 1"),  # streamed nothing, forever
    ("collect_offline", ["--sfreq", "nan"], "argument --sfreq: nan is not a finite number")])
def test_an_option_that_would_do_nothing_or_never_end_is_refused_before_any_work(tmp_path, script, args, named):
    recording = tmp_path / "none.bdf"  # refused before any recording is read
    head = {"train_eeg": [str(recording), "--out", str(tmp_path / "m.pt")], "lsl_stream": [str(recording)],
            "collect_offline": ["--out", str(tmp_path / "data")]}[script]
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / f"{script}.py"), *head, *args],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and f"{script}.py: error: {named}" in p.stderr and not p.stdout, p.stderr
    assert sorted(tmp_path.iterdir()) == []


@pytest.mark.parametrize("script, args, existing", [
    ("train_eeg", ["none.bdf", "--out", "S2.pt"], ["S2.pt"]),
    ("collect_offline", ["--sessions", "3", "--out", "."], ["S2_session01.bdf", "S2_session02.bdf"]),
    ("export_calibration", ["runs/cal00", "runs/cal01", "--out", "."], ["cal01.bdf"])])
def test_a_subjects_recordings_or_decoder_are_not_written_over_unless_asked(tmp_path, script, args, existing):
    for name in existing:  # each one an hour of a subject's time; the scripts wrote over them
        (tmp_path / name).write_text("a subject's calibration")
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / f"{script}.py"), *args], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    more = " (and 1 more of the 3 files it writes)" if len(existing) > 1 else ""
    assert p.returncode == 2 and not p.stdout, p.stderr
    assert f"{script}.py: error: {existing[0]} exists{more}: --overwrite replaces" in p.stderr
    assert all((tmp_path / name).read_text() == "a subject's calibration" for name in existing)
    assert sorted(f.name for f in tmp_path.iterdir()) == sorted(existing)


def test_overwrite_writes_over_them(tmp_path):
    (tmp_path / "S2_session00.bdf").write_text("a subject's calibration")
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "collect_offline.py"), "--sessions", "1", "--duration",
                        "4", "--period", "1", "--out", str(tmp_path), "--overwrite"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "S2_session00.bdf").read_bytes().startswith(b"\xffBIOSEMI")
