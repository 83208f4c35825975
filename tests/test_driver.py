"""One seed through the real graph and through the in-process driver: the same decisions."""
import subprocess

import torch
from bci_eeg.oracle import NoisyOracle
from bci_learning.driver import HFRunConfig, run_hf
from bci_learning.gating import GateConfig
from bci_learning.hf_learning import HFConfig
from bci_learning.run_summary import read_topics
from bci_sim.tasks import make_env
from graph_run import LAUNCH

SEED, LABELS, EPS_AQ = 5, 12, 0.5


def driver_decisions():
    result = run_hf(HFRunConfig(seed=SEED, accuracy=0.7, gate=GateConfig(eps_aq=EPS_AQ),
                                hf=HFConfig(label_budget=LABELS)))
    actions = [(e[1], e[2], e[3], False, e[4]) if e[0] == "go" else (e[2], e[3], e[4], True, e[5])
               for e in result.log if e[0] in ("go", "query")]
    labels = [(e[1], e[2]) for e in result.log if e[0] == "label"]
    return actions, labels, result


def test_graph_and_driver_make_the_same_decisions(tmp_path):
    p = subprocess.run([*LAUNCH, "--out", str(tmp_path), "--run-id", "same", "--quiet", "--seed", str(SEED),
                        "--labels", str(LABELS), "--eps-aq", str(EPS_AQ), "--human-pace", "0.1",
                        "--feedback-timeout", "5", "--rl-steps", "0"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    topics = read_topics(tmp_path / "same")
    graph_actions = [(a.episode, a.step, a.action, a.queried, a.policy_version) for _, a in topics["action"]]
    graph_labels = [(f.query_id, f.label) for _, f in topics["feedback"]]
    graph_versions = [s.version for _, s in topics["hf/stats"]]
    actions, labels, result = driver_decisions()
    assert len(labels) == LABELS and graph_labels == labels
    assert graph_actions == actions
    assert graph_versions == list(range(LABELS + 1))  # one version per label applied
    assert max(v for *_, v in actions) == LABELS - 1   # the last query was made with K-1 labels applied
    evals = [(e.labels, round(e.spl, 6)) for _, e in topics["eval"]]
    assert evals == [(n, round(spl, 6)) for n, spl, _ in result.curve if n <= LABELS]


def test_driver_is_deterministic():
    first, second = driver_decisions(), driver_decisions()
    assert first[:2] == second[:2]


def test_driver_runs_torch_on_one_thread_as_the_learner_nodes_do():
    """Two threads round F-hat's sums differently: a caller's thread count must not change a run."""
    class CountingThreads(NoisyOracle):
        def judge(self, query_id, state_id, action):
            seen.add(torch.get_num_threads())
            return super().judge(query_id, state_id, action)
    seen, before = set(), torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        env = make_env("reaching")
        run_hf(HFRunConfig(seed=SEED, hf=HFConfig(label_budget=3)), judge=CountingThreads(env.table.optimal, 0.7, SEED))
        assert seen == {1} and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_the_driver_runs_the_robot_it_is_given():
    """As the graph does with --urdf: the Panda's table judges the labels of stage 2 and is
    what both stages step (its lasers read other distances than the xArm's)."""
    import numpy as np
    from bci_learning.driver import RLRunConfig, run_rl
    from bci_learning.ppo import PPOConfig
    panda, xarm = (make_env("reaching", urdf=urdf).table for urdf in ("franka_panda/panda.urdf", ""))
    hf = run_hf(HFRunConfig(urdf="franka_panda/panda.urdf", seed=SEED, accuracy=1.0, hf=HFConfig(label_budget=5)))
    assert hf.learner.truth is not None and np.array_equal(hf.learner.truth, panda.optimal)
    assert not np.array_equal(panda.optimal, xarm.optimal)
    rl = run_rl(RLRunConfig(urdf="franka_panda/panda.urdf", seed=SEED,
                            ppo=PPOConfig(total_steps=1024, rollout_steps=256)))
    seen = rl.learner.sil.obs[:len(rl.learner.sil)]
    assert len(seen) > 0 and all((panda.observation == o).all(axis=1).any() for o in seen)
    assert not all((xarm.observation == o).all(axis=1).any() for o in seen)
