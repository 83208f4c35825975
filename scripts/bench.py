#!/usr/bin/env python3
"""Benchmarks: env core, HF and PPO learners (beside Stable-Baselines3), the graph's steps in
both phases, and the EEG path (training, decode latency, a long stream through DDS).

    python scripts/bench.py            # writes docs/BENCHMARKS.md
    python scripts/bench.py --json     # prints the same figures as JSON

Targets (2-core machine): env core >= 50,000 steps/s; graph >= 300 non-query steps/s;
p50 non-query step latency <= 3 ms; PPO update >= SB3's; EEGNet training on ~600 epochs
<= 60 s; EEG decode p99 <= 50 ms; no chunk lost in 10 minutes of 64 x 2048 Hz; a 10-minute
soak of 4 actors + learner grows its resident memory <= 5% after warm-up and loses no rollout.
"""
import argparse
import functools
import shutil
import os
import pathlib
import platform
import re
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
from workspace import HelpFormatter, finite_float, reenter  # noqa: E402

if __name__ == "__main__":  # imported (by its tests), it is in the workspace already
    reenter(__file__)

import numpy as np  # noqa: E402
from bci_learning.run_summary import to_json  # noqa: E402
from bci_sim.node_utils import seconds  # noqa: E402

TARGETS = {"env_table_steps_per_s": 50_000, "graph_steps_per_s": 300, "graph_step_latency_p50_ms": 3.0,
           "ppo_vs_sb3": 1.0, "eeg_decode_latency_p99_ms": 50.0, "eegnet_train_s": 60.0}


def env_steps_per_s(task: str, backend: str, n: int, seed: int = 0) -> float:
    from bci_sim.tasks import make_env
    env = make_env(task, seed=seed, backend=backend)
    actions = np.random.default_rng(seed).integers(0, env.action_space.n, n)
    env.reset()
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    rate = n / (time.perf_counter() - t0)
    env.close()
    return rate


def table_build_s(task: str) -> float:
    """Seconds for pybullet to decide every cell of the task's grid (what the disk cache saves)."""
    from bci_sim import navigation, reaching
    from bci_sim.tasks import task_config
    build = {"reaching": reaching.build_table, "navigation": navigation.build_table}[task]
    config = task_config(task)()
    t0 = time.perf_counter()
    build(config)
    return time.perf_counter() - t0


def one_torch_thread(measure):
    """Runs `measure` with torch on one thread, as the nodes run it, then gives torch its
    thread count back (the EEGNet figure after it trains as train_eeg.py does)."""
    @functools.wraps(measure)
    def on_one_thread(*args, **kwargs):
        from bci_learning.nets import one_thread  # torch is imported by the figures that need it
        with one_thread():
            return measure(*args, **kwargs)
    return on_one_thread


@one_torch_thread
def hf_timings(labels: int = 300, steps: int = 2000) -> dict:
    """F-hat update time per label (Algorithm 1's inner loop) and pi_HF inference per step."""
    from bci_learning.hf_learning import HFConfig, HFLearner
    from bci_learning.policies import HFPolicy
    from bci_learning.weights import message_fields
    from bci_sim.reaching import ReachingEnv
    env = ReachingEnv()
    low, high = env.observation_bounds()
    rng = np.random.default_rng(0)
    states = rng.choice(np.flatnonzero(env.table.reachable), labels)
    learner = HFLearner(HFConfig(), low, high, 6, seed=0, truth=env.table.optimal)
    t0 = time.perf_counter()
    for s in states:
        learner.add_label(env.table.observation[s], int(rng.integers(6)), int(rng.integers(2)), int(s))
    update_ms = (time.perf_counter() - t0) / labels * 1e3
    policy = HFPolicy(len(low), 6)
    policy.load(learner.version, *message_fields(learner.weights()))
    observations = env.table.observation[rng.choice(np.flatnonzero(env.table.reachable), steps)]
    t0 = time.perf_counter()
    for i, obs in enumerate(observations):
        policy.act(obs, 0, 0, i)
    return {"hf_update_ms_per_label": update_ms,
            "hf_inference_ms_per_step": (time.perf_counter() - t0) / steps * 1e3}


@one_torch_thread
def ppo_throughput(rollout: int = 2048, repeats: int = 5) -> dict:
    """Learner update throughput (rollout samples per second of update), ours beside
    Stable-Baselines3 PPO on the same env core, network (32 tanh units, separate pi / V),
    rollout length, epochs and minibatch size; one thread each, measured in turn."""
    import torch
    from bci_learning.ppo import PPOConfig, PPOLearner
    from bci_learning.rollouts import Segment
    from bci_sim.reaching import ReachingEnv
    from stable_baselines3 import PPO
    cfg = PPOConfig(rollout_steps=rollout, sil_updates=0)
    env = ReachingEnv(seed=0)
    low, high = env.observation_bounds()
    rng = np.random.default_rng(0)
    obs, actions, rewards, dones, timeouts, ends = [], [], [], [], [], []
    o, _ = env.reset()
    for _ in range(rollout):
        a = int(rng.integers(6))
        obs.append(o)
        o, r, term, trunc, _ = env.step(a)
        actions.append(a), rewards.append(r), dones.append(term or trunc), timeouts.append(trunc)
        if trunc:
            ends.append(o)
        if term or trunc:
            o, _ = env.reset()
    seg = Segment("0", 0, np.asarray(obs, np.float32), np.asarray(actions), np.asarray(rewards, np.float32),
                  np.asarray(dones), np.asarray(timeouts), np.asarray(ends, np.float32).reshape(-1, len(low)),
                  np.full(rollout, np.log(1 / 6), np.float32), np.ones(rollout, bool),
                  np.asarray(o, np.float32))

    def ours(sil_updates):
        learner = PPOLearner(PPOConfig(rollout_steps=rollout, sil_updates=sil_updates), low, high, 6, seed=0)
        times = []
        for _ in range(repeats):
            seg.policy_version = learner.version
            t0 = time.perf_counter()
            learner.add(seg)
            times.append(time.perf_counter() - t0)
        return rollout / float(np.median(times))

    import gymnasium

    class NoInfo(gymnasium.Wrapper):  # SB3 reads info["episode"] as its own episode record
        def reset(self, **kw):
            return self.env.reset(**kw)[0], {}

        def step(self, a):
            return *self.env.step(a)[:4], {}

    model = PPO("MlpPolicy", NoInfo(env), n_steps=rollout, batch_size=rollout // cfg.minibatches, n_epochs=cfg.update_epochs,
                learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_coef,
                ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm, device="cpu", seed=0,
                policy_kwargs=dict(net_arch=dict(pi=[cfg.hidden], vf=[cfg.hidden]), activation_fn=torch.nn.Tanh))
    model.learn(rollout)  # fills the rollout buffer once
    sb3 = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.train()
        sb3.append(time.perf_counter() - t0)
    figures = {"ppo_update_samples_per_s": ours(0), "sb3_update_samples_per_s": rollout / float(np.median(sb3)),
               "ppo_sil_update_samples_per_s": ours(PPOConfig().sil_updates), "ppo_rollout": rollout,
               "ppo_sil_updates": PPOConfig().sil_updates}
    figures["ppo_vs_sb3"] = figures["ppo_update_samples_per_s"] / figures["sb3_update_samples_per_s"]
    return figures


def stamp(msg) -> float:
    return seconds(msg.header.stamp)


def graph_figures(steps: int) -> dict:
    """Launch the real graph with no queries and read throughput and latency from its MCAP."""
    from bci_learning.run_summary import read_topics
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, str(ROOT / "scripts" / "launch.py"), "--out", out, "--run-id", "bench", "--quiet",
               "--eps-aq", "0", "--labels", "0", "--steps", str(steps), "--rl-steps", "0"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, timeout=600)
        topics = read_topics(pathlib.Path(out, "bench"))
    states = {(m.episode, m.step): stamp(m) for _, m in topics["state"]}
    actions = [m for _, m in topics["action"]]
    # latency of a step: sim publishes s_t -> actor -> arbiter -> sim publishes s_t+1
    latency = [states[(a.episode, a.step + 1)] - states[(a.episode, a.step)] for a in actions
               if (a.episode, a.step + 1) in states and (a.episode, a.step) in states]
    times = sorted(stamp(a) for a in actions)
    return {"graph_steps": len(actions),
            "graph_steps_per_s": (len(times) - 1) / (times[-1] - times[0]),
            "graph_step_latency_p50_ms": float(np.percentile(latency, 50) * 1e3),
            "graph_step_latency_p99_ms": float(np.percentile(latency, 99) * 1e3)}


def launch(out: str, *args) -> dict:
    """Run scripts/launch.py to the end and read its MCAP back."""
    from bci_learning.run_summary import read_topics
    cmd = [sys.executable, str(ROOT / "scripts" / "launch.py"), "--out", out, "--run-id", "bench", "--quiet", *args]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, timeout=900)
    return read_topics(pathlib.Path(out, "bench"))


def rl_steps_per_s(topics) -> float:
    """t_RL's progress: the learner's step count from its first update to its last, per second."""
    stats = [(t, m.steps) for t, m in topics["rl/stats"] if m.steps]
    return (stats[-1][1] - stats[0][1]) / ((stats[-1][0] - stats[0][0]) * 1e-9)


def stale_share(topics) -> float:
    stats = topics["rl/stats"][-1][1]
    return stats.values[stats.names.index("rollouts_stale")] / len(topics["rollout"])


def graph_rl_figures(steps: int, actors: int, *args: str, name: str = "graph") -> dict:
    """RL steps per second through the graph: K actor+sim pairs sending rollouts to the PPO learner."""
    with tempfile.TemporaryDirectory() as out:
        topics = launch(out, "--no-hf", "--rl-steps", str(steps), "--actors", str(actors), "--eval-every-rl", "1000",
                        *args)
    return {f"{name}_rl_steps_per_s_{actors}_actors": rl_steps_per_s(topics),
            f"{name}_rl_stale_share_{actors}_actors": stale_share(topics)}


def flow_control_figures(steps: int, actors: int = 4) -> dict:
    """The same K-actor run without flow control (--rollout-window 0), beside the run with it."""
    return graph_rl_figures(steps, actors, "--rollout-window", "0", name="unbounded")


def split_hosts_figures(steps: int, actors: int) -> dict:
    """The same RL run with its learner side and its actors on two test hosts (network
    namespaces on a bridge, Fast DDS over UDP) beside all of it on one host."""
    from bci_learning.run_summary import read_topics
    from netns_hosts import network_hosts
    figures = graph_rl_figures(steps, actors)
    common = ["--quiet", "--no-hf", "--rl-steps", str(steps), "--actors", str(actors), "--eval-every-rl", "1000",
              "--domain-id", "42", "--network"]
    with tempfile.TemporaryDirectory() as out, network_hosts(2) as hosts:
        procs = [subprocess.Popen(hosts.command(k, [sys.executable, str(ROOT / "scripts" / "launch.py"), "--out", out,
                                                    "--run-id", only, "--only", only, *common]),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for k, only in enumerate(("learners", "actors"))]
        for proc in procs:
            proc.wait(timeout=900)
        figures[f"split_rl_steps_per_s_{actors}_actors"] = rl_steps_per_s(read_topics(pathlib.Path(out, "learners")))
    figures[f"split_ratio_{actors}_actors"] = (figures[f"split_rl_steps_per_s_{actors}_actors"]
                                               / figures[f"graph_rl_steps_per_s_{actors}_actors"])
    return figures


def eeg_figures(stream_s: float, labels: int) -> dict:
    """EEGNet training time on a full calibration set (torch's default threads, as
    train_eeg.py trains); decode latency in the graph; a long 64 x 2048 Hz stream through
    DDS, chunk by chunk."""
    import torch
    from bci_eeg.decoder import calibrate
    from bci_eeg.recordings import simulate_session
    from bci_eeg.subjects import SUBJECTS
    figures = {}
    raws = [simulate_session(SUBJECTS["S2"], s) for s in range(20)]
    decoder = calibrate(raws, "eegnet", folds=0)
    figures["eegnet_train_epochs"] = decoder.metrics["epochs"]
    figures["eegnet_train_s"] = decoder.metrics["train_s"]
    figures["eegnet_train_threads"] = torch.get_num_threads()
    with tempfile.TemporaryDirectory() as out:
        model = decoder.save(pathlib.Path(out, "S2.pt"))
        topics = launch(out, "--feedback", "eeg", "--subject", "S2", "--eeg-model", str(model), "--labels", str(labels),
                        "--no-aq", "--rl-steps", "0")
        latency = decode_latency_ms(topics, decoder.pre.epoch_s)
        figures.update(eeg_decode_latency_p50_ms=latency[0], eeg_decode_latency_p99_ms=latency[1],
                       eeg_decoded=latency[2])
        figures.update(lsl_figures(out, model, decoder.pre.epoch_s, labels))
    figures.update(interpolation_figures(decoder))
    figures.update(eeg_stream(stream_s))
    return figures


def decode_latency_ms(topics, epoch_s: float) -> tuple:
    """(p50, p99, n): from the end of each query's epoch window to its feedback_raw (log time)."""
    onsets = {m.query_id: seconds(m.onset) for _, m in topics["query"]}
    latency = [t * 1e-9 - (onsets[m.query_id] + epoch_s) for t, m in topics["feedback_raw"]]
    return float(np.percentile(latency, 50) * 1e3), float(np.percentile(latency, 99) * 1e3), len(latency)


LSL_BACKLOG_S = 3.0  # what the amplifier pushed while the graph started arrives in its first seconds


def lsl_figures(out: str, model: pathlib.Path, epoch_s: float, labels: int) -> dict:
    """The same decoding with the amplifier on Lab Streaming Layer: scripts/lsl_stream.py plays
    a session, eeg_source reads it as --eeg-lsl; and each chunk's delay from the capture of its
    last sample (its LSL timestamp, on this clock) to eeg/raw's log time."""
    from bci_eeg.recordings import simulate_session, write_bdf
    from bci_eeg.subjects import SUBJECTS
    path = write_bdf(simulate_session(SUBJECTS["S2"], 99), pathlib.Path(out, "amp.bdf"))
    name = f"bench-{os.getpid()}"
    amp = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "lsl_stream.py"), str(path), "--name", name,
                            "--loop"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        amp.stdout.readline()
        topics = launch(str(pathlib.Path(out, "lsl")), "--feedback", "eeg", "--eeg-lsl", name, "--eeg-model",
                        str(model), "--labels", str(labels), "--no-aq", "--rl-steps", "0")
    finally:
        amp.terminate()
        amp.wait()
    p50, p99, n = decode_latency_ms(topics, epoch_s)
    logged = np.array([t * 1e-9 for t, _ in topics["eeg/raw"]])
    delay = logged - np.array([stamp(m) + (m.n_samples - 1) / m.sfreq for _, m in topics["eeg/raw"]])
    settled = delay[logged >= logged[0] + LSL_BACKLOG_S]
    return {"lsl_decode_latency_p50_ms": p50, "lsl_decode_latency_p99_ms": p99, "lsl_decoded": n,
            "lsl_chunk_delay_p50_ms": float(np.percentile(delay, 50) * 1e3),
            "lsl_chunk_delay_p99_ms": float(np.percentile(delay, 99) * 1e3),
            "lsl_settled_chunk_delay_p99_ms": float(np.percentile(settled, 99) * 1e3)}


@one_torch_thread
def interpolation_figures(decoder, session: int = 98) -> dict:
    """OnlineDecoder in this process, one thread as in eeg_decoder: the time of one query's
    decode (bad-channel check, epoch, model) over a session's clean stream and over the same
    stream with one electrode flat (interpolated), side by side; the first flat epoch also
    builds that set's interpolation matrix, which the others reuse."""
    import mne
    from bci_eeg.events import EVENT_ID
    from bci_eeg.online import Decoded, OnlineDecoder
    from bci_eeg.preprocessing import SETTLE_S
    from bci_eeg.recordings import simulate_session
    from bci_eeg.subjects import SUBJECTS
    raw = simulate_session(SUBJECTS["S2"], session)
    clean = raw.get_data(picks=decoder.ch_names).astype(np.float32)
    flat = clean.copy()
    flat[decoder.ch_names.index("Cz")] = 0.0
    events, _ = mne.events_from_annotations(raw, event_id=EVENT_ID, verbose=False)
    before, after = decoder.pre.samples_before(decoder.sfreq), decoder.pre.samples_after(decoder.sfreq)
    onsets = [int(s) for s in events[:, 0] if s - before >= SETTLE_S * decoder.sfreq and s + after < clean.shape[1]]

    def decode_ms(data):
        online = OnlineDecoder(decoder, buffer_s=data.shape[1] / decoder.sfreq + 1.0)
        online.on_chunk(0, data)  # the whole session in the buffer: each query decodes at once
        ms = []
        for k, onset in enumerate(onsets):
            t = time.perf_counter()
            result, = online.on_query(k, onset)
            ms.append((time.perf_counter() - t) * 1e3)
            assert isinstance(result, Decoded), result
        return np.array(ms), result.interpolated

    clean_ms, _ = decode_ms(clean)
    flat_ms, interpolated = decode_ms(flat)
    assert interpolated == ("Cz",), interpolated
    return {"decode_queries": len(onsets), "decode_clean_p50_ms": float(np.median(clean_ms)),
            "decode_interpolated_p50_ms": float(np.median(flat_ms[1:])), "decode_first_interpolated_ms": float(flat_ms[0])}


def eeg_stream(seconds: float) -> dict:
    """eeg_source alone streaming the simulated amplifier; a subscriber here counts every chunk."""
    import rclpy
    from ament_index_python.packages import get_package_prefix
    from bci_msgs.msg import EegChunk
    from bci_sim.node_utils import SENSOR_QOS
    env = {**os.environ, "ROS_DOMAIN_ID": str(200 + os.getpid() % 30), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update(env)
    exe = pathlib.Path(get_package_prefix("bci_eeg"), "lib", "bci_eeg", "eeg_source")
    rclpy.init()
    node = rclpy.create_node("bench_eeg", namespace="/bci")
    starts = []
    node.create_subscription(EegChunk, "eeg/raw", lambda m: starts.append(m.first_sample), SENSOR_QOS)
    source = subprocess.Popen([str(exe), "--ros-args", "-r", "__ns:=/bci"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < seconds + 5:
        rclpy.spin_once(node, timeout_sec=0.05)
    source.terminate()
    source.wait()
    node.destroy_node()
    rclpy.shutdown()
    expected = (starts[-1] - starts[0]) // 32 + 1 if starts else 0
    return {"eeg_stream_s": seconds, "eeg_stream_chunks": len(starts), "eeg_stream_lost": expected - len(set(starts)),
            "eeg_stream_out_of_order": int(np.sum(np.diff(starts) <= 0)) if starts else 0}


def subject_view_figures(labels: int, pace: float = 0.5) -> dict:
    """Queries shown to the subject: from the arbiter's decision to the motion's onset on screen
    (pybullet window on a virtual X screen, pixels read back) and to the first moved pose on
    joint_states (no window); frames of each animated query motion per second."""
    number = next(n for n in range(150, 250) if not os.path.exists(f"/tmp/.X11-unix/X{n}"))
    xvfb = subprocess.Popen(["Xvfb", f":{number}", "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while not os.path.exists(f"/tmp/.X11-unix/X{number}"):
            time.sleep(0.05)
        os.environ["DISPLAY"] = f":{number}"
        args = ("--labels", str(labels), "--no-aq", "--human-pace", str(pace), "--rl-steps", "0")
        with tempfile.TemporaryDirectory() as out:
            runs = {"screen": launch(out, "--gui", *args)}
        with tempfile.TemporaryDirectory() as out:
            runs["joint_states"] = launch(out, *args)
    finally:
        xvfb.terminate()
        os.environ.pop("DISPLAY")
    figures = {"onset_queries": labels}
    state = {(m.episode, m.step): m.state_id for _, m in runs["screen"]["state"]}
    figures["onset_still"] = sum(state.get((q.episode, q.step + 1)) == q.state_id  # a move the workspace blocked
                                 for _, q in runs["screen"]["query"])
    for source, topics in runs.items():
        queries = [q for _, q in topics["query"]]
        delays = [q.onset_delay_s * 1e3 for q in queries if q.onset_source == source]
        figures[f"onset_{source}_seen"] = len(delays)
        figures[f"onset_{source}_p50_ms"] = float(np.percentile(delays, 50))
        figures[f"onset_{source}_p99_ms"] = float(np.percentile(delays, 99))
    joints = np.array([t for t, _ in runs["screen"]["joint_states"]]) * 1e-9
    onsets = [seconds(q.onset) for _, q in runs["screen"]["query"]]
    figures["query_motion_fps"] = float(np.median([((joints >= t) & (joints < t + pace)).sum() / pace
                                                   for t in onsets]))
    return figures


def resident_kib(pid: int) -> int:
    """VmRSS of a process and all its descendants (a node may be a child of its console script)."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            total += int(re.search(r"VmRSS:\s+(\d+)", pathlib.Path(f"/proc/{p}/status").read_text())[1])
            for task in pathlib.Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError, TypeError):
            continue
    return total


def soak(seconds: float, actors: int = 4, warmup_s: float = 120.0, sample_s: float = 5.0) -> dict:
    """K actors + the PPO learner (and evaluator, recorder) for `seconds`: every node's resident
    memory sampled as it runs, and every rollout the actors cut checked against what arrived."""
    from bci_learning.run_summary import read_topics
    with tempfile.TemporaryDirectory() as out:
        proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "launch.py"), "--out", out, "--run-id", "soak",
                                 "--quiet", "--no-hf", "--rl-steps", "1000000000", "--actors", str(actors),
                                 "--eval-every-rl", "20", "--timeout", str(seconds)],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        pids, samples = {}, []
        for line in proc.stdout:
            if m := re.search(r"started ([\w.]+) \(pid (\d+)\)", line):
                pids[m[1]] = int(m[2])
            if "phase RL started" in line:
                break
        t0 = time.time()
        while proc.poll() is None and time.time() - t0 < seconds - sample_s:
            samples.append((time.time() - t0, {k: resident_kib(pid) for k, pid in pids.items()}))
            time.sleep(sample_s)
        proc.communicate(timeout=120)
        topics = read_topics(pathlib.Path(out, "soak"), topics=("rl/stats", "rollout"),
                             convert={"rollout": lambda m: (m.actor_id, m.sequence)})  # not the steps' floats
    warm = next(s for t, s in samples if t >= warmup_s)
    end = samples[-1][1]
    growth = {k: end[k] / warm[k] - 1 for k in warm if warm[k]}
    stats = topics["rl/stats"][-1][1]
    cut = {}
    for _, (actor, sequence) in topics["rollout"]:
        cut[actor] = max(cut.get(actor, -1), sequence)
    return {"soak_s": seconds, "soak_actors": actors, "soak_rl_steps": stats.steps,
            "soak_rss_warm_mib": sum(warm.values()) / 1024, "soak_rss_end_mib": sum(end.values()) / 1024,
            "soak_rss_growth": sum(end.values()) / sum(warm.values()) - 1,
            "soak_worst_node": max(growth, key=growth.get), "soak_worst_node_growth": max(growth.values()),
            "soak_rollouts_cut": sum(v + 1 for v in cut.values()),
            "soak_rollouts_logged": len(topics["rollout"]),
            "soak_rollouts_lost": int(stats.values[stats.names.index("rollouts_lost")]),
            "soak_rollouts_stale": int(stats.values[stats.names.index("rollouts_stale")])}


# VmHWM, not ru_maxrss: a child's ru_maxrss starts from its parent's high-water mark at the fork
READ_LOG = """
import os, pathlib, re, sys, time
from bci_learning.run_summary import load_run, summarize
how, path = sys.argv[1], pathlib.Path(sys.argv[2])
t0 = time.perf_counter()
if how == "summary":
    summarize(path)
elif how == "all":
    load_run(path)
else:
    os.environ["BCI_ENV"] = "1"  # the bench runs in the workspace: the script must not re-execute itself
    sys.path.insert(0, sys.argv[3])
    from export_calibration import export
    export(path, path.parent)  # the BDF beside the run folder, in the bench's temporary directory
print(time.perf_counter() - t0, re.search(r"VmHWM:\\s+(\\d+)", pathlib.Path("/proc/self/status").read_text())[1])
"""


def log_reading_figures(minutes: float, channels: int = 64, sfreq: int = 2048, chunk: int = 32) -> dict:
    """A lab session's log: `minutes` of EEG in the eeg_source's chunks beside a query and its
    label every 3 s. Read back in a fresh process each: the summary, finished and as a killed
    recorder leaves it, every message decoded (load_run without topics, as before), and its
    export to a BDF (export_calibration.py)."""
    import mne
    import yaml
    from bci_learning.mcap_log import RunLog
    from bci_msgs.msg import EegChunk, Feedback, Query
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header
    qos = [{"history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile"}]
    rng, names = np.random.default_rng(0), mne.channels.make_standard_montage("biosemi64").ch_names[:channels]
    figures = {"log_eeg_minutes": minutes}
    with tempfile.TemporaryDirectory() as out:
        log = RunLog(pathlib.Path(out, "finished"))
        log.add_metadata("bci_run", {"config_yaml": yaml.safe_dump({"sim": {"task": "reaching"}})})
        for topic, type_name in (("eeg/raw", "EegChunk"), ("query", "Query"), ("feedback", "Feedback")):
            log.add_topic(f"/bci/{topic}", f"bci_msgs/msg/{type_name}", qos)
        for i in range(int(minutes * 60 * sfreq / chunk)):
            t = i * chunk * 10 ** 9 // sfreq
            stamp = Time(sec=t // 10 ** 9, nanosec=t % 10 ** 9)
            data = rng.normal(0.0, 1e-5, channels * chunk).astype(np.float32)
            log.write("/bci/eeg/raw", serialize_message(EegChunk(
                header=Header(stamp=stamp), first_sample=i * chunk, sfreq=float(sfreq), ch_names=names,
                n_samples=chunk, data=data)), t)
            if i % (3 * sfreq // chunk) == 0:
                log.write("/bci/query", serialize_message(Query(query_id=i, onset=stamp, onset_source="screen")), t)
                log.write("/bci/feedback", serialize_message(Feedback(query_id=i, label=1)), t + 10 ** 9)
        log.flush()
        cut = pathlib.Path(out, "killed.mcap")
        shutil.copy(log.path, cut)
        log.close()
        figures["log_mib"] = log.path.stat().st_size / 2 ** 20
        for name, how, path in (("summary", "summary", log.path), ("summary_killed", "summary", cut),
                                ("every_message", "all", log.path), ("export", "export", log.path.parent)):
            done = subprocess.run([sys.executable, "-c", READ_LOG, how, str(path), str(ROOT / "scripts")],
                                  capture_output=True, text=True, check=True)
            seconds_taken, peak_kib = done.stdout.split()
            figures[f"log_{name}_s"], figures[f"log_{name}_peak_mib"] = float(seconds_taken), int(peak_kib) / 1024
    return figures


def machine() -> str:
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
               platform.processor())
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()} {platform.release()}"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--json", action="store_true", help="print the figures as JSON, write nothing")
    p.add_argument("--env-steps", type=int, default=200_000, help="env core steps timed from the cached table")
    p.add_argument("--pybullet-steps", type=int, default=2_000,
                   help="env core steps timed with pybullet asked at every step")
    p.add_argument("--graph-steps", type=int, default=3_000, help="non-query steps of the graph run timed")
    p.add_argument("--rl-steps", type=int, default=20_000, help="graph RL steps per actor count")
    p.add_argument("--eeg-labels", type=int, default=40, help="queries decoded for the latency figure")
    p.add_argument("--stream-s", type=finite_float, default=600.0, help="seconds of EEG streamed through DDS")
    p.add_argument("--soak-s", type=finite_float, default=600.0, help="seconds of the 4-actor soak run")
    p.add_argument("--onset-queries", type=int, default=40, help="queries shown for the onset figures")
    p.add_argument("--log-minutes", type=finite_float, default=10.0,
                   help="minutes of 64 x 2048 Hz EEG in the log read back")
    args = p.parse_args()
    not_positive = [f"--{name.replace('_', '-')} {value:g}" for name, value in vars(args).items()
                    if name != "json" and value <= 0]
    if not_positive:
        p.error(f"{', '.join(not_positive)}: must be > 0")
    missing = [tool for tool in ("Xvfb", "ip") if shutil.which(tool) is None]
    if missing:  # found out before the quarter of an hour of figures that come first, not after
        p.error(f"{' and '.join(missing)} not found (the onset and two-host figures need them): "
                f"bash scripts/test_deps.sh installs them")
    figures = {"env_table_steps_per_s": env_steps_per_s("reaching", "table", args.env_steps),
               "env_pybullet_steps_per_s": env_steps_per_s("reaching", "pybullet", args.pybullet_steps),
               "navigation_env_steps_per_s": env_steps_per_s("navigation", "table", args.env_steps),
               **{f"{task}_table_build_s": table_build_s(task) for task in ("reaching", "navigation")}}
    figures["env_table_speedup"] = figures["env_table_steps_per_s"] / figures["env_pybullet_steps_per_s"]
    figures.update(hf_timings())
    figures.update(graph_figures(args.graph_steps))
    figures.update(ppo_throughput())
    for actors in (1, 2, 4):
        figures.update(split_hosts_figures(args.rl_steps, actors))
    figures.update(flow_control_figures(args.rl_steps))
    figures.update(eeg_figures(args.stream_s, args.eeg_labels))
    figures.update(subject_view_figures(args.onset_queries))
    figures.update(soak(args.soak_s))
    figures.update(log_reading_figures(args.log_minutes))
    lower_is_better = {"graph_step_latency_p50_ms", "eeg_decode_latency_p99_ms", "eegnet_train_s"}
    met = {k: (figures[k] <= v if k in lower_is_better else figures[k] >= v) for k, v in TARGETS.items()}
    met["eeg_stream_lost"] = figures["eeg_stream_lost"] == 0 and figures["eeg_stream_out_of_order"] == 0
    met["soak_rss_growth"] = figures["soak_rss_growth"] <= 0.05
    met["soak_rollouts_lost"] = figures["soak_rollouts_lost"] == 0 and (
        figures["soak_rollouts_logged"] == figures["soak_rollouts_cut"])
    if args.json:
        print(to_json({"machine": machine(), "figures": figures, "targets_met": met}, indent=2))
        return 0
    command = "python scripts/bench.py " + " ".join(sys.argv[1:])
    rows = [
        ("env core, cached table", f"{figures['env_table_steps_per_s']:,.0f} steps/s", ">= 50,000 steps/s",
         met["env_table_steps_per_s"]),
        ("env core, pybullet every step", f"{figures['env_pybullet_steps_per_s']:,.0f} steps/s", "-", None),
        ("table speed-up (same run)", f"{figures['env_table_speedup']:,.0f} x", "-", None),
        ("navigation env core, cached table", f"{figures['navigation_env_steps_per_s']:,.0f} steps/s", "-", None),
        ("table build with pybullet, cold: reaching / navigation",
         f"{figures['reaching_table_build_s']:.1f} / {figures['navigation_table_build_s']:.1f} s", "-", None),
        ("F-hat update per label (300 labels, 10 updates each)", f"{figures['hf_update_ms_per_label']:.2f} ms",
         "-", None),
        ("pi_HF inference per step", f"{figures['hf_inference_ms_per_step']:.3f} ms", "-", None),
        (f"graph, non-query steps with pi_HF ({figures['graph_steps']} steps)", f"{figures['graph_steps_per_s']:,.0f} steps/s",
         ">= 300 steps/s", met["graph_steps_per_s"]),
        ("graph step latency p50", f"{figures['graph_step_latency_p50_ms']:.2f} ms", "<= 3 ms",
         met["graph_step_latency_p50_ms"]),
        ("graph step latency p99", f"{figures['graph_step_latency_p99_ms']:.2f} ms", "-", None),
        (f"PPO learner update, rollout of {figures['ppo_rollout']}", f"{figures['ppo_update_samples_per_s']:,.0f} samples/s",
         "-", None),
        ("Stable-Baselines3 PPO train(), same settings", f"{figures['sb3_update_samples_per_s']:,.0f} samples/s", "-", None),
        ("ours / SB3 (same run)", f"{figures['ppo_vs_sb3']:.2f} x", ">= 1.0", met["ppo_vs_sb3"]),
        (f"PPO + {figures['ppo_sil_updates']} self-imitation minibatches", f"{figures['ppo_sil_update_samples_per_s']:,.0f} samples/s", "-", None),
        *[(f"graph RL steps, {k} actor{'s' * (k > 1)}: one host / learner and actors on two hosts",
           f"{figures[f'graph_rl_steps_per_s_{k}_actors']:,.0f} / {figures[f'split_rl_steps_per_s_{k}_actors']:,.0f} "
           f"steps/s ({figures[f'split_ratio_{k}_actors']:.2f} x)", "-", None) for k in (1, 2, 4)],
        ("graph RL steps, 4 actors, one host: with flow control / without (`--rollout-window 0`)",
         f"{figures['graph_rl_steps_per_s_4_actors']:,.0f} / {figures['unbounded_rl_steps_per_s_4_actors']:,.0f} "
         f"steps/s; {figures['graph_rl_stale_share_4_actors']:.0%} / "
         f"{figures['unbounded_rl_stale_share_4_actors']:.0%} of the rollouts stale", "-", None),
        (f"EEGNet offline training, {figures['eegnet_train_epochs']} epochs, "
         f"{figures['eegnet_train_threads']} torch threads", f"{figures['eegnet_train_s']:.1f} s",
         "<= 60 s", met["eegnet_train_s"]),
        (f"EEG decode latency p50 ({figures['eeg_decoded']} queries)", f"{figures['eeg_decode_latency_p50_ms']:.1f} ms",
         "-", None),
        ("EEG decode latency p99", f"{figures['eeg_decode_latency_p99_ms']:.1f} ms", "<= 50 ms",
         met["eeg_decode_latency_p99_ms"]),
        (f"EEG decode latency with the amplifier on LSL, p50 / p99 ({figures['lsl_decoded']} queries)",
         f"{figures['lsl_decode_latency_p50_ms']:.1f} / {figures['lsl_decode_latency_p99_ms']:.1f} ms", "-", None),
        (f"EEG decode in process, p50 ({figures['decode_queries']} queries): clean / one electrode flat, "
         "interpolated", f"{figures['decode_clean_p50_ms']:.2f} / {figures['decode_interpolated_p50_ms']:.2f} ms",
         "-", None),
        ("... the first epoch with that electrode flat (builds its interpolation matrix)",
         f"{figures['decode_first_interpolated_ms']:.1f} ms", "-", None),
        ("LSL amplifier -> eeg/raw, last sample of a chunk, p50 / p99",
         f"{figures['lsl_chunk_delay_p50_ms']:.1f} / {figures['lsl_chunk_delay_p99_ms']:.1f} ms", "-", None),
        (f"... p99 of the chunks logged after the first {LSL_BACKLOG_S:.0f} s",
         f"{figures['lsl_settled_chunk_delay_p99_ms']:.1f} ms", "-", None),
        (f"64 x 2048 Hz through DDS for {figures['eeg_stream_s']:.0f} s",
         f"{figures['eeg_stream_chunks']:,} chunks, {figures['eeg_stream_lost']} lost, "
         f"{figures['eeg_stream_out_of_order']} out of order", "0 lost", met["eeg_stream_lost"]),
        (f"query onset on screen, p50 ({figures['onset_screen_seen']} of {figures['onset_queries']} queries seen, "
         f"{figures['onset_still']} did not move the arm)",
         f"{figures['onset_screen_p50_ms']:.1f} ms", "-", None),
        ("query onset on screen, p99", f"{figures['onset_screen_p99_ms']:.1f} ms", "-", None),
        ("query onset without a window (first moved joint_states), p50 / p99",
         f"{figures['onset_joint_states_p50_ms']:.1f} / {figures['onset_joint_states_p99_ms']:.1f} ms", "-", None),
        ("frames of an animated query motion", f"{figures['query_motion_fps']:.1f} frames/s", "-", None),
        (f"soak: {figures['soak_actors']} actors + learner, {figures['soak_s'] / 60:.0f} min, resident memory",
         f"{figures['soak_rss_warm_mib']:,.0f} -> {figures['soak_rss_end_mib']:,.0f} MiB "
         f"({figures['soak_rss_growth']:+.1%})", "<= +5% after warm-up", met["soak_rss_growth"]),
        ("soak: node whose memory grew most", f"{figures['soak_worst_node']} {figures['soak_worst_node_growth']:+.1%}",
         "-", None),
        (f"soak: rollouts ({figures['soak_rl_steps']:,} RL steps)",
         f"{figures['soak_rollouts_cut']:,} cut, {figures['soak_rollouts_logged']:,} logged, "
         f"{figures['soak_rollouts_lost']} lost, {figures['soak_rollouts_stale']} stale", "0 lost",
         met["soak_rollouts_lost"]),
        (f"summary of a log with {figures['log_eeg_minutes']:g} min of 64 x 2048 Hz EEG ({figures['log_mib']:,.0f} MiB): "
         "finished / recorder killed", f"{figures['log_summary_s']:.1f} / {figures['log_summary_killed_s']:.1f} s, "
         f"{figures['log_summary_peak_mib']:,.0f} / {figures['log_summary_killed_peak_mib']:,.0f} MiB peak", "-", None),
        ("... every message of it decoded (`load_run` without `topics`)",
         f"{figures['log_every_message_s']:.1f} s, {figures['log_every_message_peak_mib']:,.0f} MiB peak", "-", None),
        ("... exported to a BDF (`export_calibration.py`)",
         f"{figures['log_export_s']:.1f} s, {figures['log_export_peak_mib']:,.0f} MiB peak", "-", None),
    ]
    table = "\n".join(f"| {name} | {value} | {target} | {'' if ok is None else ('yes' if ok else 'NO')} |"
                      for name, value, target, ok in rows)
    text = f"""# Benchmarks

Written by `{command.strip()}` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.

Machine: {machine()}.

| what | measured | target | met |
|---|---|---|---|
{table}

- The env figures step the same seeded random actions through `ReachingEnv` with the
  cached pybullet table and with pybullet asked at every step (IK, collision, six rays),
  one after the other in the same process, then through `NavigationEnv` (table only: its
  lattice is decided once, the husky's moves are not simulated step by step). The build
  times are each task's `build_table` from scratch, what a first run pays before the
  table is cached under `~/.cache/bci`.
- F-hat's update time is one label of Algorithm 1 (purify B_HF, add, 10 Adam steps on
  batches from B_HF and B_PB) averaged over the first 300 labels; inference is one
  `HFPolicy.act` (EDL forward, softmax, keyed draw), one thread, as in the nodes.
- The graph figures come from a real run (`scripts/launch.py --eps-aq 0 --steps N`: sim,
  actor running pi_HF, arbiter, oracle, HF learner, evaluator and recorder as separate
  processes over Fast DDS, localhost; eps_AQ = 0 so no step is a query) and are
  read back from its MCAP: throughput from the arbiter's action stamps, latency from the
  sim publishing s_t to it publishing s_t+1 (sim -> actor -> arbiter -> sim).
- PPO throughput: rollout samples per second of one learner update (GAE, 4 epochs of 4
  minibatches; 32 tanh units, separate pi and V), ours (`PPOLearner.add`, which also
  computes the values and GAE) and SB3's `PPO.train()` on the same rollout length, epochs,
  minibatch size and network, one thread each, median of 5, in the same process.
- Graph RL steps: `launch.py --no-hf --rl-steps N --actors K`, t_RL's progress: the
  learner's step count between its first update and its last over the time between them
  (MCAP log times; until 2026-12-18 the steps of every rollout received, stale ones too);
  "stale": the share of rollouts whose pi_RL steps PPO left out for their age;
  "two hosts": the same run as `--only learners` and `--only actors` on two network
  namespaces joined by a bridge (scripts/netns_hosts.py, Fast DDS over UDP only, one
  machine's two cores shared by both), one after the other in the same bench run.
- EEG: EEGNet trained on 20 simulated one-minute sessions of subject S2 (early stopping,
  one process, torch's default threads as in train_eeg.py: the row says how many); decode
  latency from the end of each epoch window (query onset + 0.8 s) to the `feedback_raw`
  message in the MCAP, in a `--feedback eeg --no-aq` run;
  with LSL: the same run with `--eeg-lsl`, a simulated session played onto LSL in 32-sample
  pushes by `scripts/lsl_stream.py` (another process, this machine, stamping each sample when
  it was taken), and the delay of each `eeg/raw` chunk from its last sample's LSL timestamp to
  its log time, over the whole run and over the chunks logged 3 s or more after the first
  (what the amplifier pushed while the graph started comes as a block in those first seconds:
  up to 756 ms late in a scratch run of the same launch with an xDAWN decoder, whose later
  chunks had a p99 of 19.1 ms);
  in process: the same decoder's `OnlineDecoder` (one thread) holding a whole simulated session,
  each query's `on_query` timed, first over the clean stream, then over the same stream with
  Cz set to 0 V (flat, so interpolated from the other 63 channels by MNE's spherical splines);
  the first such epoch builds the matrix (`preprocessing.interpolation_matrix`), the others
  reuse it;
  the stream: `eeg_source` alone, 32-sample chunks, every `first_sample` counted by a
  subscriber in the bench process.
- Onsets: `launch.py --gui --no-aq --human-pace 0.5` on a virtual X screen (Xvfb, Mesa's
  software GL) and the same run without `--gui`; from the arbiter's decision (the Action's
  stamp) to the onset each Query carries: the first moved frame seen in the window's pixels
  (read back from the X server), or the first moved pose published on `joint_states`. Frames
  per second: `joint_states` messages in each query's `human_pace_s` after its onset, median.
- Soak: `launch.py --no-hf --actors 4 --timeout S` (9 node processes); resident memory
  (VmRSS of each node and its children, summed) sampled every 5 s, growth from the sample
  at 2 min to the last; rollouts: each actor numbers its segments, "cut" is the count the
  sequence numbers imply, "logged" what the recorder got, "lost" the learner's gap count,
  "stale" those whose pi_RL steps were more than `max_staleness` versions behind: kept out of
  PPO's batch, still in B_RL and t_RL (counted, not lost; pi_HF's guided segments are never
  stale).
- Log reading: a log written by `RunLog` as the recorder writes (zstd chunks of 256 KiB) with
  random 32-sample chunks of 64 channels at 2048 Hz and a query and its label every 3 s, read
  in a fresh Python process each (`summarize`, as `inspect_log.py` does; `load_run(path)`, which
  decodes every float of the EEG into a Python float; `export_calibration.export`, which writes
  the BDF of a calibration run); peak: that process's maximum resident memory. "Recorder
  killed": the same log copied before its summary was written.
"""
    path = ROOT / "docs" / "BENCHMARKS.md"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
