"""The simulated noisy oracle: ground truth from shortest paths, flipped at 1 - accuracy."""
from dataclasses import dataclass

import numpy as np
from bci_sim.seeding import keyed_rng


@dataclass(frozen=True)
class Judgement:
    label: int          # 1 good, 0 bad
    probability: float  # the oracle's probability that the action is good
    truth: int          # the ground truth it started from


def bits_per_label(accuracy: float) -> float:
    """The most a label can tell about the truth it judges, in bits: the capacity 1 - H2(C) of
    a binary symmetric channel that is right with probability C (flips independent per label).
    K such labels carry at most K (1 - H2(C)) bits, whatever learns from them."""
    c = float(accuracy)
    if not 0.0 <= c <= 1.0:
        raise ValueError(f"accuracy must be in [0, 1], got {accuracy}")
    return 1.0 + sum(p * np.log2(p) for p in (c, 1.0 - c) if p > 0)


class NoisyOracle:
    """Judges (state, action) like a subject whose decoded feedback is right with
    probability `accuracy`; the flip for query q is drawn from keyed_rng(seed, "oracle", q)."""

    def __init__(self, good_actions: np.ndarray, accuracy: float, seed: int):
        if not 0.0 <= accuracy <= 1.0:
            raise ValueError(f"accuracy must be in [0, 1], got {accuracy}")
        self.good = np.asarray(good_actions, dtype=bool)
        self.accuracy = float(accuracy)
        self.seed = int(seed)

    def judge(self, query_id: int, state_id: int, action: int) -> Judgement:
        n_states, n_actions = self.good.shape
        if not 0 <= state_id < n_states:
            raise ValueError(f"state_id {state_id} outside 0..{n_states - 1}")
        if not 0 <= action < n_actions:
            raise ValueError(f"action {action} outside 0..{n_actions - 1}")
        truth = int(self.good[state_id, action])
        correct = keyed_rng(self.seed, "oracle", query_id).random() < self.accuracy
        label = truth if correct else 1 - truth
        return Judgement(label, self.accuracy if label else 1.0 - self.accuracy, truth)
