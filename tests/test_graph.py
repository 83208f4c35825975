"""The real graph: every node its own process over Fast DDS, checked from its MCAP alone."""
import csv
import io
import json
import os
import pathlib
import re
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest
import yaml
from bci_learning.rollouts import FlowControl
from bci_learning.run_summary import read_topics, report
from bci_learning.trained import load_policy
from bci_learning.weights import flat
from bci_msgs.msg import Phase
from bci_sim.reaching import ReachingEnv
from bci_sim.scene import package_asset
from bci_sim.tasks import make_env
from PIL import Image
from graph_run import (BASE_PYTHON, LAUNCH, PLAIN_SHELL, ROOT, last_counters, launch, own_domain_env, read_bag,
                       replay_matches, stamp, status_counters)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Runs side by side, in their own ROS domains: every step a query, no query at all,
    a short HF phase followed by PPO with two actors, and PPO alone with four."""
    out = tmp_path_factory.mktemp("runs")
    procs = {
        "queries": launch(out, "queries", "--labels", "6", "--rl-steps", "0", "--no-aq", "--human-pace", "0.3",
                          "--feedback-timeout", "1.0", "--seed", "3"),
        "fast": launch(out, "fast", "--rl-steps", "0", "--eps-aq", "0", "--labels", "0", "--steps", "300", "--seed", "4"),
        "rl": launch(out, "rl", "--labels", "6", "--no-aq", "--human-pace", "0.3", "--feedback-timeout", "1.0",
                     "--rl-steps", "2000", "--actors", "2", "--eval-every-rl", "2", "--camera-rate", "5", "--seed", "6"),
        "actors4": launch(out, "actors4", "--no-hf", "--rl-steps", "6000", "--actors", "4", "--eval-every-rl", "1000",
                          "--seed", "7"),
    }
    logs = {name: p.communicate(timeout=240)[0] for name, p in procs.items()}
    for name, p in procs.items():
        assert p.returncode == 0, logs[name]
    return {name: (out / name, logs[name]) for name in procs}


def step_delays(topics, queried):
    """Seconds from the arbiter releasing each action to the sim publishing its state."""
    state_time = {(m.episode, m.step): stamp(m) for _, m in topics["state"]}
    return [state_time[(a.episode, a.step + 1)] - stamp(a) for _, a in topics["action"]
            if a.queried == queried and (a.episode, a.step + 1) in state_time]


def strict_json(text: str):
    """JSON as a browser or jq reads it: NaN and Infinity are not numbers there."""
    return json.loads(text, parse_constant=lambda word: pytest.fail(f"{word} in the JSON"))


def test_every_step_a_query_run(runs):
    run_dir, log = runs["queries"]
    topics = read_topics(run_dir)
    feedback = [m for _, m in topics["feedback"]]
    queries = [m for _, m in topics["query"]]
    assert sum(f.label >= 0 for f in feedback) == 6                       # the label budget, exactly
    assert {q.query_id for q in queries} == {f.query_id for f in feedback}  # every query answered or timed out
    assert [a.queried for _, a in topics["action"]] == [True] * 6          # no AQ: every step a query
    assert min(step_delays(topics, queried=True)) >= 0.3                  # human pace
    replay_matches(topics, seed=3)
    summary = strict_json((run_dir / "summary.json").read_text())
    assert summary["mean_spl"] is None  # no episode ended: no mean, and the file stays standard JSON
    assert summary["labels"] == 6 and summary["stop_reason"] == "label budget of 6 reached"
    truth = ReachingEnv().table.optimal  # the hf_learner's account of the labels, checked from the log
    right = [truth[f.state_id, f.action] == f.label for f in feedback if f.label >= 0]
    assert summary["label_accuracy"] == pytest.approx(np.mean(right))
    assert summary["silent_nodes"] == []  # every node reported until the run stopped
    assert report(summary, topics=False) in log  # the run ends with its figures as inspect_log.py shows them
    assert "MCAP log:" in log


def test_no_query_run_is_not_slowed(runs):
    run_dir, _ = runs["fast"]
    topics = read_topics(run_dir)
    assert "query" not in topics and len(topics["action"]) == 300
    delays = step_delays(topics, queried=False)
    assert len(delays) >= 299 and np.median(delays) < 0.05   # nothing waits for a human
    assert replay_matches(topics, seed=4) == 300
    assert len(topics["episode"]) >= 3                        # episodes end and restart


def test_run_folder_opens_as_a_rosbag2_bag(runs):
    run_dir, _ = runs["queries"]
    messages = read_bag(run_dir)
    assert {"/bci/state", "/bci/action", "/bci/query", "/bci/feedback", "/bci/joint_states"} <= {t for t, _, _ in messages}
    assert [m.query_id for t, _, m in messages if t == "/bci/query"] == list(range(6))


def test_runs_launched_at_once_do_not_see_each_other(runs):
    """The fixture's four runs ran side by side, each in a ROS domain of its own: every log
    holds its own run only (its seed's states, its own topics)."""
    domains = {name: re.search(r"ROS_DOMAIN_ID=(\d+)", log)[1] for name, (_, log) in runs.items()}
    assert len(set(domains.values())) == 4
    logs = {name: read_topics(run_dir) for name, (run_dir, _) in runs.items()}
    for name, seed in (("queries", 3), ("fast", 4), ("rl", 6)):
        first = ReachingEnv(seed=seed).reset(options={"episode": 0})[1]["state_id"]
        assert logs[name]["state"][0][1].state_id == first, name
    assert "query" not in logs["fast"] and not any(t.startswith("actor_") for t in logs["queries"])
    assert "query" not in logs["actors4"] and "actor_3/state" in logs["actors4"] and "actor_2/state" not in logs["rl"]
    assert len(logs["queries"]["query"]) == 6 and len(logs["rl"]["query"]) == 6


def test_the_sims_of_clean_runs_reject_nothing(runs):
    """A rejection counter flags a fault: an action still on its way when its phase ends is
    not one (the sim counts it apart, as after_phase)."""
    for name, (run_dir, _) in runs.items():
        topics = read_topics(run_dir)
        last = {s.name: s for t, msgs in topics.items() if t.endswith("diagnostics") for _, m in msgs for s in m.status
                if s.name.endswith("/sim")}
        assert len(last) == {"queries": 1, "fast": 1, "rl": 3, "actors4": 4}[name], (name, sorted(last))
        for sim, status in last.items():
            counters = status_counters(status)
            assert counters["bad_action"] == counters["stale_action"] == counters["busy"] == 0, (name, sim, counters)


@pytest.mark.parametrize("bad, named", [
    (["--accuracy", "1.7"], "--accuracy 1.7"),
    (["--seed", "-1", "--rl-steps", "-5"], "--rl-steps -5, --seed -1: must be >= 0"),
    (["--human-pace", "-1"], "arbiter: human_pace_s must be >= 0"),
    (["--onset-timeout", "0"], "arbiter: human_pace_s must be >= 0, feedback_timeout_s and onset_timeout_s > 0"),
    # both pass a range check as written, and hung the graph: no step, or one query never ended
    (["--temperature", "nan"], "argument --temperature: nan is not a finite number"),
    (["--human-pace", "inf"], "argument --human-pace: inf is not a finite number"),
    (["--human-pace", "0.1", "--camera-rate", "50"], "--camera-rate 50: must be in 0..30 Hz"),
    (["--run-id", "../beside"], "--run-id '../beside': a run directory's name in --out, not a path"),
    (["--run-id", "a/b"], "--run-id 'a/b': a run directory's name in --out, not a path"),
    (["--network", "--peers", "10.0.0.2,300.1.1.1"], "--peers 300.1.1.1: cannot be resolved"),
    (["--urdf", "/no/such/robot.urdf"], "--urdf /no/such/robot.urdf: the reaching task cannot be built with it: "
                                        "[Errno 2] No such file or directory"),
    # an option the run would not use is refused, not ignored
    (["--no-hf", "--labels", "500", "--eps-aq", "0.4"], "--labels, --eps-aq: not used with --no-hf"),
    (["--rl-steps", "0", "--actors", "3"], "--actors: not used with --rl-steps 0"),
    (["--no-aq", "--eps-aq", "0.4", "--no-pb", "--eps-pb", "0.2"], "--eps-aq: not used with --no-aq"),
    (["--feedback", "eeg", "--accuracy", "0.9"], "--accuracy: not used with --feedback eeg"),
    (["--subject", "S3"], "--subject: not used with --feedback oracle"),
    (["--calibrate", "--subject", "S1", "--actors", "2"], "--actors: not used with --calibrate"),
    (["--only", "learners"], "--only starts part of a run: give the run's --domain-id")])
def test_bad_config_is_refused_before_any_node_starts(tmp_path, bad, named):
    out = tmp_path / "runs"
    p = subprocess.run([*LAUNCH, "--out", str(out), *bad], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and named in p.stderr, p.stderr
    assert "note:" not in p.stdout  # a value refused is not also remarked on
    assert not out.exists() and not (tmp_path / "beside").exists()


@pytest.mark.parametrize("task, urdf, why", [
    ("reaching", "one_link.urdf", ""),  # loads, but has no arm for IK to move, nor a base that drives
    ("navigation", "one_link.urdf", ""),
    # a mobile robot builds a reaching table, but its "end effector" reaches no cell: every
    # start's shortest path and every label of the oracle would be undefined
    ("reaching", "husky/husky.urdf", "81 of 81 start states have no collision-free path to the goal for this "
                                     "robot (0 of 4851 states are free)")])
def test_a_robot_the_task_cannot_use_is_refused_before_any_node_starts(tmp_path, task, urdf, why):
    if urdf == "one_link.urdf":
        urdf = tmp_path / urdf
        urdf.write_text('<robot name="one_link"><link name="base"/></robot>')
    p = subprocess.run([*LAUNCH, "--task", task, "--out", str(tmp_path / "runs"), "--urdf", str(urdf)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert f"launch.py: error: --urdf {urdf}: the {task} task cannot be built with it: {why}" in p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "runs").exists()


def test_a_run_with_another_robot_is_judged_and_evaluated_on_that_robots_table(tmp_path):
    """The robot decides which cells its arm reaches, and so the shortest paths: the Panda's
    table differs from the xArm6's in 351 of 4,060 free states. Every node that judges states
    builds the sim's; the oracle and the evaluator once built the xArm6's whatever --urdf said.
    At --human-pace 0 each query is announced as it is stepped (it once waited 1 s for an onset)."""
    robot = "franka_panda/panda.urdf"
    p = launch(tmp_path, "panda", "--urdf", robot, "--accuracy", "1", "--no-aq", "--labels", "200",
               "--human-pace", "0", "--rl-steps", "0", "--seed", "2")
    log = p.communicate(timeout=150)[0]
    assert p.returncode == 0, log
    topics = read_topics(tmp_path / "panda")
    truth, xarm = make_env("reaching", urdf=robot).table.optimal, make_env("reaching").table.optimal
    labels = [f for _, f in topics["feedback"] if f.label >= 0]
    assert len(labels) == 200 and all(bool(f.label) == truth[f.state_id, f.action] for f in labels)
    assert any(bool(f.label) != xarm[f.state_id, f.action] for f in labels)  # the xArm6's truth would not do
    params = yaml.safe_load((tmp_path / "panda" / "params.yaml").read_text())
    tables = {node: p["ros__parameters"]["urdf"] for node, p in params.items() if "task" in p["ros__parameters"]}
    assert {"/bci/oracle", "/bci/evaluator", "/bci/hf_learner", "/bci/actor"} < set(tables)
    assert set(tables.values()) == {robot}
    arbiter = dict(zip(topics["arbiter/stats"][-1][1].names, topics["arbiter/stats"][-1][1].values))
    assert arbiter["onsets_missed"] == 0


def test_a_run_id_that_is_taken_is_refused_and_its_run_kept(runs):
    run_dir, _ = runs["queries"]
    before = {f.name: f.stat().st_mtime_ns for f in run_dir.iterdir()}
    p = subprocess.run([*LAUNCH, "--out", str(run_dir.parent), "--run-id", "queries", "--labels", "3"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and f"{run_dir} already holds a run" in p.stderr, p.stderr
    assert {f.name: f.stat().st_mtime_ns for f in run_dir.iterdir()} == before


@pytest.mark.parametrize("package, node, parameter, why", [
    ("bci_sim", "sim", "seed:=-4", "Parameter seed out of range"),
    ("bci_learning", "hf_learner", "eps_pb:=1.5", "eps_pb must be in [0, 1), got 1.5"),
    # NaN passes a range check as written: a run with this temperature once took no step
    ("bci_learning", "actor", "temperature:=.nan", "temperature nan: must be finite"),
    ("bci_learning", "rl_actor", "ack_timeout_s:=.inf", "ack_timeout_s inf: must be finite"),
    # each of these was a ZeroDivisionError traceback, or a node that ran on and never evaluated
    ("bci_sim", "sim", "frame_rate:=0.0", "frame_rate 0.0: must be > 0.0"),
    ("bci_sim", "camera", "camera_rate:=0.0", "camera_rate 0.0: must be > 0.0"),
    ("bci_sim", "camera", "camera_size:=[0,0]", "camera_size [0, 0]: a width and a height of 1 pixel or more"),
    ("bci_eeg", "eeg_source", "speed:=0.0", "speed 0.0: must be > 0.0"),
    ("bci_learning", "evaluator", "eval_every:=0", "eval_every 0: must be >= 1"),
    ("bci_sim", "sim", "reward:=dense", "reward 'dense': one of sparse, rich"),  # was stepped as sparse
    ("bci_learning", "actor", "policy:=greedy", "policy 'greedy': one of 'uniform', 'hf', 'rl'")])  # a KeyError
def test_a_node_started_by_hand_refuses_a_bad_parameter_in_one_line(package, node, parameter, why):
    """As `ros2 run` starts it, without the launcher's checks: exit 2 and the reason, no traceback."""
    assert_refused(start_by_hand(package, node, [parameter]), node, why)


def start_by_hand(package, node, parameters) -> subprocess.Popen:
    from ament_index_python.packages import get_package_prefix
    exe = pathlib.Path(get_package_prefix(package), "lib", package, node)
    env = own_domain_env()
    args = [a for parameter in parameters for a in ("-p", parameter)]
    return subprocess.Popen([str(exe), "--ros-args", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)


def assert_refused(proc: subprocess.Popen, node, why):
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and f"[{node}] refused its parameters: " in err and why in err, err
    assert "Traceback" not in err and "weights_only=False" not in err


class RunsACommand:
    """What a malicious checkpoint would hold: unpickled, it would create `marker`."""
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_a_learner_refuses_a_file_to_resume_from_that_is_not_its_checkpoint(runs, tmp_path):
    """By hand, a learner's `resume` may name any file: a pickle that runs a command, a file of
    another kind, the other learner's checkpoint or one of another network size."""
    import torch
    rl_run = runs["rl"][0]
    marker, hostile, junk = tmp_path / "ran", tmp_path / "hostile.pt", tmp_path / "junk.pt"
    torch.save({"net": RunsACommand(marker)}, hostile)
    junk.write_bytes(b"not a checkpoint at all")
    cases = [("hf_learner", [f"resume:={hostile}"],
              "is not a checkpoint (torch.load with weights_only=True refused it: UnpicklingError)"),
             ("ppo_learner", [f"resume:={junk}"], "is not a checkpoint (torch.load with weights_only=True"),
             ("hf_learner", [f"resume:={rl_run / 'rl_checkpoint.pt'}"],
              "is not a checkpoint of this kind (it lacks query_ids)"),
             ("ppo_learner", [f"resume:={rl_run / 'hf_checkpoint.pt'}"],
              "not a checkpoint of the PPO learner with this configuration"),
             ("ppo_learner", [f"resume:={rl_run / 'rl_checkpoint.pt'}", "hidden:=64"], "size mismatch")]
    started = [(start_by_hand("bci_learning", node, parameters), node, why) for node, parameters, why in cases]
    for proc, node, why in started:
        assert_refused(proc, node, why)
    assert not marker.exists()


def test_nodes_started_by_hand_on_a_finished_run_keep_its_log_and_checkpoints(runs):
    """Given a run's directory (as by its params.yaml), the recorder would have truncated run.mcap
    and the learners written an untrained checkpoint over the run's when they stopped."""
    run_dir = runs["rl"][0]
    names = ("run.mcap", "metadata.yaml", "hf_checkpoint.pt", "rl_checkpoint.pt")
    kept = {name: (run_dir / name).read_bytes() for name in names}
    cases = [("recorder", [], f"run_dir {run_dir} already holds a run.mcap, which a recorder never writes over"),
             ("hf_learner", [], f"run_dir {run_dir} already holds hf_checkpoint.pt, which this learner would "
                                f"write over; give it a new run_dir, or resume:={run_dir / 'hf_checkpoint.pt'}"),
             ("ppo_learner", [f"resume:={run_dir / 'hf_checkpoint.pt'}"],
              f"run_dir {run_dir} already holds rl_checkpoint.pt")]
    started = [(start_by_hand("bci_learning", node, [f"run_dir:={run_dir}", *more]), node, why)
               for node, more, why in cases]
    for proc, node, why in started:
        assert_refused(proc, node, why)
    assert {name: (run_dir / name).read_bytes() for name in names} == kept


def inspect(*args, python=sys.executable):
    """scripts/inspect_log.py with no ROS environment at all, run by the venv's Python unless told."""
    return subprocess.run([python, str(ROOT / "scripts" / "inspect_log.py"), *map(str, args)],
                          capture_output=True, text=True, env=PLAIN_SHELL, timeout=120)


def evaluate(*args):
    """scripts/evaluate.py from a shell with neither the venv nor ROS sourced."""
    return subprocess.run([str(BASE_PYTHON), str(ROOT / "scripts" / "evaluate.py"), *map(str, args)],
                          capture_output=True, text=True, env=PLAIN_SHELL, timeout=120)


def test_evaluate_runs_the_checkpointed_policies_as_the_runs_evaluator_did(runs, tmp_path):
    run_dir, _ = runs["rl"]
    p = evaluate(run_dir, "--json")
    assert p.returncode == 0, p.stderr
    figures = strict_json(p.stdout)["policies"]
    topics = read_topics(run_dir)
    published = {pid: [w for _, w in topics[f"{pid}/weights"]][-1] for pid in ("hf", "rl")}
    assert {pid: f["version"] for pid, f in figures.items()} == {"hf": 6, "rl": 4}
    for pid, w in published.items():  # each checkpoint holds the weights its learner published last
        _, policy = load_policy(run_dir, pid)
        assert policy.version == w.version and np.array_equal(flat(policy.params)[2], np.float32(w.data))
        f = figures[pid]
        assert f["goals"] + f["collisions"] + f["timeouts"] == f["n_starts"] == 81
    # the run's evaluator judged both: pi_RL's version 4 by --eval-every-rl 2, and pi_HF's 6 (--eval-every 10)
    # as the version its learner ended the HF phase with
    assert [f["logged_spl"] for f in figures.values()] == pytest.approx([f["spl"] for f in figures.values()])
    assert [e.version for _, e in topics["eval"] if e.policy_id == "hf"] == [0, 6]

    gif = tmp_path / "gifs" / "rl.gif"  # its folder made (a traceback once the episodes had been played, before)
    p = evaluate(run_dir, "--policy", "rl", "--gif", gif, "--episodes", "2", "--pace", "0.05")
    assert p.returncode == 0, p.stderr
    steps = [int(s) for s in re.findall(r"after (\d+) steps", p.stdout)]
    assert len(steps) == 2, p.stdout
    with Image.open(gif) as image:  # PIL merges a still arm's frames, adding up their durations
        shown = sum(image.seek(k) or image.info["duration"] for k in range(image.n_frames))
    assert shown == 50 * sum(n + 1 for n in steps)  # every state of both episodes, the starts included

    assert "no rl_checkpoint.pt" in evaluate(runs["queries"][0], "--policy", "rl").stderr
    assert "--gui needs a display" in evaluate(run_dir, "--gui").stderr
    bad = tmp_path / "bad"
    shutil.copytree(run_dir, bad)
    (bad / "rl_checkpoint.pt").write_bytes(b"not a checkpoint")
    config = bad / "config.yaml"
    config.write_text(config.read_text().replace("hidden: 32", "hidden: 64"))
    for policy_id, why in (("rl", "rl_checkpoint.pt is not a checkpoint (torch.load with weights_only=True refused it"),
                           ("hf", "hf_checkpoint.pt does not fit the network of its run's config.yaml: "
                                  "body.0.weight: shape (32, 9), expected (64, 9)")):
        p = evaluate(bad, "--policy", policy_id)
        assert p.returncode == 2 and why in p.stderr and not p.stdout, p.stderr
    # a run from another machine, whose robot is not where its config.yaml says
    config.write_text(config.read_text().replace("hidden: 64", "hidden: 32").replace(
        "urdf: xarm/xarm6_robot.urdf", "urdf: /gone/xarm6_robot.urdf"))
    p = evaluate(bad, "--policy", "hf")
    assert p.returncode == 2 and "its reaching task cannot be built here: [Errno 2] No such file or directory: " \
        "'/gone/xarm6_robot.urdf'" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_inspector_figures_equal_what_the_log_holds(runs, tmp_path):
    run_dir, _ = runs["queries"]
    p = inspect(run_dir, "--json", "--plot", tmp_path / "figs" / "run.png", "--csv", tmp_path / "csv",
                "--view", tmp_path / "view.png")  # figs/ does not exist yet
    assert p.returncode == 0, p.stderr
    s = strict_json(p.stdout)
    topics = read_topics(run_dir)
    assert s["labels"] == 6 == s["label_budget"] and s["queries"] == len(topics["query"])
    arbiter = topics["arbiter/stats"][-1][1]
    assert s["revisit_queries"] == arbiter.values[arbiter.names.index("revisit_queries")] == 0  # no AQ: none
    assert s["steps"] == len(topics["action"]) and not s["truncated"] and s["seed"] == 3
    assert {k: v["count"] for k, v in s["topics"].items()} == {k: len(v) for k, v in topics.items()}
    assert [p["phase"] for p in s["phases"]] == ["hf", "done"]
    assert all(p["t_s"] == round(p["t_s"], 9) for p in s["phases"])  # nanoseconds, not 5.6016608770000005
    assert s["human_time_s"] == 1.8  # the decimals of the float32 paces, not 1.8000000715255737
    assert (tmp_path / "figs" / "run.png").stat().st_size > 10_000 and (tmp_path / "csv" / "spl.csv").exists()
    with open(tmp_path / "csv" / "label_accuracy.csv") as f:  # the labels' accuracy as the run went
        last = list(csv.DictReader(f))[-1]
    assert int(last["labels"]) == 6 and float(last["accuracy"]) == pytest.approx(s["label_accuracy"])
    assert (tmp_path / "view.png").stat().st_size > 10_000
    both = inspect("compare", run_dir, runs["fast"][0], "--json")
    assert set(json.loads(both.stdout)) == {"queries", "fast"}
    table = inspect("compare", run_dir, runs["actors4"][0]).stdout  # which run is which, before their figures
    assert "| task | reaching | reaching |\n| feedback | oracle, C = 0.7 | none (no HF phase) |\n" in table, table
    twice = inspect("compare", run_dir, run_dir / "run.mcap")  # a directory and its own log: one run
    assert twice.returncode == 2 and f"the same log given twice: {run_dir / 'run.mcap'}" in twice.stderr
    refused = {("compare", run_dir, runs["fast"][0], "--view", tmp_path / "v.png", "--csv", tmp_path / "c"):
               "--view, --csv: one run only, not with compare",  # each run's curves would overwrite the last's
               (run_dir, "--plot", tmp_path / "run.txt"):  # was matplotlib's traceback, after the table
               f"--plot {tmp_path / 'run.txt'}: the file's suffix names its format, one of .",
               (run_dir, "--view", tmp_path / "view"): "the file's suffix names its format, one of ",
               (run_dir, "--csv", run_dir / "summary.json"): "a file; give the folder the CSV files go in",
               (runs["actors4"][0], "--view", tmp_path / "v.png"): "ran none (--no-hf); its pi_RL acts in"}
    for args, why in refused.items():
        p = inspect(*args)
        assert p.returncode == 2 and why in p.stderr and not p.stdout, (args, p.stderr)
    assert not (tmp_path / "c").exists()
    rl_dir, _ = runs["rl"]  # the table puts the actors' episodes under the RL phase, not the HF phase's
    rl_topics = read_topics(rl_dir)
    table = inspect(rl_dir).stdout
    rl_part = table[table.index("\nRL phase:\n"):table.index("\nphases:\n")]
    actor_episodes = sum(len(rl_topics[t]) for t in rl_topics if t.endswith("/episode") and t != "episode")
    assert actor_episodes > 0 and f"  rl_episodes        {actor_episodes}\n" in rl_part, table
    assert f"  episodes           {len(rl_topics.get('episode', []))}\n" in table[:table.index("\nRL phase:\n")]


def test_inspector_started_by_another_python_runs_itself_with_the_venvs(runs):
    p = inspect(runs["queries"][0], "--json", python=BASE_PYTHON)  # a Python without the mcap libraries
    assert p.returncode == 0, p.stderr
    assert strict_json(p.stdout)["labels"] == 6


def test_inspector_reads_a_truncated_log_and_refuses_other_files(runs, tmp_path):
    run_dir, _ = runs["queries"]
    data = (run_dir / "run.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:len(data) // 2])
    p = inspect(tmp_path / "cut.mcap")
    assert p.returncode == 0 and "TRUNCATED" in p.stdout, p.stderr
    (tmp_path / "notes.mcap").write_text("not a log")
    p = inspect(tmp_path / "notes.mcap")
    assert p.returncode == 2 and "not an MCAP file" in p.stderr
    p = inspect(run_dir.parent)  # the folder of the runs, not one of them
    assert p.returncode == 2 and f"{run_dir.parent} is not a run directory (no run.mcap); the runs in it: " \
        "actors4, fast, queries, rl" in p.stderr, p.stderr


def test_a_config_yaml_edited_or_cut_short_is_refused_by_each_tool_in_a_line(runs, tmp_path):
    run_dir, _ = runs["queries"]
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    config = broken / "config.yaml"
    text = config.read_text()
    config.write_text(text + "  oops: [\n")
    unreadable = f"{config} is not readable YAML (while parsing a flow node"
    for p in (inspect(broken, "--view", tmp_path / "view.png"),  # the log itself holds its config: only --view reads it
              evaluate(broken, "--policy", "hf"),
              subprocess.run([*LAUNCH, "--resume", str(broken)], capture_output=True, text=True, timeout=60)):
        assert p.returncode == 2 and unreadable in p.stderr and "Traceback" not in p.stderr, p.stderr
    config.write_text(text[:text.index("\nrecorder:")])
    p = subprocess.run([*LAUNCH, "--resume", str(broken)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "its config.yaml lacks recorder (edited, or cut short)" in p.stderr, p.stderr
    config.write_text("- a list\n")
    p = evaluate(broken)
    assert p.returncode == 2 and "is not a run's configuration (a YAML mapping), but a list" in p.stderr, p.stderr
    moved = tmp_path / "moved"  # a run that can go on (its t_RL raised), from a machine whose robot is elsewhere
    shutil.copytree(runs["actors4"][0], moved)
    config = moved / "config.yaml"
    config.write_text(config.read_text().replace("rl_steps: 6000", "rl_steps: 60000").replace(
        "urdf: xarm/xarm6_robot.urdf", "urdf: /gone/xarm6_robot.urdf"))
    p = subprocess.run([*LAUNCH, "--resume", str(moved)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and f"--resume {moved}: its --urdf /gone/xarm6_robot.urdf: the reaching task cannot be " \
        "built with it: [Errno 2]" in p.stderr, p.stderr
    assert not (tmp_path / "view.png").exists() and sorted(tmp_path.iterdir()) == [broken, moved]


def free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_foxglove_live_view_serves_the_running_graph(tmp_path):
    import asyncio

    import websockets
    port = free_port()
    proc = launch(tmp_path, "live", "--rl-steps", "0", "--labels", "0", "--steps", "1000", "--eps-aq", "0", "--foxglove", str(port))

    async def watch():
        for _ in range(200):  # the recorder starts the server once the graph is up
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"])
                break
            except OSError:
                await asyncio.sleep(0.1)
        async with ws:
            channels, binary = {}, 0
            while binary < 5 or "/bci/state" not in channels.values():
                frame = await asyncio.wait_for(ws.recv(), 20)
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        channels.update({c["id"]: c["topic"] for c in msg["channels"]})
                        if "/bci/state" in channels.values():
                            sid = next(i for i, t in channels.items() if t == "/bci/state")
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": sid}]}))
                else:
                    binary += frame[0] == 1  # opcode 1: a message on a subscribed channel
            return channels, [await fetch_asset(ws, i, uri) for i, uri in enumerate(assets)]

    async def fetch_asset(ws, request_id, uri):
        await ws.send(json.dumps({"op": "fetchAsset", "uri": uri, "requestId": request_id}))
        while True:
            frame = await asyncio.wait_for(ws.recv(), 20)
            if isinstance(frame, bytes) and frame[0] == 4:  # opcode 4: fetch asset response
                rid, status, err_len = struct.unpack_from("<IBI", frame, 1)
                assert rid == request_id
                return status, frame[10 + err_len:]

    mesh = "package://xarm_description/meshes/xarm6/visual/link1.stl"
    assets = [mesh, "package://xarm_description/../../__init__.py"]
    channels, fetched = asyncio.run(watch())
    proc.communicate(timeout=120)
    assert proc.returncode == 0
    assert {"/bci/state", "/bci/action", "/bci/proposal", "/bci/robot_description"} <= set(channels.values())
    assert fetched[0] == (0, package_asset(mesh, "xarm/xarm6_robot.urdf")) and len(fetched[0][1]) > 1000
    assert fetched[1][0] == 1  # a path out of the URDF's folder is refused


def test_foxglove_layout_reads_what_a_run_logs(runs):
    """Every message path of docs/foxglove/bci_run.json resolves in a real run's MCAP, and the
    log holds what its 3D panel draws: the URDF, joint states of its joints and the scene."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import foxglove_layout
    assert subprocess.run([sys.executable, str(ROOT / "scripts" / "foxglove_layout.py"), "--check"]).returncode == 0
    topics = read_topics(runs["rl"][0])
    for path in foxglove_layout.TOPIC_PATHS:
        m = re.fullmatch(r"/bci/([\w/]+?)(?:\{(\w+)==\"(\w+)\"\})?\.(\w+)", path)
        assert m, path
        name, key, value, field = m.groups()
        messages = [msg for _, msg in topics[name] if key is None or getattr(msg, key) == value]
        assert messages and all(hasattr(msg, field) for msg in messages), path
    description, joints, scene = (topics[t.removeprefix("/bci/")] for t in foxglove_layout.SCENE_TOPICS)
    urdf = description[-1][1].data
    assert urdf.startswith("<?xml") and "<robot" in urdf
    assert all(f'<joint name="{name}"' in urdf for name in joints[-1][1].name)
    assert [m.ns for m in scene[-1][1].markers] == ["obstacle", "self_collision", "goal"]
    assert all(m.header.frame_id == "world" and m.scale.x > 0 for m in scene[-1][1].markers)
    assert topics[foxglove_layout.CAMERA_TOPIC.removeprefix("/bci/")]


def test_the_camera_topic_shows_the_moving_arm_without_a_display(runs):
    topics = read_topics(runs["rl"][0])
    frames = [np.asarray(Image.open(io.BytesIO(bytes(m.data)))) for _, m in topics["camera/image/compressed"]]
    times = [t * 1e-9 for t, _ in topics["camera/image/compressed"]]
    assert len(frames) >= 5 and all(f.shape == (240, 320, 3) and f.std() > 20 for f in frames)
    # --camera-rate 5 is a ceiling: a loaded CPU renders fewer frames (CI saw 2.3 Hz beside two other runs)
    assert (len(times) - 1) / (times[-1] - times[0]) < 7
    assert any(np.abs(a.astype(int) - b).mean() > 0.5 for a, b in zip(frames, frames[1:]))  # the arm moved
    assert {q.onset_source for _, q in topics["query"]} == {"joint_states"}  # no window: the first moved pose


def test_rl_phase_follows_the_label_budget_with_two_actors(runs):
    run_dir, log = runs["rl"]
    assert "phase RL started (label budget of 6 reached)" in log
    topics = read_topics(run_dir)
    assert [m.phase for _, m in topics["phase"]][-2:] == [Phase.PHASE_RL, Phase.PHASE_DONE]
    rollouts = [m for _, m in topics["rollout"]]
    assert {m.actor_id for m in rollouts} == {"0", "1"}
    for actor in ("0", "1"):  # pi_HF acts for each actor's share of 20% of t_RL, then pi_RL
        behaviour = [b for m in rollouts if m.actor_id == actor for b in m.behaviour]
        assert behaviour[:200] == ["hf"] * 200 and set(behaviour[200:]) == {"rl"}
        sequence = [m.sequence for m in rollouts if m.actor_id == actor]
        assert sequence == list(range(len(sequence)))  # every segment the actor cut reached the log
    stats = [m for _, m in topics["rl/stats"]]
    assert stats[-1].steps >= 2000 and stats[-1].done
    assert stats[-1].values[stats[-1].names.index("rollouts_lost")] == 0
    versions = [m.version for _, m in topics["rl/weights"]]
    assert versions == sorted(versions) and versions[-1] == stats[-1].version
    rl_evals = [m for _, m in topics["eval"] if m.policy_id == "rl"]
    assert rl_evals and rl_evals[-1].steps == stats[-1].steps
    # each actor's sim only moved in the RL phase, on its own topics
    assert topics["actor_0/state"] and topics["actor_1/state"]
    # (by the stamps the publishers set: the recorder may receive a sim's first state before the phase itself)
    first_rl_state = min(stamp(m) for name in ("actor_0/state", "actor_1/state") for _, m in topics[name])
    rl_start = min(stamp(m) for _, m in topics["phase"] if m.phase == Phase.PHASE_RL)  # arbiter or hf_learner
    assert first_rl_state >= rl_start


def test_rl_actors_wait_for_the_learner_to_acknowledge_their_segments(runs):
    """Four actors beside three other runs outrun the learner on two cores (a soak of four had
    1,237 of 3,129 rollouts stale, docs/BENCHMARKS.md at 2df651b): no actor may send segment n
    before the learner has acknowledged n - rollout_window, and none arrives stale."""
    topics = read_topics(runs["actors4"][0])
    acks = {}  # actor -> [(stamp, last sequence received)], from the learner's stats
    for _, m in topics["rl/stats"]:
        for actor, received in zip(m.actor_ids, m.received):
            acks.setdefault(actor, []).append((stamp(m), received))
    rollouts = [m for _, m in topics["rollout"]]
    assert {m.actor_id for m in rollouts} == {"0", "1", "2", "3"}
    window = FlowControl.window
    for m in rollouts:
        if m.sequence >= window:
            acked_at = min((t for t, n in acks[m.actor_id] if n >= m.sequence - window), default=float("inf"))
            assert acked_at < stamp(m), f"actor {m.actor_id} sent {m.sequence} before {m.sequence - window} was acknowledged"
    stats = topics["rl/stats"][-1][1]
    assert stats.done and stats.values[stats.names.index("rollouts_stale")] == 0
    assert stats.values[stats.names.index("rollouts_lost")] == 0
    assert all(last_counters(topics, "actor", f"actor_{k}/diagnostics")["presumed_lost"] == 0 for k in range(4))
