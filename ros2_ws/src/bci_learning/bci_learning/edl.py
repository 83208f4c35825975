"""F-hat, the Evidential Deep Learning feedback model of the paper (core: no rclpy).

alpha, p_good and confidence work on torch tensors and numpy arrays alike.

For a state s, F-hat outputs evidence e_ig, e_ib >= 0 that action a_i is good / bad;
alpha_i = e_i + 1 parameterises a Dirichlet (a Beta) over [p_ig, p_ib] (paper eq. 2).
"""
import numpy as np
import torch
from torch import nn

from .weights import register_input_scaling, scale_input, scaled_input_numpy

GOOD, BAD = 0, 1  # index of the evidence columns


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


def evidence_numpy(params: dict, obs: np.ndarray) -> np.ndarray:
    """FeedbackNet.forward in numpy from its state_dict, for the actors' hot path (a torch
    call costs ~0.3 ms a step); tests/test_edl.py checks that both give the same evidence."""
    x = scaled_input_numpy(params, obs)
    hidden = np.maximum(x @ params["body.0.weight"].T + params["body.0.bias"], 0.0)
    out = hidden @ params["body.2.weight"].T + params["body.2.bias"]
    return np.logaddexp(0.0, out).reshape(len(x), -1, 2)  # softplus


def alpha(evidence):
    return evidence + 1.0


def p_good(evidence):
    """Mean of the Dirichlet: alpha_g / (alpha_g + alpha_b)."""
    a = alpha(evidence)
    return a[..., GOOD] / a.sum(-1)


def confidence(evidence):
    """c_i = (e_ig + e_ib) / (e_ig + e_ib + 2), paper eq. 3."""
    total = evidence.sum(-1)
    return total / (total + 2.0)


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


def behaviour_probs(good: np.ndarray, temperature: float) -> np.ndarray:
    """pi_HF(.|s) for acting: softmax(p_good / temperature); its argmax is eq. 1's pi_HF(s)."""
    z = np.asarray(good, np.float64) / temperature
    z = np.exp(z - z.max(-1, keepdims=True))
    return z / z.sum(-1, keepdims=True)
