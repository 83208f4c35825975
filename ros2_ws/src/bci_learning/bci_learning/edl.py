"""F-hat, the Evidential Deep Learning feedback model of the paper, and its loss (core: no rclpy).

How its evidence reads (alpha, p_good, confidence: eqs. 1-3) is evidence.py, which the acting
nodes use without torch; policies.py runs this network's forward pass in numpy.
"""
import torch
from torch import nn

from .evidence import BAD, GOOD, alpha, confidence, p_good
from .nets import register_input_scaling, scale_input


class FeedbackNet(nn.Module):
    """One hidden layer of 32 units (paper). Evidence = softplus of the outputs: Sensoy et al.
    also use ReLU, but a ReLU output that goes negative never gets a gradient again, and that
    (state, action) could then never be learned from feedback."""

    def __init__(self, obs_low, obs_high, n_actions: int = 6, hidden: int = 32):
        super().__init__()
        register_input_scaling(self, obs_low, obs_high)
        self.n_actions = n_actions
        self.body = nn.Sequential(nn.Linear(len(obs_low), hidden), nn.ReLU(), nn.Linear(hidden, 2 * n_actions))
        # an untrained F-hat must know nothing: softplus(-3) ~ 0.05 evidence, c ~ 0.05 (with a zero
        # bias softplus gives ln 2 per output and c ~ 0.4 before any label, above typical eps_AQ)
        nn.init.constant_(self.body[2].bias, -3.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Evidence, shape (batch, n_actions, 2) with columns [good, bad]."""
        return nn.functional.softplus(self.body(scale_input(self, obs))).view(-1, self.n_actions, 2)


def expected_cross_entropy(a: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """First term of eq. 4: E_Dir[-log p_y] = digamma(S) - digamma(alpha_y)."""
    return torch.digamma(a.sum(-1)) - torch.digamma(a.gather(-1, target[:, None]).squeeze(-1))


def kl_to_uniform(a: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """KL(Dir(alpha~) || Dir(1, 1)) with the labelled class's evidence removed (Sensoy et al.)."""
    y = nn.functional.one_hot(target, a.shape[-1]).to(a.dtype)
    a_tilde = (a - 1.0) * (1.0 - y) + 1.0
    s = a_tilde.sum(-1)
    k = torch.tensor(float(a.shape[-1]))
    return (torch.lgamma(s) - torch.lgamma(a_tilde).sum(-1) - torch.lgamma(k)
            + ((a_tilde - 1.0) * (torch.digamma(a_tilde) - torch.digamma(s)[:, None])).sum(-1))


def edl_loss(evidence: torch.Tensor, actions: torch.Tensor, labels: torch.Tensor, lam: float) -> torch.Tensor:
    """Eq. 4 on the queried action's output only; labels 1 = good, 0 = bad."""
    a = alpha(evidence[torch.arange(len(actions)), actions])
    target = torch.where(labels == 1, GOOD, BAD)
    return (expected_cross_entropy(a, target) + lam * kl_to_uniform(a, target)).mean()


def noisy_label_optimum(accuracy: float, lam: float = 1.0) -> tuple:
    """(p_good, c) of the evidence that minimises the expectation of eq. 4 for one (s, a) whose
    labels say "good" with probability `accuracy`: where F-hat has many mixed labels, it can be
    no surer than this. The KL term holds c down: at lam = 1, c < 0.35 for accuracy 0.7 or 0.3."""
    if not (0.0 < accuracy < 1.0 and lam > 0.0):
        raise ValueError(f"need 0 < accuracy < 1 and lam > 0 (else the evidence grows without bound), "
                         f"got {accuracy}, {lam}")
    log_evidence = torch.zeros(1, 1, 2, dtype=torch.float64, requires_grad=True)
    action, good, bad = torch.zeros(1, dtype=torch.long), torch.ones(1, dtype=torch.long), torch.zeros(1, dtype=torch.long)

    def expected_loss():
        evidence = log_evidence.exp()
        return accuracy * edl_loss(evidence, action, good, lam) + (1 - accuracy) * edl_loss(evidence, action, bad, lam)

    optimizer = torch.optim.LBFGS([log_evidence], max_iter=500, tolerance_grad=1e-12, tolerance_change=1e-15,
                                  line_search_fn="strong_wolfe")

    def closure():
        optimizer.zero_grad()
        loss = expected_loss()
        loss.backward()
        return loss

    optimizer.step(closure)
    evidence = log_evidence.detach().exp()[0, 0]
    return float(p_good(evidence)), float(confidence(evidence))


def annealing(labels_seen: int, anneal_labels: int) -> float:
    """lambda rises linearly from 0 to 1 over the first `anneal_labels` labels."""
    return min(1.0, labels_seen / anneal_labels) if anneal_labels > 0 else 1.0
