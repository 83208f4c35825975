"""The baseline of Akinola et al. 2019: its schedule, its mixture, its feedback regressor."""
import math

import numpy as np
import pytest
import torch
from bci_learning.akinola2019 import (BaselineConfig, FeedbackLearner, MixturePolicy, feedback_loss, mixture_probs,
                                      rl_importance)
from bci_learning.driver import RLRunConfig, run_rl
from bci_learning.nets import flatten
from bci_learning.ppo import PPOConfig, make_actor_critic
from bci_learning.weights import message_fields
from bci_sim.tasks import make_env


def test_rl_importance_schedule():
    cfg = BaselineConfig(feedback_only_steps=1000, rho_start=0.2, transition_steps=20_000)
    assert rl_importance(0, cfg) == 0.0 and rl_importance(999, cfg) == 0.0
    assert rl_importance(1000, cfg) == pytest.approx(0.2)
    assert rl_importance(11_000, cfg) == pytest.approx(0.6)
    assert rl_importance(21_000, cfg) == 1.0 and rl_importance(50_000, cfg) == 1.0
    assert cfg.feedback_steps == 21_000


def test_mixture_moves_from_feedback_to_rl():
    rl_logits, feedback = np.log(np.array([0.7, 0.2, 0.1])), np.array([0.0, 1.0, 0.0])
    only_feedback = mixture_probs(rl_logits, feedback, 0.0, 8.0)
    assert only_feedback == pytest.approx(np.exp([0, 8, 0]) / np.exp([0, 8, 0]).sum())
    assert mixture_probs(rl_logits, feedback, 1.0, 8.0) == pytest.approx([0.7, 0.2, 0.1])
    half = mixture_probs(rl_logits, feedback, 0.5, 8.0)
    z = 0.5 * rl_logits + 0.5 * 8.0 * feedback
    assert half == pytest.approx(np.exp(z) / np.exp(z).sum())


def test_feedback_loss_is_bce_of_the_taken_action():
    logits = torch.tensor([[0.0, 2.0], [1.0, -1.0]])
    loss = feedback_loss(logits, torch.tensor([1, 0]), torch.tensor([1.0, 0.0]))
    by_hand = -(math.log(1 / (1 + math.exp(-2.0))) + math.log(1 - 1 / (1 + math.exp(-1.0)))) / 2
    assert loss.item() == pytest.approx(by_hand, rel=1e-6)


def test_regressor_learns_consistent_feedback():
    env = make_env("navigation")
    t = env.table
    free = np.flatnonzero(~t.collision & (t.dist < 10 ** 6) & ~t.goal)[::50]
    learner = FeedbackLearner(BaselineConfig(updates=1), *env.observation_bounds(), 3, seed=0, truth=t.optimal)
    rng = np.random.default_rng(0)
    for s in rng.choice(free, 3000):
        a = int(rng.integers(3))
        learner.add_label(t.observation[s], a, int(t.optimal[s, a]), int(s))
    assert learner.label_accuracy() == 1.0
    before = t.optimal[free, learner.greedy(t.observation[free])].mean()
    for _ in range(300):
        learner.update()
    after = t.optimal[free, learner.greedy(t.observation[free])].mean()
    assert after > max(before, 0.6), (before, after)


def test_mixture_policy_samples_the_mixture_but_reports_pi_rl():
    env = make_env("navigation")
    low, high = env.observation_bounds()
    cfg = BaselineConfig()
    policy = MixturePolicy(len(low), 3, 32, cfg)
    policy.load(0, *message_fields(flatten(make_actor_critic(low, high, 3, 32, seed=0))))
    learner = FeedbackLearner(cfg, low, high, 3, 0)
    with torch.no_grad():  # F says "left" everywhere, strongly
        learner.net.body[2].weight.zero_()
        learner.net.body[2].bias.copy_(torch.tensor([-20.0, 20.0, -20.0]))
    policy.feedback_params = learner.params()
    obs = env.reset()[0]
    policy.rho = 0.0
    actions = [policy.act(obs, 0, 0, k)[0] for k in range(200)]
    assert actions.count(1) > 195
    _, _, probs = policy.act(obs, 0, 0, 0)
    assert probs == pytest.approx(policy.probs(obs)[0])  # pi_RL's, for the log-probability PPO learns with
    policy.rho = 1.0
    assert 20 < [policy.act(obs, 0, 0, k)[0] for k in range(200)].count(1) < 120  # pi_RL alone: near uniform


def test_baseline_run_labels_every_step_of_its_feedback_phase():
    cfg = BaselineConfig(feedback_only_steps=200, transition_steps=800)
    r = run_rl(RLRunConfig(task="navigation", seed=1, accuracy=0.7, akinola=cfg,
                           ppo=PPOConfig(total_steps=2048, sil_updates=0), eval_every=1024))
    assert r.labels == 1000 and r.steps >= 2048 and 0.0 <= r.feedback_spl <= 1.0
    again = run_rl(RLRunConfig(task="navigation", seed=1, accuracy=0.7, akinola=cfg,
                               ppo=PPOConfig(total_steps=2048, sil_updates=0), eval_every=1024))
    assert again.curve == r.curve  # same seed, same run
