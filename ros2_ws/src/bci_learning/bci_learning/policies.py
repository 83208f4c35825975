"""Behaviour policies the actor can run (core: no rclpy)."""
import numpy as np
from bci_sim.seeding import keyed_rng


def sample_action(probs: np.ndarray, seed: int, episode: int, step: int) -> int:
    """a_t ~ probs, drawn from the generator keyed by (seed, "actor", episode, step)."""
    u = keyed_rng(seed, "actor", episode, step).random()
    return int(min(np.searchsorted(np.cumsum(probs), u * probs.sum(), side="right"), len(probs) - 1))


class UniformPolicy:
    """Every action equally likely and no confidence: with it every step is a query."""

    policy_id = "uniform"
    version = 0

    def __init__(self, n_actions: int):
        self.n_actions = n_actions

    def act(self, observation: np.ndarray, seed: int, episode: int, step: int):
        probs = np.full(self.n_actions, 1.0 / self.n_actions)
        return sample_action(probs, seed, episode, step), 0.0, probs


POLICIES = {"uniform": UniformPolicy}
