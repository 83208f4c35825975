"""Stage 2 of Algorithm 1: learning F-hat from queried feedback (core: no rclpy).

Every new label (s_t, a_t, f_t): construct the purified buffer
B_PB = {(s, a, f) in B_HF : F-hat(s, a) = f and c > eps_pb} with the current F-hat, add
the triple to B_HF, then update F-hat with batches drawn from both buffers.
Hyperparameters: HFConfig (hf_config.py).
"""
import numpy as np
import torch
from bci_sim.seeding import keyed_rng

from . import edl
from .hf_config import HFConfig
from .nets import flatten, restoring


class RejectedFeedback(ValueError):
    """A feedback triple that must never enter B_HF; `counter` names the statistic it counts in."""

    def __init__(self, counter: str, why: str):
        super().__init__(why)
        self.counter = counter


def check_feedback(query_id: int, label: int, observation, action: int, labelled: set, obs_low, obs_high,
                   n_actions: int) -> None:
    """Raise RejectedFeedback unless (s, a, f) is a label F-hat may learn from: f is 0 or 1, s
    has the task's length and lies within a span of the task's bounds (a finite but huge value
    would still turn F-hat's weights to inf), a is an action, and the query was not labelled before."""
    if label not in (0, 1):
        raise RejectedFeedback("bad_feedback", f"query {query_id}: label {label} is not 0/1")
    values = np.asarray(observation, np.float64)
    low, high = np.asarray(obs_low, np.float64), np.asarray(obs_high, np.float64)
    span = high - low
    if values.shape != low.shape or not np.isfinite(values).all() or not 0 <= action < n_actions:
        raise RejectedFeedback("bad_feedback", f"query {query_id}: observation of {values.size} values "
                                               f"(need {low.size} finite) / action {action}")
    if ((values < low - span) | (values > high + span)).any():
        raise RejectedFeedback("bad_feedback", f"query {query_id}: observation {values.tolist()} is far outside "
                                               f"the task's bounds")
    if query_id in labelled:
        raise RejectedFeedback("repeated_query", f"query {query_id} was labelled already")


def purified(agrees, confidence, eps_pb: float):
    """Algorithm 1: a label stays in B_PB when F-hat agrees with it and c > eps_PB (arrays too)."""
    return agrees & (confidence > eps_pb)


def make_net(obs_low, obs_high, n_actions: int, hidden: int, seed: int) -> edl.FeedbackNet:
    """F-hat with initial weights drawn from `seed` alone (the global torch RNG is left as it was)."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return edl.FeedbackNet(obs_low, obs_high, n_actions, hidden)


class FeedbackBuffer:
    """B_HF: every (s, a, f) received, with the state id kept for evaluation only."""

    def __init__(self, obs_dim: int, capacity: int = 1024):
        self.size = 0
        self._obs = np.zeros((capacity, obs_dim), np.float32)
        self._ints = np.zeros((capacity, 3), np.int64)  # action, label, state id

    def __len__(self) -> int:
        return self.size

    obs = property(lambda self: self._obs[:self.size])
    actions = property(lambda self: self._ints[:self.size, 0])
    labels = property(lambda self: self._ints[:self.size, 1])
    state_ids = property(lambda self: self._ints[:self.size, 2])

    def add(self, obs, action: int, label: int, state_id: int) -> None:
        if self.size == len(self._obs):  # grow by doubling: amortised O(1) per label
            self._obs = np.concatenate([self._obs, np.zeros_like(self._obs)])
            self._ints = np.concatenate([self._ints, np.zeros_like(self._ints)])
        self._obs[self.size] = obs
        self._ints[self.size] = (action, label, state_id)
        self.size += 1


class HFLearner:
    def __init__(self, config: HFConfig, obs_low, obs_high, n_actions: int, seed: int, truth=None):
        config.validate()
        self.config, self.seed, self.n_actions = config, int(seed), n_actions
        self.truth = truth  # (states, actions) ground truth, only to report B_PB's accuracy
        self.net = make_net(obs_low, obs_high, n_actions, config.hidden, seed)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        self.buffer = FeedbackBuffer(len(obs_low))
        self.purified = np.zeros(0, np.int64)  # indices into the buffer: B_PB
        self.version = 0
        self.last_loss = float("nan")

    @property
    def labels(self) -> int:
        return len(self.buffer)

    def purify(self) -> np.ndarray:
        """Indices of B_PB = {(s, a, f) in B_HF : F-hat(s, a) = f and c > eps_pb}."""
        if not self.config.purified_buffer or not len(self.buffer):
            return np.zeros(0, np.int64)
        with torch.no_grad():
            ev = self.net(torch.from_numpy(self.buffer.obs))[torch.arange(len(self.buffer)),
                                                              torch.from_numpy(self.buffer.actions)]
        predicted = (edl.p_good(ev) > 0.5).numpy().astype(np.int64)
        conf = edl.confidence(ev).numpy()
        return np.flatnonzero(purified(predicted == self.buffer.labels, conf, self.config.eps_pb))

    def add_label(self, obs, action: int, label: int, state_id: int) -> float:
        """One iteration of Algorithm 1's inner loop after a label; returns the last loss."""
        self.purified = self.purify()
        self.buffer.add(obs, action, label, state_id)
        self.last_loss = self.update()
        self.version += 1
        return self.last_loss

    def update(self) -> float:
        cfg, n = self.config, len(self.buffer)
        lam = edl.annealing(n, cfg.anneal_labels)
        loss = torch.tensor(float("nan"))
        for u in range(cfg.updates_per_label):
            rng = keyed_rng(self.seed, "hf_batch", n, u)
            batch = rng.integers(n, size=min(cfg.batch_size, n))
            if len(self.purified):
                batch = np.concatenate([batch, rng.choice(self.purified, size=min(cfg.batch_size, len(self.purified)))])
            evidence = self.net(torch.from_numpy(self.buffer.obs[batch]))
            loss = edl.edl_loss(evidence, torch.from_numpy(self.buffer.actions[batch]),
                                torch.from_numpy(self.buffer.labels[batch]), lam)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        return float(loss.detach())

    def label_accuracy(self) -> float:
        """Fraction of B_HF whose label matches the ground truth: the feedback's accuracy C as this
        run's oracle or decoder gave it (NaN when empty or unknown)."""
        return self._accuracy(np.arange(len(self.buffer)))

    def purified_accuracy(self) -> float:
        """Fraction of B_PB whose label matches the ground truth (NaN when empty or unknown)."""
        return self._accuracy(self.purified)

    def _accuracy(self, idx: np.ndarray) -> float:
        if self.truth is None or not len(idx):
            return float("nan")
        truth = self.truth[self.buffer.state_ids[idx], self.buffer.actions[idx]]
        return float(np.mean(truth == self.buffer.labels[idx].astype(bool)))

    def weights(self) -> tuple:
        return flatten(self.net)

    def checkpoint(self) -> dict:
        """Tensors and plain numbers only, so that it loads with torch.load(weights_only=True)."""
        b = self.buffer
        return {"net": self.net.state_dict(), "optimizer": self.optimizer.state_dict(), "version": self.version,
                "buffer_obs": torch.from_numpy(b.obs.copy()), "buffer_actions": torch.from_numpy(b.actions.copy()),
                "buffer_labels": torch.from_numpy(b.labels.copy()), "buffer_state_ids": torch.from_numpy(b.state_ids.copy()),
                "purified": torch.from_numpy(self.purified)}

    def restore(self, checkpoint: dict) -> None:
        """Continue from checkpoint() (nets.load_checkpoint reads the file)."""
        with restoring("the HF learner"):
            self.net.load_state_dict(checkpoint["net"])
            self.optimizer.load_state_dict(checkpoint["optimizer"])
            self.version = int(checkpoint["version"])
            for obs, action, label, state_id in zip(checkpoint["buffer_obs"].numpy(),
                                                    checkpoint["buffer_actions"].tolist(),
                                                    checkpoint["buffer_labels"].tolist(),
                                                    checkpoint["buffer_state_ids"].tolist()):
                self.buffer.add(obs, action, label, state_id)
            self.purified = checkpoint["purified"].numpy()
