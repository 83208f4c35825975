"""The baseline of Akinola et al. 2019, "Accelerated robot learning via human brain signals"
(core: no rclpy), as its public code (junyaoshi/feedback-navigation) describes it.

No active query, no purified buffer, no EDL: every step the agent takes is judged, a
feedback regressor F(s, a) in [0, 1] is fitted to all judgements with binary cross-entropy,
and the behaviour policy mixes it into PPO's policy by a weight rho ("RL importance"):

    pi_b(.|s) = softmax(rho * logits_RL(s) + (1 - rho) * feedback_scale * F(s, .))

rho is 0 for the first `feedback_only_steps`, then rises linearly from `rho_start` to 1 over
`transition_steps`; feedback is collected while rho < 1. PPO learns from every step with the
log-probability of pi_RL alone (their code records pi_RL's, not the mixture's), and there is
no self-imitation buffer (the paper's point: Active HF+RL keeps reviewing pi_HF's good episodes,
this baseline does not). PPO itself is the project's (same network and hyperparameters
as for every method, as the paper compares them).
"""
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from .hf_learning import FeedbackBuffer
from .policies import RLPolicy, sample_action
from .nets import numpy_params, register_input_scaling, scale_input
from .weights import scaled_input_numpy


@dataclass(frozen=True)
class BaselineConfig:
    hidden: int = 8                   # the feedback net's hidden units (their code)
    feedback_scale: float = 8.0       # F in [0, 1] scaled into logits ("fb_constant")
    feedback_only_steps: int = 1_000
    rho_start: float = 0.2
    transition_steps: int = 20_000    # rho from rho_start to 1 over this many steps
    learning_rate: float = 0.1        # plain SGD; at their 1e-4 (and at 1e-2) F stays near chance within
                                      # the feedback phase here (tests/test_akinola2019.py measures it learning)
    batch: int = 64
    updates: int = 32                 # SGD minibatches after every PPO update

    @property
    def feedback_steps(self) -> int:
        """Steps that are judged: all while the feedback policy has a weight."""
        return self.feedback_only_steps + self.transition_steps


def rl_importance(step: int, config: BaselineConfig) -> float:
    """rho at an env step: 0, then rho_start -> 1 linearly, then 1."""
    if step < config.feedback_only_steps:
        return 0.0
    progress = min(1.0, (step - config.feedback_only_steps) / config.transition_steps)
    return config.rho_start + (1.0 - config.rho_start) * progress


class FeedbackRegressor(nn.Module):
    """F(s, a): one hidden ReLU layer, a sigmoid per action."""

    def __init__(self, obs_low, obs_high, n_actions: int, hidden: int):
        super().__init__()
        register_input_scaling(self, obs_low, obs_high)
        self.body = nn.Sequential(nn.Linear(len(obs_low), hidden), nn.ReLU(), nn.Linear(hidden, n_actions))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Logits of F, (batch, n_actions)."""
        return self.body(scale_input(self, obs))


def feedback_numpy(params: dict, obs) -> np.ndarray:
    """F(s, .) in numpy from the regressor's state_dict."""
    x = scaled_input_numpy(params, obs)
    logits = np.maximum(x @ params["body.0.weight"].T + params["body.0.bias"], 0) @ params["body.2.weight"].T \
        + params["body.2.bias"]
    return 1.0 / (1.0 + np.exp(-logits))


def feedback_loss(logits: torch.Tensor, actions: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of F(s, a) against the judgement of the action taken."""
    taken = logits.gather(-1, actions[:, None]).squeeze(-1)
    return nn.functional.binary_cross_entropy_with_logits(taken, labels)


def mixture_probs(rl_logits: np.ndarray, feedback: np.ndarray, rho: float, scale: float) -> np.ndarray:
    """pi_b = softmax(rho * logits_RL + (1 - rho) * scale * F)."""
    z = rho * rl_logits + (1.0 - rho) * scale * feedback
    z = np.exp(z - z.max(-1, keepdims=True))
    return z / z.sum(-1, keepdims=True)


class MixturePolicy(RLPolicy):
    """The actor's policy: samples from pi_b; reports pi_RL's probabilities (for the
    log-probability PPO learns with) and loads pi_RL's weights like RLPolicy."""

    policy_id = "akinola2019"

    def __init__(self, obs_dim: int, n_actions: int, hidden: int, config: BaselineConfig):
        super().__init__(obs_dim, n_actions, hidden)
        self.config = config
        self.feedback_params = None
        self.rho = 0.0

    def act(self, observation: np.ndarray, seed: int, episode: int, step: int, actor: int = 0):
        rl = self.probs(observation)[0]
        behaviour = rl if self.feedback_params is None or self.rho >= 1.0 else mixture_probs(
            np.log(np.maximum(rl, 1e-12)), feedback_numpy(self.feedback_params, observation)[0], self.rho,
            self.config.feedback_scale)
        return sample_action(behaviour, seed, episode, step, actor), 1.0, rl


class FeedbackLearner:
    """Every judgement kept; F refitted by SGD minibatches after each PPO update."""

    def __init__(self, config: BaselineConfig, obs_low, obs_high, n_actions: int, seed: int, truth=None):
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self.net = FeedbackRegressor(obs_low, obs_high, n_actions, config.hidden)
        self.optimizer = torch.optim.SGD(self.net.parameters(), lr=config.learning_rate)
        self.config, self.rng, self.truth = config, np.random.default_rng(seed), truth
        self.buffer = FeedbackBuffer(len(obs_low))

    @property
    def labels(self) -> int:
        return len(self.buffer)

    def add_label(self, obs, action: int, label: int, state_id: int) -> None:
        self.buffer.add(obs, action, label, state_id)

    def update(self) -> None:
        b = self.buffer
        if not len(b):
            return
        for _ in range(self.config.updates):
            idx = self.rng.integers(len(b), size=min(self.config.batch, len(b)))
            loss = feedback_loss(self.net(torch.as_tensor(b.obs[idx])), torch.as_tensor(b.actions[idx]),
                                 torch.as_tensor(b.labels[idx], dtype=torch.float32))
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()

    def params(self) -> dict:
        return numpy_params(self.net)

    def greedy(self, observations: np.ndarray) -> np.ndarray:
        """The feedback policy alone: argmax_a F(s, a)."""
        return feedback_numpy(self.params(), observations).argmax(-1)

    def label_accuracy(self) -> float:
        """Share of the judgements that agree with the ground truth (the oracle's noise)."""
        b = self.buffer
        if self.truth is None or not len(b):
            return float("nan")
        return float(np.mean(b.labels == self.truth[b.state_ids, b.actions]))
