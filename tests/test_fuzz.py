"""Fuzzing the cores behind every node's message handling (hypothesis): malformed, extreme
and NaN-laden input is refused with the core's own error, counted under a name the node
publishes, and never reaches a buffer or a policy."""
import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bci_learning import gating
from bci_learning.hf_learning import HFConfig, HFLearner, RejectedFeedback, check_feedback, make_net
from bci_learning.nets import flatten
from bci_learning.policies import HFPolicy
from bci_learning.ppo import PPOConfig, PPOLearner
from bci_learning.rollouts import Segment, SegmentError
from bci_learning.weights import WeightsLayoutError, message_fields

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32)
OBS_LOW, OBS_HIGH = np.zeros(9, np.float32), np.ones(9, np.float32)
ARBITER_COUNTERS = {"bad_state", "bad_proposal", "stale_proposal", "unknown_query", "bad_feedback", "unknown_onset"}


def mostly(valid, invalid):
    """Valid values three times out of four, so that sequences get deep into the state machines."""
    return st.integers(0, 3).flatmap(lambda k: invalid if k == 0 else valid)


observations = st.integers(0, 3).flatmap(lambda k: [
    st.lists(st.one_of(ANY_FLOAT, st.floats(-1, 1)), min_size=9, max_size=9),   # NaN, inf
    st.lists(st.floats(-1, 1), min_size=0, max_size=11),                        # any length
    st.lists(st.floats(-1, 1), min_size=9, max_size=9),
    st.lists(st.floats(-1, 1), min_size=9, max_size=9)][k])
# one round: the sim's state, the actor's proposal (mostly for that state), the sim's motion
# onset, feedback for the last query, the learner's report and a clock tick, each possibly broken
rounds = st.lists(st.tuples(
    observations, mostly(st.just(False), st.just(True)),                     # state: observation, done
    mostly(st.just(0), st.integers(-1, 2)),                                  # proposal: step offset
    mostly(st.integers(0, 5), st.integers(-2, 8)), mostly(st.floats(0, 1), ANY_FLOAT),
    mostly(st.lists(st.floats(0, 1), min_size=6, max_size=6), st.lists(ANY_FLOAT, max_size=8)),
    mostly(st.just(0), st.integers(-2, 2)), mostly(st.floats(0, 0.1), ANY_FLOAT),  # onset: step offset, delay
    mostly(st.just(0), st.integers(-2, 2)),                                  # feedback: query id offset
    mostly(st.integers(0, 1), st.integers(-3, 3)), mostly(st.floats(0, 1), ANY_FLOAT),
    st.booleans(), st.floats(0, 5)), min_size=1, max_size=25)               # learner done, tick


@FUZZ
@given(rounds=rounds, wait=st.booleans(), active=st.booleans(), onsets=st.booleans())
def test_arbiter_refuses_bad_input_by_name_and_only_releases_valid_actions(rounds, wait, active, onsets):
    gate = gating.Arbiter(gating.GateConfig(wait_for_learner=wait, active_query=active, wait_for_onset=onsets))
    asks, now = set(), 0.0
    for step, (obs, done, offset, action, conf, probs, o_offset, o_delay, q_offset, label, prob, finished,
               dt) in enumerate(rounds):
        now += dt
        calls = [lambda: gate.on_state(0, step, step % 7, obs, done, now),
                 lambda: gate.on_proposal(gating.Proposal(0, step + offset, action, conf, tuple(probs), "hf",
                                                          gate.required_version), now),
                 lambda: gate.on_onset(0, step + o_offset, now + o_delay, "screen", now),
                 lambda: gate.on_feedback(gate.queries - 1 + q_offset, label, prob, "oracle", now),
                 lambda: gate.on_learner(gate.labels, gate.required_version + 1, finished and step > 20, now),
                 lambda: gate.on_tick(now)]
        for call in calls:
            try:
                effects = call()
            except gating.Rejected as err:
                assert err.counter in ARBITER_COUNTERS
                continue
            for e in effects:
                if isinstance(e, gating.Release):
                    assert 0 <= e.proposal.action < 6 and 0.0 <= e.proposal.confidence <= 1.0
                elif isinstance(e, gating.Ask):
                    assert len(e.observation) > 0 and all(math.isfinite(v) for v in e.observation)
                    assert math.isfinite(e.onset) and e.query_id not in asks
                    asks.add(e.query_id)
                elif isinstance(e, gating.Label):
                    assert e.ask.query_id in asks
                    assert e.label in (gating.LABEL_GOOD, gating.LABEL_BAD, gating.LABEL_NONE)
    assert gate.labels + gate.timeouts <= gate.queries


feedbacks = st.lists(st.tuples(st.integers(-1, 12), mostly(st.integers(0, 1), st.integers(-128, 127)), observations,
                               mostly(st.integers(0, 5), st.integers(0, 255))), max_size=25)


@FUZZ
@given(messages=feedbacks)
def test_only_valid_unrepeated_labels_enter_the_feedback_buffer(messages):
    learner = HFLearner(HFConfig(updates_per_label=1), OBS_LOW, OBS_HIGH, 6, seed=0)
    labelled, accepted = set(), 0
    for query_id, label, obs, action in messages:
        try:
            check_feedback(query_id, label, obs, action, labelled, OBS_LOW, OBS_HIGH, 6)
        except RejectedFeedback as err:
            assert err.counter in {"bad_feedback", "repeated_query"}
            continue
        labelled.add(query_id)
        learner.add_label(obs, action, label, 0)
        accepted += 1
    b = learner.buffer
    assert len(b) == accepted and np.isfinite(b.obs).all() and set(b.labels) <= {0, 1}
    assert all(torch.isfinite(p).all() for p in learner.net.parameters())


def segment_strategy():
    n = st.integers(0, 6)
    return n.flatmap(lambda k: st.builds(
        Segment, actor_id=st.sampled_from(["a", "b"]), policy_version=st.integers(-1, 3),
        observations=st.one_of(st.lists(st.lists(st.one_of(ANY_FLOAT, st.floats(0, 1)), min_size=9, max_size=9),
                                        min_size=k, max_size=k).map(lambda x: np.array(x, np.float32).reshape(k, 9)),
                               st.just(np.zeros((k, 4), np.float32))),
        actions=st.lists(st.integers(-1, 7), min_size=k, max_size=k).map(np.array),
        rewards=st.lists(st.one_of(ANY_FLOAT, st.floats(-5, 10)), min_size=k, max_size=k).map(
            lambda x: np.array(x, np.float32)),
        dones=st.lists(st.booleans(), min_size=k, max_size=k + 1).map(np.array),
        timeouts=st.lists(st.booleans(), min_size=k, max_size=k + 1).map(np.array),
        timeout_observations=st.sampled_from([np.zeros((0, 9), np.float32), np.zeros((1, 9), np.float32),
                                              np.full((1, 9), np.nan, np.float32), np.zeros((1, 4), np.float32)]),
        log_probs=st.lists(st.floats(-5, 0), min_size=k, max_size=k).map(lambda x: np.array(x, np.float32)),
        from_rl=st.lists(st.booleans(), min_size=k, max_size=k).map(np.array),
        last_observation=st.lists(st.one_of(ANY_FLOAT, st.floats(0, 1)), min_size=9, max_size=9).map(
            lambda x: np.array(x, np.float32)),
        sequence=st.one_of(st.none(), st.integers(0, 4))))


@FUZZ
@given(segments=st.lists(segment_strategy(), max_size=6))
def test_ppo_learner_refuses_bad_rollouts_and_keeps_finite_weights(segments):
    learner = PPOLearner(PPOConfig(rollout_steps=8, minibatches=2, sil_updates=2, sil_batch=8), OBS_LOW, OBS_HIGH, 6, 0)
    received = {}
    for seg in segments:
        try:
            learner.add(seg)
        except SegmentError as err:
            assert err.counter in {"bad_rollout", "repeated_rollout"}
        progress = learner.actors.get(seg.actor_id)
        if seg.sequence is not None and progress is not None and progress.sequence == seg.sequence:
            received.setdefault(seg.actor_id, set()).add(seg.sequence)
    assert learner.lost == sum(max(s) + 1 - len(s) for s in received.values())
    assert np.isfinite(learner.sil.obs[:len(learner.sil)]).all() and np.isfinite(learner.sil.returns[:len(learner.sil)]).all()
    assert all(torch.isfinite(p).all() for p in learner.net.parameters())


@FUZZ
@given(names_cut=mostly(st.just(99), st.integers(0, 6)), extra_dims=mostly(st.just([]), st.lists(st.integers(-2, 40), max_size=3)),
       values=mostly(st.just([]), st.lists(ANY_FLOAT, max_size=8)), n_data=mostly(st.just(None), st.integers(0, 800)),
       scale=st.sampled_from([1.0, 1.0, 1e38, np.nan]))
def test_a_policy_keeps_its_weights_when_a_weights_message_has_the_wrong_layout(names_cut, extra_dims, values,
                                                                                n_data, scale):
    policy = HFPolicy(len(OBS_LOW), 6)
    names, shapes, data = flatten(make_net(OBS_LOW, OBS_HIGH, 6, 32, seed=0))
    policy.load(0, *message_fields((names, shapes, data)))
    before = {k: v.copy() for k, v in policy.params.items()}
    names = names[:names_cut]
    ndims = [len(s) for s in shapes][:len(names)]
    flat_shapes = [d for s in shapes[:len(names)] for d in s] + extra_dims
    with np.errstate(over="ignore", invalid="ignore"):
        payload = np.concatenate([data[:n_data] * np.float32(scale), np.array(values, np.float32)])
    try:
        policy.load(1, names, ndims, flat_shapes, payload)
    except WeightsLayoutError:
        assert policy.version == 0 and all(np.array_equal(before[k], v, equal_nan=True) for k, v in policy.params.items())
        return
    assert policy.version == 1 and all(np.isfinite(v).all() for v in policy.params.values())


@pytest.fixture(scope="module")
def online_decoder():
    from bci_eeg.decoder import calibrate
    from bci_eeg.online import OnlineDecoder
    from bci_eeg.recordings import simulate_session
    from bci_eeg.subjects import SUBJECTS
    decoder = calibrate([simulate_session(SUBJECTS["S1"], s) for s in range(2)], kind="xdawn", folds=0)
    return lambda: OnlineDecoder(decoder, buffer_s=4)


eeg_calls = st.lists(st.one_of(
    st.tuples(st.just("chunk"), st.integers(-100, 20000), st.integers(0, 66), st.integers(0, 40),
              st.sampled_from([0.0, 1e-5, 1e30, np.nan, np.inf])),
    st.tuples(st.just("query"), st.integers(0, 5), st.integers(-1000, 20000)),
), max_size=30)


@FUZZ
@given(calls=eeg_calls)
def test_online_decoder_refuses_bad_chunks_and_only_decodes_finite_probabilities(online_decoder, calls):
    from bci_eeg.online import Decoded, Rejected
    online = online_decoder()
    for call in calls:
        if call[0] == "query":
            out = online.on_query(call[1], call[2])
        else:
            _, first, channels, samples, value = call
            data = np.random.default_rng(first & 0xFFFF).normal(0, 1e-5, (channels, samples)).astype(np.float32)
            data[:, ::7] = value
            out = online.on_chunk(first, data)
        for r in out:
            assert isinstance(r, (Decoded, Rejected))
            if isinstance(r, Decoded):
                assert 0.0 <= r.p_error <= 1.0


@FUZZ
@given(queries=st.lists(st.tuples(st.integers(0, 2**64 - 1), mostly(st.integers(0, 21 * 21 * 11 - 1), st.integers(-5, 10**7)),
                                  mostly(st.integers(0, 5), st.integers(-3, 300))), min_size=1, max_size=20))
def test_oracle_refuses_queries_outside_the_task_and_judges_the_rest(reaching_env, queries):
    from bci_eeg.oracle import NoisyOracle
    good = reaching_env.table.optimal
    oracle = NoisyOracle(good, 0.7, seed=3)
    for query_id, state_id, action in queries:
        try:
            j = oracle.judge(query_id, state_id, action)
        except ValueError:  # the node counts it as bad_query
            assert not (0 <= state_id < good.shape[0] and 0 <= action < good.shape[1])
            continue
        assert j.label in (0, 1) and j.truth == int(good[state_id, action])
        assert j.probability == pytest.approx(0.7 if j.label else 0.3)
        assert oracle.judge(query_id, state_id, action) == j  # the same query, the same answer


@FUZZ
@given(actions=st.lists(mostly(st.integers(0, 5), st.one_of(st.integers(-3, 9), st.floats(allow_nan=True))),
                        min_size=1, max_size=100))
def test_the_sim_core_refuses_actions_outside_its_space_and_stays_in_the_grid(reaching_env, actions):
    obs, info = reaching_env.reset(options={"episode": 0})
    for action in actions:
        try:
            obs, reward, terminated, truncated, info = reaching_env.step(action)
        except (ValueError, TypeError, OverflowError):  # the sim node counts it as bad_action
            assert not (isinstance(action, int) and 0 <= action < 6)
            continue
        assert 0 <= info["state_id"] < reaching_env.config.n_states and np.isfinite(obs).all()
        if terminated or truncated:
            obs, info = reaching_env.reset()
