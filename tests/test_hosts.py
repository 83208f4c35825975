"""One run over two machines: the learner side and the RL actors on test hosts of their own
(network namespaces on a bridge, scripts/netns_hosts.py), talking Fast DDS over UDP only."""
import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from bci_learning.nets import load_checkpoint
from bci_learning.run_summary import read_topics
from graph_run import LAUNCH, ROOT, last_counters, read_until

sys.path.insert(0, str(ROOT / "scripts"))
from netns_hosts import network_hosts  # noqa: E402

DOMAIN = 42


@pytest.fixture
def hosts():
    with network_hosts(2) as h:
        yield h


def start(hosts, k, out, run_id, *args, quiet=True, hf=False):
    argv = [*LAUNCH, "--out", str(out), "--run-id", run_id, *(["--quiet"] if quiet else []), *([] if hf else ["--no-hf"]),
            "--actors", "2", "--domain-id", str(DOMAIN), "--network", *args]
    return subprocess.Popen(hosts.command(k, argv), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def sequences(topics) -> dict:
    by_actor = {}
    for _, m in topics["rollout"]:
        by_actor.setdefault(m.actor_id, []).append(m.sequence)
    return by_actor


def test_remote_actors_feed_the_learner_and_follow_its_weights(hosts, tmp_path):
    learners = start(hosts, 0, tmp_path, "learners", "--rl-steps", "8000", "--only", "learners")
    actors = start(hosts, 1, tmp_path, "actors", "--rl-steps", "8000", "--only", "actors")
    out_learners = learners.communicate(timeout=240)[0]
    out_actors = actors.communicate(timeout=60)[0]
    assert learners.returncode == 0, out_learners
    assert actors.returncode == 0 and "stopped: t_RL of 8000 steps reached" in out_actors, out_actors
    assert "started actor_" not in out_learners and "started ppo_learner" not in out_actors
    assert "nothing heard" not in out_learners + out_actors  # each heard the other in time

    topics = read_topics(tmp_path / "learners")  # the recorder runs on the learner host
    stats = topics["rl/stats"][-1][1]
    assert stats.steps >= 8000 and stats.done
    for actor, seq in sequences(topics).items():  # every rollout of both remote actors arrived
        versions = [m.policy_version for _, m in topics["rollout"] if m.actor_id == actor]
        assert seq == list(range(len(seq))) and versions == sorted(versions) and versions[-1] >= 2, actor
    assert set(sequences(topics)) == {"0", "1"}
    assert topics["actor_0/state"] and topics["actor_1/episode"]  # the remote sims' topics are in the log
    assert hosts.received_bytes(0) > sum(len(m.observations) * 4 for _, m in topics["rollout"])  # over the wire
    inspect = subprocess.run([sys.executable, str(ROOT / "scripts" / "inspect_log.py"), str(tmp_path / "actors")],
                             capture_output=True, text=True, timeout=60)  # where the actor host keeps its part
    assert inspect.returncode == 2 and "it holds the part of a run started with --only actors: the run's log is on " \
        "the machine that ran its recorder" in inspect.stderr, inspect.stderr


def test_a_cut_link_stalls_the_run_and_it_carries_on_counting_what_was_lost(hosts, tmp_path):
    learners = start(hosts, 0, tmp_path, "learners", "--rl-steps", "10000", "--only", "learners", quiet=False)
    actors = start(hosts, 1, tmp_path, "actors", "--rl-steps", "10000", "--only", "actors")
    read_until(learners, "RL steps ")  # the learner's progress line: the remote actors' rollouts are arriving
    time.sleep(2.0)
    hosts.link(1, up=False)
    cut = time.time_ns()
    time.sleep(4.0)
    hosts.link(1, up=True)
    out_learners = learners.communicate(timeout=300)[0]
    out_actors = actors.communicate(timeout=60)[0]
    assert learners.returncode == 0, out_learners
    assert actors.returncode == 0, out_actors

    topics = read_topics(tmp_path / "learners")
    times = np.array([t for t, _ in topics["rollout"]])
    assert times[0] < cut < times[-1] and np.diff(times).max() > 3e9  # the cut stalled the rollouts
    stats = topics["rl/stats"][-1][1]
    assert stats.steps >= 10000 and stats.done
    gaps = 0
    for actor, seq in sequences(topics).items():
        assert len(seq) == len(set(seq)) and seq == sorted(seq), actor  # none duplicated, in order
        gaps += seq[-1] + 1 - len(seq)
    assert stats.values[stats.names.index("rollouts_lost")] == gaps  # what the learner counts lost, the log misses


def test_each_side_of_a_link_that_stays_cut_stops_by_itself_naming_what_it_lost(hosts, tmp_path):
    """The actor host's cable pulled for good, as when its machine dies: before, neither side ever
    stopped (no DONE phase reaches the actors, no rollout reaches the learner). Now each stops
    after --hung-after seconds without the other's statuses, and the learner side ends as any
    failed run does: a finished bag and the checkpoints that --resume goes on from."""
    args = ["--rl-steps", "1000000", "--hung-after", "5", "--timeout", "60"]  # before: --timeout stopped both
    learners = start(hosts, 0, tmp_path, "learners", *args, "--only", "learners", quiet=False)
    actors = start(hosts, 1, tmp_path, "actors", *args, "--only", "actors")
    read_until(learners, "RL steps ")  # the remote actors' rollouts are arriving
    hosts.link(1, up=False)
    cut = time.time()
    outs = {}

    def notice(side, proc):  # both sides at once: when each says it stops
        line = read_until(proc, "stopping:")[-1]
        outs[side] = (line, time.time() - cut)

    readers = [threading.Thread(target=notice, args=item) for item in (("learners", learners), ("actors", actors))]
    for r in readers:
        r.start()
    for r in readers:
        r.join(timeout=90)
    for proc in (learners, actors):
        rest = proc.communicate(timeout=60)[0]
        assert proc.returncode == 1, (outs, rest)
    notice, noticed_in = outs["learners"]
    assert ("stopping: the run's actor_0.sim, actor_0.actor, actor_1.sim, actor_1.actor sent no status for 5 s: "
            "the machines of its RL actors are gone or cut off") in notice and 4.0 < noticed_in < 10.0, outs
    notice, noticed_in = outs["actors"]
    assert ("stopping: the run's recorder, evaluator, ppo_learner sent no status for 5 s: the machine that records "
            "the run is gone or cut off") in notice and 4.0 < noticed_in < 10.0, outs
    summary = json.loads((tmp_path / "learners" / "summary.json").read_text())
    assert summary["stop_reason"].endswith("the machines of its RL actors are gone or cut off")
    assert not summary["recovered"] and (tmp_path / "learners" / "rl_checkpoint.pt").is_file()
    assert read_topics(tmp_path / "learners")["rollout"]  # the log holds what came before the cut


def test_an_actor_host_that_loses_power_and_starts_again_goes_on_with_the_run(hosts, tmp_path):
    """The actors' machine dies and the same command is run on it again. Before sessions
    (rollouts.py) the learner refused the restarted actors' rollouts as repeats, numbered from 0
    again, until their count passed the old one's: the run stalled where it was."""
    args = ["--rl-steps", "16000", "--only"]
    learners = start(hosts, 0, tmp_path, "learners", *args, "learners", quiet=False)
    actors = start(hosts, 1, tmp_path, "actors", *args, "actors")
    read_until(learners, "RL steps ")  # the remote actors' rollouts are arriving
    hosts.power_off(1)
    actors.communicate(timeout=30)
    again = start(hosts, 1, tmp_path, "actors-again", *args, "actors")
    out_learners = learners.communicate(timeout=300)[0]
    out_again = again.communicate(timeout=60)[0]
    assert learners.returncode == 0, out_learners
    assert again.returncode == 0 and "stopped: t_RL of 16000 steps reached" in out_again, out_again

    topics = read_topics(tmp_path / "learners")
    stats = topics["rl/stats"][-1][1]
    assert stats.steps >= 16000 and stats.values[stats.names.index("actor_restarts")] == 2
    assert last_counters(topics, "ppo_learner").get("repeated_rollout", 0) == 0
    for actor in ("0", "1"):
        sessions = {}
        for _, m in topics["rollout"]:
            if m.actor_id == actor:
                sessions.setdefault(m.session, []).append(m.sequence)
        assert len(sessions) == 2, (actor, sessions.keys())
        for seq in sessions.values():  # each numbered from 0, in order
            assert seq[0] == 0 and seq == sorted(set(seq)), actor
    k = list(stats.actor_ids).index("0")
    assert stats.sessions[k] == max(m.session for _, m in topics["rollout"] if m.actor_id == "0")
    assert stats.actor_steps[k] + stats.actor_steps[1 - k] == stats.steps  # each actor's steps, both sessions
    for actor in ("0", "1"):  # the restarted sim numbers its episodes on from the learner's count of its actor's
        episodes = [m.episode for _, m in topics[f"actor_{actor}/state"] if m.step == 0]
        drops = [i for i in range(1, len(episodes)) if episodes[i] <= episodes[i - 1]]
        assert len(drops) <= 1, (actor, episodes)  # where the new session began behind the last episode logged
        again = episodes[drops[0]:drops[0] + 2] if drops else [episodes[-1]]
        assert max(again) > 1, (actor, episodes)  # before: 0, 1, ..., the first session's start cells again
    summary = json.loads((tmp_path / "learners" / "summary.json").read_text())
    assert summary["rl_rollouts"]["actor_restarts"] == 2 and summary["rl_steps"] == stats.steps


def test_each_part_says_so_when_it_hears_nothing_from_the_other_in_10_s(hosts, tmp_path):
    """The actors started with another --domain-id, the commonest slip: before, each side only
    printed 'waiting' (or nothing with --quiet) until --timeout."""
    args = ["--rl-steps", "8000", "--timeout", "16", "--only"]
    learners = start(hosts, 0, tmp_path, "learners", *args, "learners")
    actors = start(hosts, 1, tmp_path, "actors", *args, "actors", "--domain-id", str(DOMAIN + 1))
    out_learners = learners.communicate(timeout=90)[0]
    out_actors = actors.communicate(timeout=30)[0]
    assert ("nothing heard in 10 s from the machines of its RL actors (the run's actor_0.sim, actor_0.actor, "
            "actor_1.sim, actor_1.actor): start them with the same run options and --domain-id 42") in out_learners
    assert ("nothing heard in 10 s from the machine that records the run (the run's recorder, evaluator, "
            "ppo_learner): start them with the same run options and --domain-id 43") in out_actors
    assert "--timeout 16 s reached" in out_actors and "--timeout 16 s reached" in out_learners


def test_actors_that_join_after_the_hf_phase_take_the_rl_phase_and_pi_hf_guides_them(hosts, tmp_path):
    """Started once the HF phase is over, the actors' nodes get two latched phases from two
    publishers, the launcher's HF and the hf_learner's RL, in no set order. Before, a node took
    an HF after the RL as a step back and stopped: the run stalled (found restarting actors)."""
    args = ["--labels", "10", "--accuracy", "1.0", "--human-pace", "0.02", "--rl-steps", "6000", "--only"]
    learners = start(hosts, 0, tmp_path, "learners", *args, "learners", quiet=False, hf=True)
    read_until(learners, "phase RL started")
    actors = start(hosts, 1, tmp_path, "actors", *args, "actors", hf=True)
    out_learners = learners.communicate(timeout=240)[0]
    out_actors = actors.communicate(timeout=60)[0]
    assert learners.returncode == 0, out_learners
    assert actors.returncode == 0 and "stopped: t_RL of 6000 steps reached" in out_actors, out_actors
    topics = read_topics(tmp_path / "learners")
    guided = sum(b == "hf" for _, m in topics["rollout"] for b in m.behaviour)
    assert guided == 2 * (int(0.2 * 6000) // 2)  # each actor's share of pi_HF's steps, no more, no less


def test_a_learner_resumed_beside_actors_that_outlived_it_learns_each_rollout_once(hosts, tmp_path):
    """The learner's machine dies and the run is resumed there while the actors run on. Their
    publishers keep a history of rollouts for late joiners, and before, the resumed learner
    learned from all of it again (in a scratch run its step count jumped from the checkpoint's
    30,720 to 66,048 in its first 5 s). Now it refuses what its checkpoint has, and the actors
    take its weights although their version is older than those they had."""
    args = ["--rl-steps", "30000", "--rl-checkpoint-every", "5", "--only"]
    learners = start(hosts, 0, tmp_path, "learners", *args, "learners", quiet=False)
    actors = start(hosts, 1, tmp_path, "actors", *args, "actors")
    read_until(learners, "RL steps ")
    time.sleep(4.0)
    hosts.power_off(0)
    learners.communicate(timeout=30)
    resumed = subprocess.Popen(hosts.command(0, [*LAUNCH, "--resume", str(tmp_path / "learners"), "--only", "learners",
                                                 "--run-id", "resumed", "--out", str(tmp_path), "--quiet",
                                                 "--domain-id", str(DOMAIN), "--network"]),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out_resumed = resumed.communicate(timeout=300)[0]
    out_actors = actors.communicate(timeout=60)[0]
    assert resumed.returncode == 0, out_resumed
    assert actors.returncode == 0 and "stopped: t_RL of 30000 steps reached" in out_actors, out_actors

    topics = read_topics(tmp_path / "resumed")
    cut = {(m.actor_id, m.session, m.sequence): len(m.actions) for _, m in topics["rollout"]}  # history and new
    stats = topics["rl/stats"][-1][1]
    assert 30000 <= stats.steps <= sum(cut.values())  # no step counted twice
    # the history the checkpoint already had is refused; a checkpoint older than all of it has none
    had = load_checkpoint(tmp_path / "learners" / "rl_checkpoint.pt", "actors")["actors"]
    history = sum(actor in had and (session, sequence) <= tuple(had[actor]) for actor, session, sequence in cut)
    repeated = last_counters(topics, "ppo_learner").get("repeated_rollout", 0)
    assert (repeated > 0) == (history > 0) and repeated <= history, (repeated, history)
