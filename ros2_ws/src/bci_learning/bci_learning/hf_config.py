"""Stage 2's hyperparameters in one dataclass (torch-free: the launcher validates a run's
configuration without importing torch). The algorithm that uses them is hf_learning.py."""
from dataclasses import dataclass

from .finite import require_finite


@dataclass(frozen=True)
class HFConfig:
    hidden: int = 32                 # paper: one hidden layer of 32 units
    lr: float = 1e-3                 # Adam, as in Sensoy et al.
    weight_decay: float = 0.0        # L2 on F-hat's weights: limits evidence far from the labels
    batch_size: int = 32             # from B_HF, and as many again from B_PB
    updates_per_label: int = 10
    eps_pb: float = 0.4              # purified-buffer confidence threshold (experiment.py grid)
    purified_buffer: bool = True     # False: the "no PB" ablation
    anneal_labels: int = 100         # lambda of eq. 4 rises 0 -> 1 over this many labels
    temperature: float = 0.1         # behaviour policy softmax(p_good / T)
    label_budget: int = 300          # K

    def validate(self) -> None:
        require_finite(self)
        if not 0.0 <= self.eps_pb < 1.0:
            raise ValueError(f"eps_pb must be in [0, 1), got {self.eps_pb}")
        if self.temperature <= 0 or self.lr <= 0:
            raise ValueError("temperature and lr must be > 0")
        if min(self.hidden, self.batch_size, self.updates_per_label) < 1 or self.label_budget < 0:
            raise ValueError("hidden, batch_size and updates_per_label must be >= 1, label_budget >= 0")
        if self.weight_decay < 0 or self.anneal_labels < 0:
            raise ValueError("weight_decay and anneal_labels must be >= 0")
