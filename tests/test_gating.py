import math

import pytest
from bci_learning.gating import LABEL_NONE, Arbiter, Ask, Finish, GateConfig, Label, Proposal, Rejected, Release
from bci_learning.hf_config import HFConfig
from bci_learning.ppo_config import PPOConfig

OBS = (0.1,) * 9


def proposal(step, confidence, version=0, action=2, episode=0):
    return Proposal(episode, step, action, confidence, (1 / 6,) * 6, "hf", version)


def gate(**kw):
    g = Arbiter(GateConfig(**{"eps_aq": 0.5, "human_pace_s": 1.0, "feedback_timeout_s": 2.0, **kw}))
    g.on_state(0, 0, 42, OBS, False, now=0.0)
    return g


def test_confident_proposal_is_released_at_once():
    g = gate()
    (release,) = g.on_proposal(proposal(0, 0.9), now=0.0)
    assert isinstance(release, Release) and not release.queried and release.pace_s == 0.0
    assert g.queries == 0 and g.steps == 1


def test_unsure_proposal_becomes_a_query_at_human_pace():
    g = gate()
    release, ask = g.on_proposal(proposal(0, 0.2), now=10.0)
    assert release.queried and release.pace_s == 1.0
    assert isinstance(ask, Ask) and ask.query_id == 0 and ask.onset == 10.0 and ask.state_id == 42
    g.on_state(0, 1, 43, OBS, False, now=0.0)
    assert g.on_proposal(proposal(1, 0.9), now=10.5) == []  # held until the label arrives
    (label, release) = g.on_feedback(0, 1, 0.7, "oracle", now=11.2)
    assert isinstance(label, Label) and label.label == 1 and label.latency_s == pytest.approx(1.2)
    assert release.proposal.step == 1 and not release.queried


def test_no_aq_queries_every_step():
    g = gate(active_query=False)
    effects = g.on_proposal(proposal(0, 0.99), now=0.0)
    assert effects[0].queried and isinstance(effects[1], Ask)


@pytest.mark.parametrize("query_revisits", [True, False])
def test_a_confident_action_in_a_state_the_episode_has_been_in_is_queried(query_revisits):
    g = gate(query_revisits=query_revisits)
    assert not g.on_proposal(proposal(0, 0.9), now=0.0)[0].queried
    g.on_state(0, 1, 42, OBS, False, now=0.0)       # the move was blocked: the same state again
    assert g.on_proposal(proposal(1, 0.9), now=0.0)[0].queried == query_revisits
    assert g.revisit_queries == int(query_revisits)  # asked for the revisit alone: c_t was above eps_AQ
    g.on_state(1, 0, 42, OBS, False, now=0.0)       # a new episode has seen nothing yet
    if query_revisits:
        g.on_feedback(0, 1, 1.0, "oracle", now=0.5)
    assert not g.on_proposal(proposal(0, 0.9, episode=1), now=1.0)[0].queried
    g.on_state(1, 1, 42, OBS, False, now=1.0)       # a revisit, and unsure too: counted as unsure
    assert g.on_proposal(proposal(1, 0.1, episode=1), now=1.0)[0].queried
    assert g.revisit_queries == int(query_revisits) and g.queries == 1 + int(query_revisits)


def test_timeout_passes_on_no_label_and_moves_on():
    g = gate()
    g.on_proposal(proposal(0, 0.1), now=0.0)
    g.on_state(0, 1, 43, OBS, False, now=0.0)
    g.on_proposal(proposal(1, 0.9), now=0.5)
    assert g.on_tick(2.9) == []
    label, release = g.on_tick(3.0)
    assert label.label == LABEL_NONE and label.source == "timeout" and math.isnan(label.probability)
    assert release.proposal.step == 1 and g.timeouts == 1 and g.labels == 0
    with pytest.raises(Rejected) as late:
        g.on_feedback(0, 1, 0.7, "oracle", now=3.5)
    assert late.value.counter == "unknown_query"


def test_waits_for_the_learner_and_for_a_proposal_of_the_new_version():
    g = gate(wait_for_learner=True)
    g.on_proposal(proposal(0, 0.1, version=0), now=0.0)
    g.on_state(0, 1, 43, OBS, False, now=0.0)
    g.on_proposal(proposal(1, 0.9, version=0), now=0.5)
    assert [type(e) for e in g.on_feedback(0, 0, 0.3, "oracle", now=1.0)] == [Label]
    assert g.on_learner(labels_applied=1, version=1, done=False, now=1.1) == []   # the stale proposal is dropped
    assert g.on_proposal(proposal(1, 0.9, version=0), now=1.2) == []  # still stale
    (release,) = g.on_proposal(proposal(1, 0.9, version=1), now=1.3)
    assert release.proposal.policy_version == 1


def test_a_resumed_learner_acknowledges_by_its_own_label_count():
    g = gate(wait_for_learner=True)
    g.on_learner(labels_applied=9, version=9, done=False, now=0.0)  # a resumed run: 9 labels already in F-hat
    g.on_proposal(proposal(0, 0.1, version=9), now=0.0)
    g.on_state(0, 1, 43, OBS, False, now=0.0)
    g.on_feedback(0, 1, 0.8, "oracle", now=1.0)
    assert g.on_proposal(proposal(1, 0.9, version=9), now=1.05) == []
    assert g.on_learner(labels_applied=9, version=9, done=False, now=1.1) == []  # label not in F-hat yet: hold
    assert g.on_learner(labels_applied=10, version=10, done=False, now=1.2) == []  # the old proposal is dropped
    (release,) = g.on_proposal(proposal(1, 0.9, version=10), now=1.3)
    assert release.proposal.step == 1


def test_with_wait_for_onset_a_query_goes_out_stamped_with_its_on_screen_onset():
    g = gate(wait_for_onset=True, onset_timeout_s=0.5)
    (release,) = g.on_proposal(proposal(0, 0.1), now=10.0)  # unsure: a query, not announced yet
    assert release.queried
    with pytest.raises(Rejected) as early:  # nobody was asked yet
        g.on_feedback(0, 1, 0.9, "oracle", now=10.01)
    assert early.value.counter == "unknown_query"
    with pytest.raises(Rejected) as other:
        g.on_onset(0, 5, 10.02, "screen", now=10.02)
    assert other.value.counter == "unknown_onset"
    (ask,) = g.on_onset(0, 0, 10.03, "screen", now=10.04)
    assert ask.onset == 10.03 and ask.onset_delay_s == pytest.approx(0.03) and ask.onset_source == "screen"
    assert g.on_tick(10.03 + 1.0 + 2.0 - 1e-6) == []  # pace and timeout count from the onset
    assert g.on_tick(10.03 + 1.0 + 2.0)[0].label == LABEL_NONE
    with pytest.raises(Rejected):
        g.on_onset(0, 0, 10.05, "screen", now=13.1)  # a second onset for the same query


def test_a_query_whose_onset_never_comes_goes_out_with_the_decision_time():
    g = gate(wait_for_onset=True, onset_timeout_s=0.5)
    g.on_proposal(proposal(0, 0.1), now=10.0)
    assert g.on_tick(10.4) == []
    (ask,) = g.on_tick(10.5)
    assert ask.onset == 10.0 and ask.onset_source == "decision" and g.onsets_missed == 1
    assert [type(e) for e in g.on_feedback(ask.query_id, 1, 0.9, "oracle", now=10.6)] == [Label]


def test_learner_ending_the_phase_stops_releases_at_once():
    g = gate(wait_for_learner=True)
    g.on_proposal(proposal(0, 0.0), now=0.0)
    g.on_state(0, 1, 43, OBS, False, now=0.3)
    g.on_feedback(0, 0, 0.3, "oracle", now=0.5)
    g.on_proposal(proposal(1, 0.9, version=1), now=0.6)
    assert g.on_learner(labels_applied=1, version=1, done=True, now=0.7) == []
    assert g.finished and g.steps == 1


def test_step_budget_ends_the_phase():
    g = gate(step_budget=1)
    release, finish = g.on_proposal(proposal(0, 0.9), now=0.0)
    assert isinstance(finish, Finish) and "step budget" in finish.reason


@pytest.mark.parametrize("bad, counter", [
    (proposal(0, 0.5, action=6), "bad_proposal"),
    (proposal(0, math.nan), "bad_proposal"),
    (Proposal(0, 0, 1, 0.5, (0.5, 0.5), "hf", 0), "bad_proposal"),
    (Proposal(0, 0, 1, 0.5, (math.nan,) * 6, "hf", 0), "bad_proposal"),
    (proposal(0, 0.5, episode=-1), "stale_proposal"),
])
def test_bad_proposals_are_rejected_and_named(bad, counter):
    g = gate()
    with pytest.raises(Rejected) as err:
        g.on_proposal(bad, now=0.0)
    assert err.value.counter == counter
    assert g.steps == 0


def test_duplicate_and_bad_feedback_are_rejected():
    g = gate()
    g.on_proposal(proposal(0, 0.1), now=0.0)
    with pytest.raises(Rejected, match="label 3"):
        g.on_feedback(0, 3, 0.5, "oracle", now=0.1)
    with pytest.raises(Rejected) as err:
        g.on_feedback(9, 1, 0.5, "oracle", now=0.1)
    assert err.value.counter == "unknown_query"
    g.on_feedback(0, 1, 0.5, "oracle", now=0.2)
    with pytest.raises(Rejected):
        g.on_feedback(0, 1, 0.5, "oracle", now=0.3)  # answered already
    assert g.on_proposal(proposal(0, 0.9, version=1), now=0.4) == []  # a re-proposal for a released step
    assert g.steps == 1


def test_nan_state_is_rejected():
    g = gate()
    with pytest.raises(Rejected) as err:
        g.on_state(0, 1, 3, (math.nan,) * 9, False, now=0.0)
    assert err.value.counter == "bad_state"


def test_config_is_validated():
    with pytest.raises(ValueError, match="eps_aq"):
        GateConfig(eps_aq=1.5).validate()
    with pytest.raises(ValueError, match="timeout"):
        GateConfig(feedback_timeout_s=0).validate()


@pytest.mark.parametrize("config", [GateConfig(human_pace_s=math.inf), GateConfig(eps_aq=math.nan),
                                    HFConfig(temperature=math.nan), PPOConfig(learning_rate=-math.inf)])
def test_a_nan_or_an_infinity_is_refused_by_every_hyperparameter_set(config):
    """Each passes the range checks as written (nan <= 0 is False); a NaN temperature once hung a run."""
    with pytest.raises(ValueError, match="must be finite"):
        config.validate()


@pytest.mark.parametrize("config, named", [
    (HFConfig(anneal_labels=-1), "anneal_labels"), (HFConfig(hidden=0), "hidden"), (PPOConfig(gamma=1.5), "gamma"),
    (PPOConfig(minibatches=0), "minibatches"), (PPOConfig(learning_rate=0.0), "learning_rate"),
    (GateConfig(n_actions=0), "n_actions")])
def test_a_hyperparameter_out_of_its_range_is_refused_by_name(config, named):
    with pytest.raises(ValueError, match=named):
        config.validate()


def test_proposal_that_overtakes_its_state_waits_for_it():
    g = gate()
    g.on_proposal(proposal(0, 0.9), now=0.0)
    assert g.on_proposal(proposal(1, 0.9), now=0.1) == []  # state 1 not seen yet
    (release,) = g.on_state(0, 1, 43, OBS, False, now=0.2)
    assert release.proposal.step == 1
