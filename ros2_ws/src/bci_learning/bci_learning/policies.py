"""Behaviour policies the acting nodes run (core: no rclpy, and no torch).

The actor, the RL actors and the evaluator act in numpy on the weights the learners
publish (each learner publishes its first version at start), so none of them imports torch.
Below are edl.FeedbackNet's and ppo.ActorCritic's forward passes in numpy, each beside the
weight layout it reads; tests/test_edl.py and tests/test_ppo.py check both against torch.
"""
import numpy as np
from bci_sim.seeding import keyed_rng

from .evidence import behaviour_probs, confidence, p_good
from .weights import input_layout, scaled_input_numpy, unflatten


def sample_action(probs: np.ndarray, seed: int, episode: int, step: int, actor: int = 0) -> int:
    """a_t ~ probs, drawn from the generator keyed by (seed, "actor", actor, episode, step)."""
    u = keyed_rng(seed, "actor", actor, episode, step).random()
    return int(min(np.searchsorted(np.cumsum(probs), u * probs.sum(), side="right"), len(probs) - 1))


def feedback_net_layout(obs_dim: int, n_actions: int, hidden: int) -> dict:
    """edl.FeedbackNet's state_dict: {name: shape}, in order."""
    return {**input_layout(obs_dim), "body.0.weight": (hidden, obs_dim), "body.0.bias": (hidden,),
            "body.2.weight": (2 * n_actions, hidden), "body.2.bias": (2 * n_actions,)}


def feedback_evidence(params: dict, obs: np.ndarray) -> np.ndarray:
    """FeedbackNet.forward in numpy: evidence, shape (batch, n_actions, 2) with columns [good, bad]."""
    x = scaled_input_numpy(params, obs)
    hidden = np.maximum(x @ params["body.0.weight"].T + params["body.0.bias"], 0.0)
    out = hidden @ params["body.2.weight"].T + params["body.2.bias"]
    return np.logaddexp(0.0, out).reshape(len(x), -1, 2)  # softplus


def actor_critic_layout(obs_dim: int, n_actions: int, hidden: int) -> dict:
    """ppo.ActorCritic's state_dict: {name: shape}, in order."""
    return {**input_layout(obs_dim),
            "pi.0.weight": (hidden, obs_dim), "pi.0.bias": (hidden,), "pi.2.weight": (n_actions, hidden),
            "pi.2.bias": (n_actions,),
            "v.0.weight": (hidden, obs_dim), "v.0.bias": (hidden,), "v.2.weight": (1, hidden), "v.2.bias": (1,)}


def action_probs(params: dict, obs: np.ndarray) -> np.ndarray:
    """ActorCritic's policy head in numpy: pi_RL(.|s) for a batch of observations."""
    x = scaled_input_numpy(params, obs)
    logits = np.tanh(x @ params["pi.0.weight"].T + params["pi.0.bias"]) @ params["pi.2.weight"].T + params["pi.2.bias"]
    z = np.exp(logits - logits.max(-1, keepdims=True))
    return z / z.sum(-1, keepdims=True)


class UniformPolicy:
    """Every action equally likely and no confidence: with it every step is a query."""

    policy_id = "uniform"
    ready = True

    def __init__(self, obs_dim: int, n_actions: int, **_):
        self.n_actions = n_actions
        self.version = 0

    def act(self, observation: np.ndarray, seed: int, episode: int, step: int, actor: int = 0):
        probs = np.full(self.n_actions, 1.0 / self.n_actions)
        return sample_action(probs, seed, episode, step, actor), 0.0, probs

    def load(self, version, names, ndims, shapes, data) -> None:
        raise ValueError("the uniform policy has no weights")


class LearnedPolicy:
    """A policy that acts on the last weights a learner sent it; it cannot act before the first."""

    def __init__(self, layout: dict):
        self.layout = layout
        self.params = None
        self.version = -1

    @property
    def ready(self) -> bool:
        return self.params is not None

    def weights(self) -> dict:
        if self.params is None:
            raise RuntimeError(f"the {self.policy_id} policy has no weights yet: its learner has not published any")
        return self.params

    def load(self, version, names, ndims, shapes, data) -> None:
        """A Weights message's fields; raises WeightsLayoutError, and keeps the old weights, on a bad layout."""
        self.params = unflatten(self.layout, names, ndims, shapes, data)
        self.version = int(version)


class HFPolicy(LearnedPolicy):
    """pi_HF from F-hat: acts with softmax(p_good / T); its confidence is c of the chosen action."""

    policy_id = "hf"

    def __init__(self, obs_dim: int, n_actions: int, hidden: int = 32, temperature: float = 0.1):
        super().__init__(feedback_net_layout(obs_dim, n_actions, hidden))
        self.temperature = temperature

    def evidence(self, observations: np.ndarray) -> np.ndarray:
        return feedback_evidence(self.weights(), observations)

    def act(self, observation: np.ndarray, seed: int, episode: int, step: int, actor: int = 0):
        ev = self.evidence(observation)[0]
        probs = behaviour_probs(p_good(ev), self.temperature)
        action = sample_action(probs, seed, episode, step, actor)
        return action, float(confidence(ev)[action]), probs

    def greedy(self, observations: np.ndarray) -> np.ndarray:
        """Eq. 1: pi_HF(s) = argmax_a F-hat(s, a), for a batch of states."""
        return p_good(self.evidence(observations)).argmax(-1)


class RLPolicy(LearnedPolicy):
    """pi_RL: samples from the PPO policy head; it never asks, so its confidence is 1."""

    policy_id = "rl"

    def __init__(self, obs_dim: int, n_actions: int, hidden: int = 32, **_):
        super().__init__(actor_critic_layout(obs_dim, n_actions, hidden))

    def probs(self, observations: np.ndarray) -> np.ndarray:
        return action_probs(self.weights(), observations)

    def act(self, observation: np.ndarray, seed: int, episode: int, step: int, actor: int = 0):
        probs = self.probs(observation)[0]
        return sample_action(probs, seed, episode, step, actor), 1.0, probs

    def greedy(self, observations: np.ndarray) -> np.ndarray:
        return self.probs(observations).argmax(-1)


POLICIES = {"uniform": UniformPolicy, "hf": HFPolicy, "rl": RLPolicy}
