#!/usr/bin/env python3
"""Benchmarks: env core (cached table vs pybullet each step) and the graph's non-query steps.

    python scripts/bench.py            # writes docs/BENCHMARKS.md
    python scripts/bench.py --json     # prints the same figures as JSON

Targets (2-core machine): env core >= 50,000 steps/s; graph >= 300 non-query steps/s;
p50 non-query step latency <= 3 ms.
"""
import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
TARGETS = {"env_table_steps_per_s": 50_000, "graph_steps_per_s": 300, "graph_step_latency_p50_ms": 3.0}


def env_steps_per_s(backend: str, n: int, seed: int = 0) -> float:
    from bci_sim.reaching import ReachingEnv
    env = ReachingEnv(seed=seed, backend=backend)
    actions = np.random.default_rng(seed).integers(0, 6, n)
    env.reset()
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    rate = n / (time.perf_counter() - t0)
    env.close()
    return rate


def hf_timings(labels: int = 300, steps: int = 2000) -> dict:
    """F-hat update time per label (Algorithm 1's inner loop) and pi_HF inference per step."""
    import torch
    from bci_learning.hf_learning import HFConfig, HFLearner
    from bci_learning.policies import HFPolicy
    from bci_sim.reaching import ReachingEnv
    torch.set_num_threads(1)  # as in the nodes
    env = ReachingEnv()
    low, high = env.observation_bounds()
    rng = np.random.default_rng(0)
    states = rng.choice(np.flatnonzero(env.table.reachable), labels)
    learner = HFLearner(HFConfig(), low, high, 6, seed=0, truth=env.table.optimal)
    t0 = time.perf_counter()
    for s in states:
        learner.add_label(env.table.observation[s], int(rng.integers(6)), int(rng.integers(2)), int(s))
    update_ms = (time.perf_counter() - t0) / labels * 1e3
    policy = HFPolicy(low, high, 6)
    observations = env.table.observation[rng.choice(np.flatnonzero(env.table.reachable), steps)]
    t0 = time.perf_counter()
    for i, obs in enumerate(observations):
        policy.act(obs, 0, 0, i)
    return {"hf_update_ms_per_label": update_ms,
            "hf_inference_ms_per_step": (time.perf_counter() - t0) / steps * 1e3}


def stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def graph_figures(steps: int) -> dict:
    """Launch the real graph with no queries and read throughput and latency from its MCAP."""
    from bci_learning.run_summary import read_topics
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, str(ROOT / "scripts" / "launch.py"), "--out", out, "--run-id", "bench", "--quiet",
               "--eps-aq", "0", "--labels", "0", "--steps", str(steps)]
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


def machine() -> str:
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
               platform.processor())
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()} {platform.release()}"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print the figures as JSON, write nothing")
    p.add_argument("--env-steps", type=int, default=200_000)
    p.add_argument("--pybullet-steps", type=int, default=2_000)
    p.add_argument("--graph-steps", type=int, default=3_000)
    args = p.parse_args()
    figures = {"env_table_steps_per_s": env_steps_per_s("table", args.env_steps),
               "env_pybullet_steps_per_s": env_steps_per_s("pybullet", args.pybullet_steps)}
    figures["env_table_speedup"] = figures["env_table_steps_per_s"] / figures["env_pybullet_steps_per_s"]
    figures.update(hf_timings())
    figures.update(graph_figures(args.graph_steps))
    met = {k: (figures[k] <= v if k.endswith("_ms") else figures[k] >= v) for k, v in TARGETS.items()}
    if args.json:
        print(json.dumps({"machine": machine(), "figures": figures, "targets_met": met}, indent=2))
        return 0
    command = "python scripts/bench.py " + " ".join(sys.argv[1:])
    rows = [
        ("env core, cached table", f"{figures['env_table_steps_per_s']:,.0f} steps/s", ">= 50,000 steps/s",
         met["env_table_steps_per_s"]),
        ("env core, pybullet every step", f"{figures['env_pybullet_steps_per_s']:,.0f} steps/s", "-", None),
        ("table speed-up (same run)", f"{figures['env_table_speedup']:,.0f} x", "-", None),
        ("F-hat update per label (300 labels, 10 updates each)", f"{figures['hf_update_ms_per_label']:.2f} ms",
         "-", None),
        ("pi_HF inference per step", f"{figures['hf_inference_ms_per_step']:.3f} ms", "-", None),
        (f"graph, non-query steps with pi_HF ({figures['graph_steps']} steps)", f"{figures['graph_steps_per_s']:,.0f} steps/s",
         ">= 300 steps/s", met["graph_steps_per_s"]),
        ("graph step latency p50", f"{figures['graph_step_latency_p50_ms']:.2f} ms", "<= 3 ms",
         met["graph_step_latency_p50_ms"]),
        ("graph step latency p99", f"{figures['graph_step_latency_p99_ms']:.2f} ms", "-", None),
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
  one after the other in the same process.
- F-hat's update time is one label of Algorithm 1 (purify B_HF, add, 10 Adam steps on
  batches from B_HF and B_PB) averaged over the first 300 labels; inference is one
  `HFPolicy.act` (EDL forward, softmax, keyed draw), one thread, as in the nodes.
- The graph figures come from a real run (`scripts/launch.py --eps-aq 0 --steps N`: sim,
  actor running pi_HF, arbiter, oracle, HF learner, evaluator and recorder as separate
  processes over Fast DDS, localhost; eps_AQ = 0 so no step is a query) and are
  read back from its MCAP: throughput from the arbiter's action stamps, latency from the
  sim publishing s_t to it publishing s_t+1 (sim -> actor -> arbiter -> sim).
"""
    path = ROOT / "docs" / "BENCHMARKS.md"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
