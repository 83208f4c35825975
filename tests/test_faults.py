"""Faults on the real graph: killed nodes, signals, bad input, a stalled feedback source and
resumed runs, each checked from the run's MCAP (read by our reader and by rosbags)."""
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
import yaml
from bci_learning.hf_learning import HFConfig, HFLearner
from bci_learning.mcap_log import is_finished
from bci_learning.nets import one_thread
from bci_learning.run_summary import load_run, read_topics, summarize
from bci_msgs.msg import Phase
from bci_sim.tasks import make_env
from graph_run import (LAUNCH, ROOT, bag_up_to, kill_mid_run, last_counters, launch, read_start, read_until,
                       started, status_counters)
from mcap.reader import make_reader
from small_disk import small_disk

# One node of each kind: the recorder (its MCAP recovered), the sim, the feedback source, and
# an RL actor in its namespace. The launcher watches every node the same way; the learners'
# kills are tested with their resumes below. (Every node once, 10 runs, cost 5 minutes of CI.)
HF_NODES = ["recorder", "sim", "oracle"]
RL_NODES = ["actor_0.actor"]
EVERY_NODE = {"recorder", "sim", "actor", "arbiter", "oracle", "hf_learner", "evaluator", "ppo_learner", "actor_0.sim",
              "actor_0.actor"}


@pytest.mark.parametrize("node", HF_NODES + RL_NODES)
def test_a_killed_node_stops_the_run_by_name_within_a_second_and_the_log_stays_a_bag(tmp_path, node):
    rl = node in RL_NODES
    proc = launch(tmp_path, "run", "--labels", "2" if rl else "1000", "--no-aq", "--human-pace", "0.2",
                  "--feedback-timeout", "0.5", "--rl-steps", "100000", "--seed", "2")
    lines, pids, _ = read_start(proc)
    assert set(pids) == EVERY_NODE  # each started, and so watched, by the launcher
    environ = (pathlib.Path("/proc") / str(pids[node]) / "environ").read_bytes().split(b"\0")
    profile = f"FASTRTPS_DEFAULT_PROFILES_FILE={ROOT / 'scripts' / 'fastdds.xml'}".encode()
    assert profile in environ  # the heartbeat period that lets a node stop without waiting 3 s for acks
    if rl:
        read_until(proc, "phase RL started", lines)
    time.sleep(1.5)
    noticed_in, notice, rest, killed_at = kill_mid_run(proc, pids[node])
    assert proc.returncode == 1, rest
    assert f"stopping: {node} died" in notice and noticed_in < 1.0
    assert f"node '{node}' exited with code -9" in rest
    messages = bag_up_to(tmp_path / "run", killed_at)  # rosbags opens the run folder as a bag
    recovered = json.loads((tmp_path / "run" / "summary.json").read_text())["recovered"]
    assert recovered == (node == "recorder") == (tmp_path / "run" / "run.mcap.killed").exists()
    # every node reports its counters each second: no hole in what was kept before the kill
    reports = np.array([t for topic, t, _ in messages if topic.endswith("/diagnostics") and t <= killed_at])
    assert np.diff(reports).max() < 1.5e9


def test_a_hung_node_stops_the_run_by_name_and_the_log_stays_a_bag(tmp_path):
    """Alive but silent (SIGSTOP stands for a deadlock or a driver call that never returns): a node
    that sends no status for --hung-after seconds is killed and the run stops, naming it."""
    proc = launch(tmp_path, "hung", "--labels", "1000", "--no-aq", "--human-pace", "0.2", "--rl-steps", "0",
                  "--hung-after", "3", "--seed", "2")
    _, pids, _ = read_start(proc)
    time.sleep(1.5)
    stopped_at = time.time_ns()
    os.kill(pids["sim"], signal.SIGSTOP)
    notice = read_until(proc, "stopping:")[-1]
    noticed_in = (time.time_ns() - stopped_at) * 1e-9
    rest = proc.communicate(timeout=60)[0]
    assert proc.returncode == 1, rest
    assert "stopping: sim sent no status for 3 s (hung)" in notice and 2.0 < noticed_in < 6.0, (notice, noticed_in)
    assert "node 'sim' hung and was killed" in rest
    summary = json.loads((tmp_path / "hung" / "summary.json").read_text())
    assert summary["stop_reason"] == "sim sent no status for 3 s (hung)" and not summary["recovered"]
    bag_up_to(tmp_path / "hung", stopped_at)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_stop_the_run_and_finalise_the_mcap(tmp_path, sig):
    proc = launch(tmp_path, "stopped", "--rl-steps", "0", "--labels", "0", "--steps", "1000000", "--eps-aq", "0")
    read_start(proc)
    time.sleep(1.0)
    proc.send_signal(signal.SIGUSR1)  # prints where the launcher is, and the run goes on
    early = subprocess.run([*LAUNCH, "--resume", str(tmp_path / "stopped")], capture_output=True, text=True, timeout=60)
    assert early.returncode == 2 and "that run is still going" in early.stderr, early.stderr  # two runs of one
    proc.send_signal(sig)
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 130, out
    assert "stopping: interrupted" in out
    assert re.search(r'File ".*launch\.py", line \d+ in main', out.split("stopping:")[0]), out
    with open(tmp_path / "stopped" / "run.mcap", "rb") as f:  # summary and index written: not truncated
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 100 and summary.chunk_indexes
    assert json.loads((tmp_path / "stopped" / "summary.json").read_text())["stop_reason"] == "interrupted"


def test_a_run_interrupted_while_its_graph_comes_up_stops_as_interrupted_and_resumes(tmp_path):
    """Ctrl-C before the phase starts: the same stop as mid-run, not a traceback with exit 0; its
    resume (a checkpoint of no labels, a log of none) runs the HF phase from the start."""
    proc = launch(tmp_path, "early", "--rl-steps", "0", "--labels", "10", "--human-pace", "0.05")
    read_until(proc, "started evaluator")  # the last node: the graph is some seconds from up
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 130 and "stopping: interrupted" in out and "Traceback" not in out, out
    assert "phase HF started" not in out
    summary = json.loads((tmp_path / "early" / "summary.json").read_text())
    assert summary["stop_reason"] == "interrupted" and summary["labels"] == 0 and not summary["truncated"]
    resume(tmp_path, "early", "again", 120)
    summary = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert summary["labels"] == 10 and summary["stop_reason"] == "label budget of 10 reached", summary


def test_a_run_interrupted_as_soon_as_its_directory_is_made_stops_as_interrupted(tmp_path):
    """Ctrl-C before any node started: a KeyboardInterrupt traceback (exit -2, no summary) once;
    and should the nodes still be importing when they are stopped, no run.mcap to summarise
    (seen on a slow machine by the test above: exit 1)."""
    proc = launch(tmp_path, "first", "--rl-steps", "0", "--labels", "10")
    read_until(proc, "[launch] run first in ")
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 130 and "stopping: interrupted" in out and "KeyboardInterrupt" not in out, out
    summary = json.loads((tmp_path / "first" / "summary.json").read_text())
    assert summary["stop_reason"] == "interrupted" and summary["labels"] == 0


def test_a_launcher_whose_output_is_no_longer_read_runs_on_to_the_end(tmp_path):
    """`launch.py | head -3`: its next print met a closed pipe, and the BrokenPipeError ended the
    launcher and its nodes at the start, leaving a run without a log. Now the rest goes nowhere."""
    proc = launch(tmp_path, "headless", "--rl-steps", "0", "--labels", "6", "--no-aq", "--human-pace", "0.05")
    read_until(proc, "[launch] run headless in ")
    proc.stdout.close()  # the reader goes, as head does after its lines
    assert proc.wait(timeout=120) == 0
    summary = json.loads((tmp_path / "headless" / "summary.json").read_text())
    assert summary["labels"] == 6 and summary["stop_reason"] == "label budget of 6 reached" and not summary["truncated"]


def test_bad_input_is_counted_and_a_dead_node_stops_the_run(tmp_path):
    proc = launch(tmp_path, "faults", "--rl-steps", "0", "--labels", "0", "--timeout", "120", "--human-pace", "0.2",
                  "--feedback-timeout", "0.5", "--camera-rate", "2", "--seed", "1")
    lines, pids, domain = read_start(proc)
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    subprocess.run([sys.executable, str(ROOT / "tests" / "inject_bad_input.py")], env=env, check=True, timeout=60)
    time.sleep(1.5)  # counters go out every second
    os.kill(pids["oracle"], signal.SIGKILL)
    rest = proc.communicate(timeout=60)[0]
    assert proc.returncode == 1
    assert "node 'oracle' exited" in rest
    topics = read_topics(tmp_path / "faults")  # the MCAP of a failed run stays readable
    counters = {}
    for _, msg in topics["diagnostics"]:
        for status in msg.status:
            counters[status.name.split("/")[-1]] = status_counters(status)
    assert counters["actor"]["bad_state"] >= 2
    assert counters["arbiter"]["bad_state"] >= 1 and counters["arbiter"]["unknown_query"] >= 1
    assert counters["sim"]["bad_action"] >= 1
    assert counters["oracle"]["bad_query"] >= 1
    assert counters["hf_learner"]["bad_feedback"] >= 1
    assert counters["actor"]["bad_weights"] >= 1 and counters["evaluator"]["bad_weights"] >= 1
    assert counters["camera"]["bad_joint_state"] >= 1
    assert len(topics["feedback"]) >= 1  # the graph kept running through the bad input


def test_a_stalled_feedback_source_times_out_and_its_late_answers_are_refused(tmp_path):
    proc = launch(tmp_path, "stall", "--labels", "20", "--no-aq", "--human-pace", "0.1", "--feedback-timeout", "0.4",
                  "--rl-steps", "0", "--seed", "7")
    _, pids, _ = read_start(proc)
    time.sleep(0.5)
    os.kill(pids["oracle"], signal.SIGSTOP)  # a decoder that hangs, then catches up
    time.sleep(2.5)
    os.kill(pids["oracle"], signal.SIGCONT)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 0, out
    topics = read_topics(tmp_path / "stall")
    feedback = [m for _, m in topics["feedback"]]
    unanswered = [f.query_id for f in feedback if f.label < 0]
    assert len(unanswered) >= 3  # the stall outlasted several queries' timeouts
    assert len(feedback) - len(unanswered) == 20  # and the run still collected its labels
    arbiter, hf = topics["arbiter/stats"][-1][1], topics["hf/stats"][-1][1]
    assert arbiter.values[arbiter.names.index("timeouts")] == len(unanswered)
    assert hf.values[hf.names.index("timeouts")] == len(unanswered) and hf.labels == 20
    assert last_counters(topics, "arbiter")["unknown_query"] >= 1  # answers that came after their timeout
    assert json.loads((tmp_path / "stall" / "summary.json").read_text())["timeouts"] == len(unanswered)


def hf_learner_fed(run_dir, feedback) -> HFLearner:
    """F-hat as the run's configuration makes it, fed these labels in order from scratch, on one
    thread as in the node (on an AMD EPYC two threads round differently)."""
    config = yaml.safe_load((run_dir / "config.yaml").read_text())["hf_learner"]
    env = make_env(config["task"])
    learner = HFLearner(HFConfig(**{k: config[k] for k in HFConfig.__dataclass_fields__}),
                        *env.observation_bounds(), env.action_space.n, config["seed"], truth=env.table.optimal)
    with one_thread():
        for f in feedback:
            learner.add_label(list(f.observation), f.action, f.label, f.state_id)
    return learner


def kill_after_checkpoint(proc, pids, node, checkpoint, wait_s, settle_s=0.5) -> None:
    """Once `checkpoint` exists (and settle_s more), kill -9 the learner `node`: the run stops naming it."""
    deadline = time.time() + wait_s
    while not checkpoint.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert checkpoint.exists() and proc.poll() is None
    time.sleep(settle_s)
    _, _, rest, _ = kill_mid_run(proc, pids[node])
    assert proc.returncode == 1 and f"node '{node}' exited" in rest


def resume(out, first: str, second: str, timeout: float) -> None:
    """The run out/first resumed as out/second: beside it, where no --out is given. While that
    goes, a second resume of out/first is refused: two runs going on from one would fork it."""
    proc = started([*LAUNCH, "--run-id", second, "--quiet", "--resume", str(out / first)])
    lines = read_until(proc, "[launch] run ")  # its locks held, its graph some seconds from up
    again = subprocess.run([*LAUNCH, "--run-id", "fork", "--resume", str(out / first)], capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 2 and "another launcher is resuming it" in again.stderr, again.stderr
    rest = proc.communicate(timeout=timeout)[0]
    assert proc.returncode == 0, "".join(lines) + rest


def test_a_run_resumed_after_its_hf_learner_was_killed_counts_every_label_once(tmp_path):
    proc = launch(tmp_path, "first", "--labels", "16", "--no-aq", "--human-pace", "0.1", "--feedback-timeout", "1.0",
                  "--rl-steps", "0", "--hf-checkpoint-every", "4", "--seed", "5")
    _, pids, _ = read_start(proc)
    checkpoint = tmp_path / "first" / "hf_checkpoint.pt"
    kill_after_checkpoint(proc, pids, "hf_learner", checkpoint, 60)  # a few labels more than the checkpoint holds
    in_checkpoint = len(torch.load(checkpoint, weights_only=True)["query_ids"])
    first = read_topics(tmp_path / "first")
    labelled = [f for _, f in first["feedback"] if f.label >= 0]
    assert 4 <= in_checkpoint < len(labelled) < 16

    resume(tmp_path, "first", "second", 120)
    second = read_topics(tmp_path / "second")
    stats = [m for _, m in second["hf/stats"]]
    # every label of the first run's log, once: from the checkpoint and re-applied from the MCAP
    assert stats[0].labels == stats[0].version == len(labelled)
    weights = [m for _, m in second["hf/weights"]]
    replayed = hf_learner_fed(tmp_path / "first", labelled)
    assert np.array_equal(np.asarray(weights[0].data, np.float32), replayed.weights()[2])
    assert stats[0].purified_size == len(replayed.purify())
    # then the phase goes on to the budget, numbering queries and episodes on from the first run
    new = [f for _, f in second["feedback"] if f.label >= 0]
    assert stats[-1].labels == len(labelled) + len(new) == 16 and stats[-1].done
    assert min(q.query_id for _, q in second["query"]) == max(q.query_id for _, q in first["query"]) + 1
    assert second["state"][0][1].episode == max(s.episode for _, s in first["state"]) + 1
    assert {f.query_id for f in new}.isdisjoint(f.query_id for f in labelled)
    assert [m.phase for _, m in second["phase"]] == [Phase.PHASE_HF, Phase.PHASE_DONE]


def test_actors_waiting_on_a_stalled_learner_presume_their_segments_lost_and_send_on(tmp_path):
    proc = launch(tmp_path, "stall", "--no-hf", "--rl-steps", "6000", "--actors", "2", "--ack-timeout", "1",
                  "--eval-every-rl", "1000", "--seed", "9")
    text = "".join(read_until(proc, "phase RL started"))
    learner = int(re.search(r"started ppo_learner \(pid (\d+)\)", text)[1])
    time.sleep(1.0)
    os.kill(learner, signal.SIGSTOP)  # a learner that hangs (its acknowledgements stop), then catches up
    logs = [tmp_path / "stall" / "logs" / f"actor_{k}.actor.log" for k in (0, 1)]
    deadline = time.time() + 60
    while not all("presumed lost" in log.read_text() for log in logs) and time.time() < deadline:
        time.sleep(0.2)
    os.kill(learner, signal.SIGCONT)
    out = proc.communicate(timeout=180)[0]
    assert proc.returncode == 0, out
    topics = read_topics(tmp_path / "stall")
    presumed = [last_counters(topics, f"actor_{k}/actor", f"actor_{k}/diagnostics")["presumed_lost"] for k in (0, 1)]
    assert min(presumed) >= 1  # each actor gave up waiting at least once, and sent on
    stats = topics["rl/stats"][-1][1]
    assert stats.done and stats.values[stats.names.index("rollouts_lost")] == 0  # they were late, not lost


def test_a_killed_ppo_learner_stops_the_run_and_the_run_resumes_from_its_checkpoints(tmp_path):
    proc = launch(tmp_path, "first", "--labels", "4", "--no-aq", "--human-pace", "0.3", "--feedback-timeout", "1.0",
                  "--rl-steps", "8000", "--rl-checkpoint-every", "2", "--seed", "8")
    _, pids, _ = read_start(proc)
    checkpoint = tmp_path / "first" / "rl_checkpoint.pt"
    kill_after_checkpoint(proc, pids, "ppo_learner", checkpoint, 120)
    done_before = torch.load(checkpoint, weights_only=True)["steps"]
    assert 0 < done_before < 8000

    resume(tmp_path, "first", "second", 300)
    topics = read_topics(tmp_path / "second")
    stats = [m for _, m in topics["rl/stats"]]
    assert stats[0].steps >= done_before and stats[-1].steps >= 8000 and stats[-1].done
    assert [m.phase for _, m in topics["phase"]] == [Phase.PHASE_RL, Phase.PHASE_DONE]
    assert "query" not in topics  # no HF phase again: F-hat came from the checkpoint
    behaviour = [b for _, m in topics["rollout"] for b in m.behaviour]
    guided_left = max(0, 1600 - done_before)  # 20% of t_RL, less what the first run did
    assert behaviour[:guided_left] == ["hf"] * guided_left and set(behaviour[guided_left:]) <= {"rl"}
    before = read_topics(tmp_path / "first", topics=("actor_0/state",))["actor_0/state"]
    assert topics["actor_0/state"][0][1].episode == max(s.episode for _, s in before) + 1  # new start cells
    runs = sorted(tmp_path.iterdir())
    again = subprocess.run([*LAUNCH, "--out", str(tmp_path), "--quiet", "--resume", str(tmp_path / "second")],
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "its RL phase ended (" in again.stderr, again.stderr  # a finished run
    (tmp_path / "first" / "rl_checkpoint.pt").write_bytes(b"\x80\x02junk")  # a torn or foreign checkpoint
    torn = subprocess.run([*LAUNCH, "--out", str(tmp_path), "--quiet", "--resume", str(tmp_path / "first")],
                          capture_output=True, text=True, timeout=60)
    assert torn.returncode == 2 and "rl_checkpoint.pt is not a checkpoint (" in torn.stderr, torn.stderr
    for changed, named in ((["--labels", "600", "--seed", "3"], "--labels, --seed: not used with --resume"),
                           (["--only", "learners", "--domain-id", "5"], "--only learners: the run in --resume ran whole")):
        p = subprocess.run([*LAUNCH, "--out", str(tmp_path), "--resume", str(tmp_path / "second"), *changed],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and named in p.stderr, p.stderr  # its config.yaml decides
    assert sorted(tmp_path.iterdir()) == runs


def test_a_run_directory_that_cannot_be_written_is_refused_before_any_node_starts(tmp_path):
    with small_disk(tmp_path / "disk", read_only=True) as disk:
        refused = subprocess.run([*LAUNCH, "--out", str(disk.path), "--min-free-mb", "1"], capture_output=True,
                                 text=True, timeout=60)
    assert refused.returncode == 2, refused.stderr
    assert "launch.py: error: cannot write the run directory: [Errno 30] Read-only file system" in refused.stderr
    assert "started" not in refused.stdout


def test_a_run_whose_disk_runs_low_stops_while_there_is_room_and_its_log_and_checkpoints_finish_whole(tmp_path):
    with small_disk(tmp_path / "disk") as disk:
        refused = subprocess.run([*LAUNCH, "--out", str(disk.path), "--min-free-mb", "64"], capture_output=True,
                                 text=True, timeout=60)
        assert refused.returncode == 2 and "MiB free on the disk of" in refused.stderr, refused.stderr
        assert "(--min-free-mb 64): make room, or give another --out" in refused.stderr
        assert not list(disk.path.iterdir())  # refused before anything was made
        disk.leave(int(2.6 * 2 ** 20))
        proc = launch(disk.path, "run", "--labels", "20", "--no-aq", "--human-pace", "0.05", "--rl-steps", "1000000",
                      "--min-free-mb", "2", "--timeout", "120")
        out = proc.communicate(timeout=180)[0]
        run = disk.path / "run"
        assert proc.returncode == 1, out
        assert "stopped before it fills, so that the log and the checkpoints finish whole" in out
        assert is_finished(run / "run.mcap") and not (run / "run.mcap.killed").exists()
        summary = json.loads((run / "summary.json").read_text())
        assert "MiB free on the disk of" in summary["stop_reason"] and summary["rl_steps"] > 0
        for name in ("hf_checkpoint.pt", "rl_checkpoint.pt"):
            torch.load(run / name, weights_only=True)
        assert not list(run.rglob("*.tmp"))
        topics = read_topics(run)
        assert last_counters(topics, "ppo_learner")["checkpoint_failed"] == 0


def test_a_disk_that_fills_stops_the_run_naming_the_recorder_and_what_it_flushed_stays_readable(tmp_path):
    """Past --min-free-mb (here 0, or another program filling the disk faster than the launcher
    looks): the recorder stops at its first failed write, and nothing is lost that was on disk."""
    with small_disk(tmp_path / "disk") as disk:
        disk.leave(512 * 1024)
        proc = launch(disk.path, "run", "--labels", "20", "--no-aq", "--human-pace", "0.05", "--rl-steps", "1000000",
                      "--min-free-mb", "0", "--timeout", "120")
        out = proc.communicate(timeout=180)[0]
        run = disk.path / "run"
        assert proc.returncode == 1 and "stopping: recorder died" in out, out
        assert "node 'recorder' exited with code 1" in out and "No space left on device. Stopped recording" in out
        assert "could not be rewritten as a finished bag" in out and f"inspect_log.py recover {run}" in out
        assert not any("Traceback" in log.read_text() for log in (run / "logs").iterdir())  # each node said why
        torn = summarize(run)
        assert torn["truncated"] and torn["steps"] > 0
        assert not list(run.rglob("*.tmp")) and not (run / "summary.json").exists()
        assert f"could not write {run / 'summary.json'}" in out  # ... and the figures are printed instead
        printed = json.loads(out[out.index("\n{\n") + 1:out.index("[launch] MCAP log")])
        assert printed["steps"] == torn["steps"] and printed["truncated"] and printed["stop_reason"] == "recorder died"
        for checkpoint in run.glob("*.pt"):  # whole, if there was room for one
            torch.load(checkpoint, weights_only=True)
        disk.make_room()
        recovered = subprocess.run([sys.executable, str(ROOT / "scripts" / "inspect_log.py"), "recover", str(run)],
                                   capture_output=True, text=True, timeout=60)
        assert recovered.returncode == 0, recovered.stderr
        assert not load_run(run).truncated and summarize(run)["messages"] == torn["messages"]
