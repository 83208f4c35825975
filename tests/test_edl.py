import math

import numpy as np
import pytest
import torch
from bci_learning import edl
from bci_learning.hf_learning import HFConfig, HFLearner, make_net
from bci_learning.nets import flatten, layout_of
from bci_learning.policies import HFPolicy, feedback_net_layout
from bci_learning.weights import WeightsLayoutError, message_fields, unflatten

LOW, HIGH = np.zeros(9), np.ones(9)


def test_loss_matches_hand_computed_values():
    evidence = torch.tensor([[[1.0, 0.0]]])           # one action: e_good = 1, e_bad = 0 -> alpha = (2, 1)
    action = torch.tensor([0])
    # good label: E[-log p_g] = digamma(3) - digamma(2) = 1/2; alpha~ = (1, 1) so the KL term is 0
    assert float(edl.edl_loss(evidence, action, torch.tensor([1]), lam=1.0)) == pytest.approx(0.5)
    # bad label: digamma(3) - digamma(1) = 3/2; KL(Dir(2, 1) || Dir(1, 1)) = ln 2 - 1/2
    assert float(edl.edl_loss(evidence, action, torch.tensor([0]), lam=1.0)) == pytest.approx(1.5 + math.log(2) - 0.5)
    assert float(edl.edl_loss(evidence, action, torch.tensor([0]), lam=0.0)) == pytest.approx(1.5)


def test_loss_trains_only_the_queried_action():
    evidence = torch.tensor([[[1.0, 0.0], [5.0, 5.0]]], requires_grad=True)
    edl.edl_loss(evidence, torch.tensor([0]), torch.tensor([1]), lam=1.0).backward()
    assert torch.all(evidence.grad[0, 1] == 0) and torch.any(evidence.grad[0, 0] != 0)


def test_confidence_and_p_good():
    ev = torch.tensor([[0.0, 0.0], [1.0, 0.0], [6.0, 2.0]])
    assert edl.confidence(ev).tolist() == pytest.approx([0.0, 1 / 3, 0.8])   # eq. 3
    assert edl.p_good(ev).tolist() == pytest.approx([0.5, 2 / 3, 0.7])


def test_mixed_labels_cap_the_confidence_the_kl_term_allows():
    from scipy.special import digamma

    def expected_loss(a_g, a_b, accuracy, lam):  # eq. 4 in closed form; KL(Beta(a, 1) || Beta(1, 1)) = ln a - (a-1)/a
        kl = lambda a: math.log(a) - (a - 1) / a  # noqa: E731
        s = a_g + a_b
        return (accuracy * (digamma(s) - digamma(a_g) + lam * kl(a_b))
                + (1 - accuracy) * (digamma(s) - digamma(a_b) + lam * kl(a_g)))

    for accuracy, lam in ((0.7, 1.0), (0.6, 1.0), (0.7, 0.1)):
        p, c = edl.noisy_label_optimum(accuracy, lam)
        total = 2 * c / (1 - c) + 2                  # alpha_g + alpha_b, from c = E / (E + 2)
        a_g, a_b = p * total, (1 - p) * total
        best = expected_loss(a_g, a_b, accuracy, lam)
        for d_g, d_b in ((1.01, 1), (0.99, 1), (1, 1.01), (1, 0.99)):
            assert expected_loss(a_g * d_g, a_b * d_b, accuracy, lam) > best
    assert edl.noisy_label_optimum(0.7)[1] == pytest.approx(0.343, abs=1e-3)
    assert edl.noisy_label_optimum(0.6)[1] == pytest.approx(0.273, abs=1e-3)
    assert edl.noisy_label_optimum(0.3) == pytest.approx((1 - edl.noisy_label_optimum(0.7)[0],
                                                          edl.noisy_label_optimum(0.7)[1]), abs=1e-6)
    assert edl.noisy_label_optimum(0.9)[1] > edl.noisy_label_optimum(0.7)[1]
    assert edl.noisy_label_optimum(0.7, 0.1)[1] > edl.noisy_label_optimum(0.7, 1.0)[1]
    with pytest.raises(ValueError):
        edl.noisy_label_optimum(1.0)


def test_annealing_rises_from_zero_to_one():
    assert [edl.annealing(n, 100) for n in (0, 50, 100, 500)] == [0.0, 0.5, 1.0, 1.0]


def test_purified_buffer_keeps_only_confident_agreeing_labels():
    learner = HFLearner(HFConfig(eps_pb=0.5, updates_per_label=10, lr=1e-2), LOW, HIGH, 6, seed=0)
    obs = np.full(9, 0.5, np.float32)
    for i in range(60):  # the same (s, a) labelled good 60 times makes F-hat confident that it is good
        learner.add_label(obs, 2, 1, state_id=0)
    learner.buffer.add(obs, 2, 0, state_id=0)  # a contradicting label must stay out of B_PB
    purified = learner.purify()
    assert len(purified) == 60 and 60 not in purified
    with torch.no_grad():
        assert float(edl.confidence(learner.net(torch.from_numpy(obs[None]))[0, 2])) > 0.5
    off = HFLearner(HFConfig(purified_buffer=False), LOW, HIGH, 6, seed=0)
    off.buffer.add(obs, 2, 1, 0)
    assert len(off.purify()) == 0


def test_label_and_purified_accuracy_use_the_ground_truth():
    truth = np.zeros((1, 6), bool)
    truth[0, 2] = True
    learner = HFLearner(HFConfig(updates_per_label=1), LOW, HIGH, 6, seed=0, truth=truth)
    assert np.isnan(learner.label_accuracy()) and np.isnan(learner.purified_accuracy())
    for action, label in ((2, 1), (3, 1), (4, 0), (2, 0)):  # right, wrong, right, wrong
        learner.buffer.add(np.zeros(9), action, label, 0)
    learner.purified = np.array([0, 1, 2])
    assert learner.label_accuracy() == 0.5 and learner.purified_accuracy() == 2 / 3
    assert np.isnan(HFLearner(HFConfig(), LOW, HIGH, 6, seed=0).label_accuracy())  # no truth: unknown


def test_learning_is_deterministic_per_seed():
    runs = []
    for _ in range(2):
        learner = HFLearner(HFConfig(), LOW, HIGH, 6, seed=4)
        rng = np.random.default_rng(0)
        for i in range(20):
            learner.add_label(rng.random(9), int(rng.integers(6)), int(rng.integers(2)), 0)
        runs.append(learner.weights()[2])
    assert np.array_equal(runs[0], runs[1])


def hf_policy(seed: int) -> HFPolicy:
    """pi_HF as the actor holds it once the learner's version 0 has arrived."""
    policy = HFPolicy(len(LOW), 6)
    policy.load(0, *message_fields(flatten(make_net(LOW, HIGH, 6, 32, seed))))
    return policy


def test_weights_round_trip_and_bad_layouts_change_nothing():
    learner = HFLearner(HFConfig(), LOW, HIGH, 6, seed=1)
    names, ndims, flat_shapes, data = message_fields(flatten(learner.net))
    policy = hf_policy(seed=2)
    before = {k: v.copy() for k, v in policy.params.items()}
    for bad in ((names[::-1], ndims, flat_shapes, data), (names, ndims, flat_shapes, data[:-1]),
                (names, ndims, [1] * len(flat_shapes), data), (names, ndims, flat_shapes, data * np.nan)):
        with pytest.raises(WeightsLayoutError):
            policy.load(7, *bad)
        assert all(np.array_equal(policy.params[k], v) for k, v in before.items()) and policy.version == 0
    policy.load(7, names, ndims, flat_shapes, data)
    assert np.array_equal(np.concatenate([v.ravel() for v in policy.params.values()]), data) and policy.version == 7


def test_numpy_inference_equals_the_torch_forward():
    learner = HFLearner(HFConfig(), LOW, HIGH, 6, seed=3)
    assert feedback_net_layout(9, 6, 32) == layout_of(learner.net)  # what the actors check a message against
    rng = np.random.default_rng(0)
    for _ in range(30):
        learner.add_label(rng.random(9), int(rng.integers(6)), int(rng.integers(2)), 0)
    policy = HFPolicy(len(LOW), 6)
    policy.load(1, *message_fields(flatten(learner.net)))
    obs = rng.random((50, 9)).astype(np.float32) * 3 - 1
    with torch.no_grad():
        expected = learner.net(torch.from_numpy(obs)).numpy()
    assert np.allclose(policy.evidence(obs), expected, atol=1e-5)


def test_a_policy_without_weights_says_so():
    policy = HFPolicy(len(LOW), 6)
    assert not policy.ready and policy.version == -1
    with pytest.raises(RuntimeError, match="hf policy has no weights yet"):
        policy.act(np.zeros(9, np.float32), 0, 0, 0)


def test_policy_confidence_is_that_of_the_chosen_action():
    policy = hf_policy(seed=0)
    obs = np.full(9, 0.3, np.float32)
    action, conf, probs = policy.act(obs, seed=0, episode=0, step=0)
    ev = policy.evidence(obs)[0]
    assert conf == pytest.approx(float(edl.confidence(ev)[action]))
    assert probs.sum() == pytest.approx(1.0)
    assert policy.greedy(obs[None])[0] == int(edl.p_good(ev).argmax())
    assert policy.act(obs, 0, 0, 0) == (action, conf, pytest.approx(probs))


def test_config_is_validated():
    with pytest.raises(ValueError, match="eps_pb"):
        HFConfig(eps_pb=1.0).validate()
    with pytest.raises(WeightsLayoutError, match="4 values for 6"):
        unflatten({"weight": (2, 3)}, ["weight"], [2], [2, 3], [0.0] * 4)
