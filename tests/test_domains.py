"""Runs of different users on one machine take their ROS domains from one lock directory
(scripts/domain_lease.py): localhost discovery crosses users, so two users' runs must not share a
domain, and a second user must not fail where the first made the directory."""
import functools
import os
import pathlib
import pwd
import shutil
import subprocess
import sys

import pytest
from graph_run import LAUNCH, ROOT, DomainLease

DOMAINS = range(1, 233)


# user nobody may be kept out of this checkout and of root's home, where the venv's interpreter may live
# (pyenv): the module is stdlib only, so the system's Python serves as well
PYTHONS = (os.path.realpath(sys.executable), "/usr/bin/python3")


def as_nobody(code: str, python: str) -> subprocess.CompletedProcess:
    return subprocess.run(["runuser", "-u", "nobody", "--", python, "-c", code], capture_output=True, text=True,
                          timeout=30, cwd="/")


@functools.cache
def nobody_python():
    """The first of PYTHONS that user nobody can run (None: neither)."""
    return next((p for p in PYTHONS if as_nobody("pass", p).returncode == 0), None)


def lease_as_nobody(lock_dir: pathlib.Path) -> subprocess.CompletedProcess:
    """A lease taken by a process of user nobody (the module's text goes in as the code to run)."""
    return as_nobody(f"{(ROOT / 'scripts' / 'domain_lease.py').read_text()}\n"
                     f"DomainLease.LOCK_DIR = pathlib.Path({str(lock_dir)!r})\nprint(DomainLease().domain)",
                     nobody_python())


@pytest.fixture
def lock_dir(monkeypatch):
    """A lock directory as an older launcher left it: made by root, 755."""
    if os.geteuid() != 0 or not shutil.which("runuser"):
        pytest.skip("needs root and runuser to act as a second user")
    pwd.getpwnam("nobody")
    if nobody_python() is None:
        pytest.skip(f"user nobody can run none of {PYTHONS}")
    path = pathlib.Path(f"/tmp/bci-domains-test-{os.getpid()}")  # where nobody can reach it
    path.mkdir(mode=0o755)
    monkeypatch.setattr(DomainLease, "LOCK_DIR", path)
    yield path
    shutil.rmtree(path)


def test_a_second_user_leases_the_one_domain_the_first_does_not_hold(lock_dir):
    held = [DomainLease(d) for d in DOMAINS if d != 57]  # root's runs hold every domain but 57
    assert oct(lock_dir.stat().st_mode & 0o7777) == "0o1777"  # its owner opened it to every user
    p = lease_as_nobody(lock_dir)
    assert p.returncode == 0 and p.stdout.split() == ["57"], p.stderr
    held.append(DomainLease(57))  # root takes that one too, with nobody's lock file
    p = lease_as_nobody(lock_dir)
    assert p.returncode != 0 and "every one of the 232 ROS domains is held by another run" in p.stderr, p.stderr
    for lease in held:
        os.close(lease.fd)


def test_a_lock_directory_another_user_made_755_is_named_with_its_fix(lock_dir):
    p = lease_as_nobody(lock_dir)  # no lock file in it yet, and nobody cannot create one
    assert p.returncode != 0
    assert (f"{lock_dir} is not writable by this user, and 232 of the 232 ROS domains have no lock file in it "
            f"yet: its owner can run chmod 1777 {lock_dir}") in p.stderr, p.stderr


def test_a_run_with_no_domain_left_is_refused_by_name(tmp_path, monkeypatch):
    # in a lock directory of its own: holding the machine's would refuse the runs of tests beside it
    # (make test runs two files at once), and one of theirs ending would free a domain for this one
    monkeypatch.setattr(DomainLease, "LOCK_DIR", tmp_path / "locks")
    held = [DomainLease(d) for d in DOMAINS]
    try:
        p = subprocess.run([*LAUNCH, "--out", str(tmp_path / "runs"), "--labels", "3"], capture_output=True,
                           text=True, timeout=60, env={**os.environ, "BCI_DOMAIN_LOCK_DIR": str(tmp_path / "locks")})
    finally:
        for lease in held:
            os.close(lease.fd)
    assert p.returncode == 1, p.stdout + p.stderr
    assert "launch.py: error: every one of the 232 ROS domains is held by another run on this machine" in p.stderr
    assert "Traceback" not in p.stderr
