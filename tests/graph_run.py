"""Launching real runs from tests, and reading what the launcher prints while they go."""
import importlib.util
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from bci_sim.node_utils import seconds
from bci_sim.tasks import make_env

ROOT = pathlib.Path(__file__).resolve().parent.parent
LAUNCH = [sys.executable, str(ROOT / "scripts" / "launch.py")]
# the interpreter the venv was made from: none of the venv's libraries
BASE_PYTHON = pathlib.Path(sys.base_prefix, "bin", f"python{sys.version_info.major}.{sys.version_info.minor}")
PLAIN_SHELL = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root")}  # neither the venv nor ROS sourced


LAUNCHED = []  # every launch a test started, so that none outlives its test (conftest.py)
LEASES = []  # the domains this test process holds for nodes it starts by hand, until it ends
_spec = importlib.util.spec_from_file_location("domain_lease", ROOT / "scripts" / "domain_lease.py")
_domain_lease = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_domain_lease)
DomainLease = _domain_lease.DomainLease


def own_domain() -> str:
    """A ROS domain for nodes a test starts by hand, leased as a launcher leases its run's
    (scripts/domain_lease.py): make test runs two test files at once, and the launches of the
    other must not land on it."""
    LEASES.append(DomainLease())
    return str(LEASES[-1].domain)


def own_domain_env() -> dict:
    """This process's environment, on a domain of its own (own_domain) and discovering only this machine."""
    return {**os.environ, "ROS_DOMAIN_ID": own_domain(), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def launch(out, run_id, *args, env=None):
    return started([*LAUNCH, "--out", str(out), "--run-id", run_id, "--quiet", *args], env=env)


def started(cmd, env=None, stderr=subprocess.STDOUT) -> subprocess.Popen:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=stderr, text=True, env=env)
    LAUNCHED.append(proc)
    return proc


def run_to_end(cmd, timeout: float) -> subprocess.CompletedProcess:
    """subprocess.run(cmd, capture_output=True) for a script that may start a launch: one still
    running after `timeout` fails the test with where it was (stop_leftovers)."""
    proc = started(cmd, stderr=subprocess.PIPE)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{pathlib.Path(cmd[1]).name} still running after {timeout:g} s\n" + "\n".join(stop_leftovers()))
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def stop_leftovers() -> list:
    """Stops the launches still running, each first asked where it is (SIGUSR1: launch.py's
    faulthandler prints every thread's stack), its nodes with it -> the end of what each printed."""
    left = [p for p in LAUNCHED if p.poll() is None]
    LAUNCHED.clear()
    if not left:
        return []
    for p in left:
        p.send_signal(signal.SIGUSR1)
    time.sleep(1.0)
    report = []
    for p in left:
        p.kill()
        out, err = p.communicate(timeout=60)
        report.append(f"--- {' '.join(map(str, p.args[1:4]))} ... was still running; the end of its output:\n"
                      f"{(out or '')[-6000:]}{(err or '')[-6000:]}")
    return report


def read_until(proc, text, lines=None) -> list:
    """The launcher's output lines up to and including the first one holding `text`."""
    lines = [] if lines is None else lines
    while not lines or text not in lines[-1]:
        line = proc.stdout.readline()
        assert line, "".join(lines) + f"\n(the launcher ended before printing {text!r})"
        lines.append(line)
    return lines


def read_start(proc):
    """The launcher's output up to the start of the HF phase -> (lines, {key: pid}, ROS domain)."""
    lines = read_until(proc, "phase HF started")
    text = "".join(lines)
    pids = {m[1]: int(m[2]) for m in re.finditer(r"started ([\w.]+) \(pid (\d+)\)", text)}
    return lines, pids, re.search(r"ROS_DOMAIN_ID=(\d+)", text)[1]


def stamp(msg) -> float:
    return seconds(msg.header.stamp)


def status_counters(status) -> dict:
    """A node's counters as one DiagnosticStatus carries them."""
    return {kv.key: int(kv.value) for kv in status.values}


def last_counters(topics, node, topic="diagnostics") -> dict:
    """The last counters a node published on a run's diagnostics topic (an RL actor's are on actor_k/diagnostics)."""
    return status_counters([s for _, m in topics[topic] for s in m.status if s.name.endswith("/" + node)][-1])


def read_bag(run_dir) -> list:
    """Every message of a run folder read by `rosbags` (not by our reader) as (topic, log time ns,
    message), the bci_msgs types registered from the schemas the bag carries."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(run_dir) as reader:
        for conn in reader.connections:
            if conn.msgtype.startswith("bci_msgs/"):
                typestore.register(get_types_from_msg(conn.msgdef.data.split("=" * 80)[0], conn.msgtype))
        messages = [(conn.topic, t, typestore.deserialize_cdr(raw, conn.msgtype)) for conn, t, raw in reader.messages()]
        assert len(messages) == reader.message_count
    return messages


def kill_mid_run(proc, pid) -> tuple:
    """SIGKILL one node of a running launch -> (seconds until the launcher said it stops, that
    line, the rest of its output, the kill's time in ns)."""
    killed_at = time.time_ns()
    os.kill(pid, signal.SIGKILL)
    notice = read_until(proc, "stopping:")[-1]
    noticed_in = (time.time_ns() - killed_at) * 1e-9
    return noticed_in, notice, proc.communicate(timeout=60)[0], killed_at


def bag_up_to(run_dir, killed_at) -> list:
    """The run folder read by rosbags, checked as a finished bag holding data up to within a
    second of the kill; returns its messages."""
    from mcap.reader import make_reader
    messages = read_bag(run_dir)
    with open(pathlib.Path(run_dir, "run.mcap"), "rb") as f:  # the file has its summary and index
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes and summary.statistics.message_count == len(messages)
    before_kill = max(t for _, t, _ in messages if t <= killed_at)
    assert killed_at - before_kill < 1e9  # at most the last second before the kill is lost
    return messages


def replay_matches(topics, seed, task="reaching"):
    """The logged states equal the env core replayed on the logged actions."""
    env = make_env(task, seed=seed)
    states = [m for _, m in topics["state"]]
    actions = [m for _, m in topics["action"]]
    assert states and actions
    by_step = {(s.episode, s.step): s for s in states}
    episode = -1
    for a in actions:
        if a.episode != episode:
            obs, info = env.reset(options={"episode": a.episode})
            episode = a.episode
            first = by_step[(a.episode, 0)]
            assert first.state_id == info["state_id"] and np.allclose(first.observation, obs)
        obs, reward, term, trunc, info = env.step(a.action)
        logged = by_step.get((a.episode, a.step + 1))
        if logged is None:  # the run stopped before the sim answered the last action
            assert a is actions[-1]
            continue
        assert logged.state_id == info["state_id"] and np.allclose(logged.observation, obs)
        assert logged.reward == pytest.approx(reward) and logged.done == (term or trunc)
    return len(actions)
