"""Reading F-hat's evidence as the paper does (eqs. 1-3), for numpy arrays and torch tensors
alike (core; no torch import, so the acting nodes use it without torch).

For a state s, F-hat outputs evidence e_ig, e_ib >= 0 that action a_i is good / bad;
alpha_i = e_i + 1 parameterises a Dirichlet (a Beta) over [p_ig, p_ib] (paper eq. 2).
"""
import numpy as np

GOOD, BAD = 0, 1  # index of the evidence columns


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


def behaviour_probs(good: np.ndarray, temperature: float) -> np.ndarray:
    """pi_HF(.|s) for acting: softmax(p_good / temperature); its argmax is eq. 1's pi_HF(s)."""
    z = np.asarray(good, np.float64) / temperature
    z = np.exp(z - z.max(-1, keepdims=True))
    return z / z.sum(-1, keepdims=True)
