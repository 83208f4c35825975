"""Stage 3's hyperparameters in one dataclass (torch-free: the RL actors take their defaults
from it without importing torch). The algorithm that uses them is ppo.py."""
from dataclasses import dataclass

from .finite import require_finite


@dataclass(frozen=True)
class PPOConfig:
    hidden: int = 32                 # pi_RL and V have pi_HF's architecture (paper)
    learning_rate: float = 1e-3      # SB3's 3e-4 imitated pi_HF's successes too slowly (docs/RESULTS.md)
    rollout_steps: int = 512         # steps per PPO update, over all actors
    gamma: float = 0.99
    gae_lambda: float = 0.95
    update_epochs: int = 4
    minibatches: int = 4
    clip_coef: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    total_steps: int = 100_000       # t_RL
    guided_fraction: float = 0.2     # pi_HF acts for the first 20% of t_RL (Algorithm 1)
    sil_updates: int = 32            # imitation minibatches per PPO update: in the guided 20% they are the
                                     # only updates (PPO trains on pi_RL's steps); 4 at lr 3e-4 left pi_RL
                                     # at SPL 0.056 after 227 guided goals, 32 at 1e-3 reached 0.778 (RESULTS.md)
    sil_batch: int = 128
    sil_coef: float = 1.0            # weight of L^imit beside L^PPO
    sil_capacity: int = 100_000      # (s, a, R) triples kept in B_RL, oldest dropped first
    max_staleness: int = 4           # pi_RL steps from weights older than this many versions stay out of
                                     # PPO's batch (B_RL still gets them: PPOLearner.add)

    def validate(self) -> None:
        require_finite(self)
        if self.rollout_steps < self.minibatches:
            raise ValueError(f"rollout_steps ({self.rollout_steps}) must be >= minibatches ({self.minibatches})")
        if not 0.0 <= self.guided_fraction <= 1.0:
            raise ValueError(f"guided_fraction must be in [0, 1], got {self.guided_fraction}")
        if min(self.total_steps, self.hidden, self.update_epochs, self.minibatches, self.sil_batch,
               self.sil_capacity) <= 0:
            raise ValueError("total_steps, hidden, update_epochs, minibatches, sil_batch and sil_capacity "
                             "must be positive")
        if self.learning_rate <= 0 or self.clip_coef <= 0 or min(self.sil_updates, self.max_staleness) < 0:
            raise ValueError("learning_rate and clip_coef must be > 0, sil_updates and max_staleness >= 0")
        if not (0.0 <= self.gamma <= 1.0 and 0.0 <= self.gae_lambda <= 1.0):
            raise ValueError(f"gamma and gae_lambda must be in [0, 1], got {self.gamma} and {self.gae_lambda}")

    def guided(self, step: int) -> bool:
        """Algorithm 1: pi_HF is the behaviour policy while t <= 0.2 t_RL."""
        return step < self.guided_fraction * self.total_steps
