"""F-hat, the Evidential Deep Learning feedback model of the paper (core: no rclpy).

For a state s, F-hat outputs evidence e_ig, e_ib >= 0 that action a_i is good / bad;
alpha_i = e_i + 1 parameterises a Dirichlet (a Beta) over [p_ig, p_ib] (paper eq. 2).
"""
import torch
from torch import nn

GOOD, BAD = 0, 1  # index of the evidence columns


class FeedbackNet(nn.Module):
    """One hidden layer of 32 units (paper). Evidence = softplus of the outputs: Sensoy et al.
    also use ReLU, but a ReLU output that goes negative never gets a gradient again, and that
    (state, action) could then never be learned from feedback."""

    def __init__(self, obs_low, obs_high, n_actions: int = 6, hidden: int = 32):
        super().__init__()
        low, high = torch.as_tensor(obs_low, dtype=torch.float32), torch.as_tensor(obs_high, dtype=torch.float32)
        # inputs scaled to [-1, 1] by the task's observation bounds (constants, sent with the weights)
        self.register_buffer("obs_center", (high + low) / 2)
        self.register_buffer("obs_scale", torch.clamp((high - low) / 2, min=1e-6))
        self.n_actions = n_actions
        self.body = nn.Sequential(nn.Linear(len(low), hidden), nn.ReLU(), nn.Linear(hidden, 2 * n_actions))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Evidence, shape (batch, n_actions, 2) with columns [good, bad]."""
        x = (obs - self.obs_center) / self.obs_scale
        return nn.functional.softplus(self.body(x)).view(-1, self.n_actions, 2)


def alpha(evidence: torch.Tensor) -> torch.Tensor:
    return evidence + 1.0


def p_good(evidence: torch.Tensor) -> torch.Tensor:
    """Mean of the Dirichlet: alpha_g / (alpha_g + alpha_b)."""
    a = alpha(evidence)
    return a[..., GOOD] / a.sum(-1)


def confidence(evidence: torch.Tensor) -> torch.Tensor:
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


def annealing(labels_seen: int, anneal_labels: int) -> float:
    """lambda rises linearly from 0 to 1 over the first `anneal_labels` labels."""
    return min(1.0, labels_seen / anneal_labels) if anneal_labels > 0 else 1.0


def behaviour_probs(good: torch.Tensor, temperature: float) -> torch.Tensor:
    """pi_HF(.|s) for acting: softmax(p_good / temperature); its argmax is eq. 1's pi_HF(s)."""
    return torch.softmax(good / temperature, dim=-1)
