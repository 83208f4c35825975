"""Behaviour policies the actor runs (core: no rclpy)."""
import numpy as np
from bci_sim.seeding import keyed_rng

from . import edl, ppo
from .hf_learning import make_net
from .weights import numpy_params, unflatten_into


def sample_action(probs: np.ndarray, seed: int, episode: int, step: int, actor: int = 0) -> int:
    """a_t ~ probs, drawn from the generator keyed by (seed, "actor", actor, episode, step)."""
    u = keyed_rng(seed, "actor", actor, episode, step).random()
    return int(min(np.searchsorted(np.cumsum(probs), u * probs.sum(), side="right"), len(probs) - 1))


class UniformPolicy:
    """Every action equally likely and no confidence: with it every step is a query."""

    policy_id = "uniform"

    def __init__(self, obs_low, obs_high, n_actions: int, **_):
        self.n_actions = n_actions
        self.version = 0

    def act(self, observation: np.ndarray, seed: int, episode: int, step: int, actor: int = 0):
        probs = np.full(self.n_actions, 1.0 / self.n_actions)
        return sample_action(probs, seed, episode, step, actor), 0.0, probs

    def load(self, version, names, ndims, shapes, data) -> None:
        raise ValueError("the uniform policy has no weights")


class HFPolicy:
    """pi_HF from F-hat: acts with softmax(p_good / T); its confidence is c of the chosen action.

    Inference runs in numpy on the parameters; the torch module only checks the layout of
    incoming weights (and keeps the old ones when it is wrong).
    """

    policy_id = "hf"

    def __init__(self, obs_low, obs_high, n_actions: int, hidden: int = 32, temperature: float = 0.1, seed: int = 0):
        self.net = make_net(obs_low, obs_high, n_actions, hidden, seed)  # same initial F-hat as the learner
        self.params = numpy_params(self.net)
        self.temperature = temperature
        self.version = 0

    def evidence(self, observations: np.ndarray) -> np.ndarray:
        return edl.evidence_numpy(self.params, observations)

    def act(self, observation: np.ndarray, seed: int, episode: int, step: int, actor: int = 0):
        ev = self.evidence(observation)[0]
        probs = edl.behaviour_probs(edl.p_good(ev), self.temperature)
        action = sample_action(probs, seed, episode, step, actor)
        return action, float(edl.confidence(ev)[action]), probs

    def greedy(self, observations: np.ndarray) -> np.ndarray:
        """Eq. 1: pi_HF(s) = argmax_a F-hat(s, a), for a batch of states."""
        return edl.p_good(self.evidence(observations)).argmax(-1)

    def load(self, version, names, ndims, shapes, data) -> None:
        unflatten_into(self.net, names, ndims, shapes, data)  # raises, and keeps the old weights, on a bad layout
        self.params = numpy_params(self.net)
        self.version = int(version)


class RLPolicy:
    """pi_RL: samples from the PPO policy head; it never asks, so its confidence is 1."""

    policy_id = "rl"

    def __init__(self, obs_low, obs_high, n_actions: int, hidden: int = 32, seed: int = 0, **_):
        self.net = ppo.make_actor_critic(obs_low, obs_high, n_actions, hidden, seed)  # the learner's initial weights
        self.params = numpy_params(self.net)
        self.version = 0

    def probs(self, observations: np.ndarray) -> np.ndarray:
        return ppo.policy_numpy(self.params, observations)

    def act(self, observation: np.ndarray, seed: int, episode: int, step: int, actor: int = 0):
        probs = self.probs(observation)[0]
        return sample_action(probs, seed, episode, step, actor), 1.0, probs

    def greedy(self, observations: np.ndarray) -> np.ndarray:
        return self.probs(observations).argmax(-1)

    def load(self, version, names, ndims, shapes, data) -> None:
        unflatten_into(self.net, names, ndims, shapes, data)
        self.params = numpy_params(self.net)
        self.version = int(version)


POLICIES = {"uniform": UniformPolicy, "hf": HFPolicy, "rl": RLPolicy}
