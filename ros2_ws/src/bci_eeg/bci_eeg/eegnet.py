"""EEGNet-style ErrP classifier g(x; theta_EEG) in torch, and its offline training (core).

Architecture of Lawhern et al. 2018 (F1=8, D=2, F2=16, temporal kernel of 32 samples as in
their ERP example, dropout 0.25, max-norm 1 on the spatial filters and 0.25 on the classifier),
on epochs of (channels x times) at 128 Hz; the input is in volts and scaled to microvolts
inside. Trained with the cross-entropy L_EEG of Algorithm 1, classes weighted by their
frequency (a random policy makes more bad actions than good ones).
"""
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

ERROR = 1  # class index of "the action was bad" (an ErrP); 0 = correct


@dataclass(frozen=True)
class EEGNetConfig:
    f1: int = 8
    d: int = 2
    f2: int = 16
    kernel: int = 32               # the ERP example of Lawhern et al. (64, half of 128 Hz, trains ~1.4x slower)
    dropout: float = 0.25
    epochs: int = 100
    batch_size: int = 32           # Lawhern et al. use 16; 32 trains ~1.2x faster, same accuracy here
    lr: float = 3e-3               # Adam; 1e-3 needs ~3x the epochs on 600 trials
    patience: int = 20             # epochs without a better validation loss before stopping ...
    min_epochs: int = 40           # ... once this many have run (the first ones are noisy)
    validation: float = 0.2        # share of the training epochs held out for early stopping

    def to_dict(self) -> dict:
        return asdict(self)


def same_padding(kernel: int) -> nn.ZeroPad2d:
    """Zero padding in time that keeps the length through a (1 x kernel) convolution."""
    return nn.ZeroPad2d(((kernel - 1) // 2, kernel // 2, 0, 0))


class EEGNet(nn.Module):
    def __init__(self, n_channels: int, n_times: int, config: EEGNetConfig = EEGNetConfig()):
        super().__init__()
        c = config
        self.temporal = nn.Sequential(same_padding(c.kernel), nn.Conv2d(1, c.f1, (1, c.kernel), bias=False),
                                      nn.BatchNorm2d(c.f1))
        self.spatial = nn.Conv2d(c.f1, c.f1 * c.d, (n_channels, 1), groups=c.f1, bias=False)
        self.block1 = nn.Sequential(nn.BatchNorm2d(c.f1 * c.d), nn.ELU(), nn.AvgPool2d((1, 4)), nn.Dropout(c.dropout))
        self.separable = nn.Sequential(
            same_padding(16), nn.Conv2d(c.f1 * c.d, c.f1 * c.d, (1, 16), groups=c.f1 * c.d, bias=False),
            nn.Conv2d(c.f1 * c.d, c.f2, 1, bias=False), nn.BatchNorm2d(c.f2), nn.ELU(),
            nn.AvgPool2d((1, 8)), nn.Dropout(c.dropout))
        self.classifier = nn.Linear(c.f2 * (n_times // 4 // 8), 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (batch, channels, times) in volts -> logits (batch, 2)."""
        h = self.temporal(x[:, None] * 1e6)
        h = self.separable(self.block1(self.spatial(h)))
        return self.classifier(h.flatten(1))

    def apply_max_norm(self) -> None:
        with torch.no_grad():
            self.spatial.weight.data = torch.renorm(self.spatial.weight.data, 2, 0, 1.0)
            self.classifier.weight.data = torch.renorm(self.classifier.weight.data, 2, 0, 0.25)


def _fit(model: EEGNet, X: np.ndarray, y: np.ndarray, config: EEGNetConfig, rng, train, val) -> dict | None:
    """Adam on class-weighted cross-entropy; returns the state of the best validation loss."""
    counts = np.bincount(y[train], minlength=2).astype(np.float32)
    weight = torch.as_tensor(counts.sum() / np.maximum(counts, 1) / 2)
    loss_fn = nn.CrossEntropyLoss(weight=weight)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    Xt, yt = torch.as_tensor(X), torch.as_tensor(y)
    best, best_state, waited = np.inf, None, 0
    for epoch in range(config.epochs):
        model.train()
        shuffled = rng.permutation(train)
        for start in range(0, len(train), config.batch_size):
            idx = torch.as_tensor(shuffled[start:start + config.batch_size])
            if len(idx) < 2:
                continue  # BatchNorm needs two samples
            optimizer.zero_grad()
            loss_fn(model(Xt[idx]), yt[idx]).backward()
            optimizer.step()
            model.apply_max_norm()
        if not len(val):
            continue
        model.eval()
        with torch.no_grad():
            val_loss = float(loss_fn(model(Xt[val]), yt[val]))
        if val_loss < best - 1e-4:
            best, best_state, waited = val_loss, {k: v.clone() for k, v in model.state_dict().items()}, 0
        else:
            waited += 1
            if waited >= config.patience and epoch + 1 >= config.min_epochs:
                break
    return best_state


def train_eegnet(X: np.ndarray, y: np.ndarray, config: EEGNetConfig = EEGNetConfig(), seed: int = 0) -> EEGNet:
    """Fit on (n, channels, times) epochs with labels 1 = error; early stopping on a held-out share."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(y))
    n_val = max(1, int(round(config.validation * len(y)))) if config.validation > 0 else 0
    val, train = order[:n_val], order[n_val:]
    with torch.random.fork_rng():  # initial weights and dropout from `seed` alone: the same fit in any process
        torch.manual_seed(seed)
        model = EEGNet(X.shape[1], X.shape[2], config)
        best_state = _fit(model, X, y, config, rng, train, val)
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    return model


def predict_error_probability(model: EEGNet, X: np.ndarray) -> np.ndarray:
    """P(error) for each epoch."""
    model.eval()
    with torch.no_grad():
        return torch.softmax(model(torch.as_tensor(X, dtype=torch.float32)), -1)[:, ERROR].numpy()
