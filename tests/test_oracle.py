import numpy as np
import pytest
from bci_eeg.oracle import NoisyOracle, bits_per_label


@pytest.mark.parametrize("accuracy", [0.6, 0.7, 1.0])
def test_oracle_is_right_at_its_accuracy(reaching_env, accuracy):
    oracle = NoisyOracle(reaching_env.table.optimal, accuracy, seed=1)
    rng = np.random.default_rng(0)
    free = np.flatnonzero(reaching_env.table.dist < 10**6)
    states, actions = rng.choice(free, 4000), rng.integers(0, 6, 4000)
    right = [oracle.judge(q, s, a).label == reaching_env.table.optimal[s, a]
             for q, (s, a) in enumerate(zip(states, actions))]
    assert np.mean(right) == pytest.approx(accuracy, abs=0.025)


def test_oracle_is_deterministic_per_query(reaching_env):
    a = NoisyOracle(reaching_env.table.optimal, 0.6, seed=5)
    b = NoisyOracle(reaching_env.table.optimal, 0.6, seed=5)
    s = int(reaching_env.starts[0])
    assert [a.judge(q, s, 2) for q in range(50)] == [b.judge(q, s, 2) for q in reversed(range(50))][::-1]
    c = NoisyOracle(reaching_env.table.optimal, 0.6, seed=6)
    assert [a.judge(q, s, 2).label for q in range(50)] != [c.judge(q, s, 2).label for q in range(50)]


def test_oracle_refuses_bad_queries(reaching_env):
    oracle = NoisyOracle(reaching_env.table.optimal, 0.7, seed=0)
    with pytest.raises(ValueError, match="state_id"):
        oracle.judge(0, 10**7, 0)
    with pytest.raises(ValueError, match="action"):
        oracle.judge(0, 0, 6)
    with pytest.raises(ValueError, match="accuracy"):
        NoisyOracle(reaching_env.table.optimal, 1.5, seed=0)


def test_bits_per_label_is_the_binary_symmetric_channel_capacity():
    assert bits_per_label(1.0) == bits_per_label(0.0) == 1.0  # always right (or always flipped): 1 bit
    assert bits_per_label(0.5) == pytest.approx(0.0)         # a coin tells nothing
    h = -(0.7 * np.log2(0.7) + 0.3 * np.log2(0.3))            # H2(0.7) by hand: 0.8813 bits
    assert bits_per_label(0.7) == pytest.approx(1 - h) == pytest.approx(0.1187, abs=1e-4)
    assert bits_per_label(0.6) == pytest.approx(0.0290, abs=1e-4)
    with pytest.raises(ValueError, match="accuracy"):
        bits_per_label(1.2)
