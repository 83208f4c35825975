"""Launching real runs from tests, and reading what the launcher prints while they go."""
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
LAUNCH = [sys.executable, str(ROOT / "scripts" / "launch.py")]


def launch(out, run_id, *args, env=None):
    return subprocess.Popen([*LAUNCH, "--out", str(out), "--run-id", run_id, "--quiet", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)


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
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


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
