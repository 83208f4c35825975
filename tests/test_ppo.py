"""PPO with self-imitation (bci_learning.ppo, rollouts, driver.run_rl): loss terms against
hand-computed values, segment checks, B_RL assembly, guided exploration, determinism."""
import numpy as np
import pytest
import torch
from bci_learning import ppo, rollouts
from bci_learning.driver import RLRunConfig, run_rl
from bci_learning.nets import claim_checkpoint, flatten, layout_of, load_checkpoint, numpy_params, save_checkpoint
from bci_learning.policies import RLPolicy, UniformPolicy, action_probs, actor_critic_layout
from bci_learning.rollouts import ActorProgress, GuidedActor, progress_from_stats
from bci_learning.weights import message_fields

LOW, HIGH = np.zeros(3, np.float32), np.ones(3, np.float32)


def rl_policy(n_actions: int, hidden: int, seed: int) -> RLPolicy:
    """pi_RL as an actor holds it once the learner's version 0 has arrived."""
    policy = RLPolicy(len(LOW), n_actions, hidden)
    policy.load(0, *message_fields(flatten(ppo.make_actor_critic(LOW, HIGH, n_actions, hidden, seed))))
    return policy


def segment(n=4, actor="0", version=0, dones=None, **over):
    rng = np.random.default_rng(n)
    seg = rollouts.Segment(actor_id=actor, policy_version=version,
                      observations=rng.random((n, 3), np.float32), actions=np.arange(n) % 2,
                      rewards=np.full(n, -0.05, np.float32),
                      dones=np.zeros(n, bool) if dones is None else np.asarray(dones, bool), timeouts=np.zeros(n, bool),
                      timeout_observations=np.zeros((0, 3), np.float32),
                      log_probs=np.full(n, np.log(0.5), np.float32), from_rl=np.ones(n, bool),
                      last_observation=rng.random(3, np.float32))
    for k, v in over.items():
        setattr(seg, k, v)
    return seg


def test_gae_by_hand():
    rewards, values, dones = np.array([1.0, 0.0, 2.0]), np.array([0.5, 0.2, 0.1]), np.array([False, True, False])
    gamma, lam = 0.9, 0.5
    adv, ret = ppo.gae(rewards, values, dones, last_value=1.0, gamma=gamma, lam=lam)
    d2 = 2.0 + 0.9 * 1.0 - 0.1                  # bootstraps from last_value
    d1 = 0.0 - 0.2                               # episode ended after step 1: no bootstrap
    d0 = 1.0 + 0.9 * 0.2 - 0.5
    assert adv == pytest.approx([d0 + gamma * lam * d1, d1, d2], abs=1e-6)
    assert ret == pytest.approx(adv + values, abs=1e-6)


def test_gae_bootstraps_a_time_out_from_the_state_it_was_cut_in():
    rewards, values, dones = np.array([1.0, 0.0, 2.0]), np.array([0.5, 0.2, 0.1]), np.array([False, True, False])
    gamma, lam = 0.9, 0.5
    adv, _ = ppo.gae(rewards, values, dones, 1.0, gamma, lam, end_values=np.array([0.0, 3.0, 0.0]))
    d1 = 0.0 + 0.9 * 3.0 - 0.2                   # V(s_T) = 3 where the limit cut the episode
    d0 = 1.0 + 0.9 * 0.2 - 0.5
    assert adv[:2] == pytest.approx([d0 + gamma * lam * d1, d1], abs=1e-6)  # the recursion still stops there


def test_learner_bootstraps_time_outs_with_its_own_value_of_the_final_state():
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=64), LOW, HIGH, 2, seed=0)
    final = np.array([[0.9, 0.1, 0.4]], np.float32)
    cut = segment(3, dones=[False, True, False], timeouts=np.array([False, True, False]), timeout_observations=final)
    ended = segment(3, dones=[False, True, False])  # the same steps, ended at the goal or a collision
    learner.pending = [cut, ended]
    _, _, _, adv, _ = learner._advantages()
    with torch.no_grad():
        v_final = float(learner.net(torch.as_tensor(final))[1][0])
    assert adv[1] - adv[4] == pytest.approx(0.99 * v_final, abs=1e-5)


def test_discounted_returns():
    assert ppo.discounted_returns(np.array([-0.05, -0.05, 10.0]), 0.5) == pytest.approx(
        [-0.05 - 0.025 + 2.5, -0.05 + 5.0, 10.0])


def test_clipped_surrogate_clips_the_ratio():
    adv = torch.tensor([1.0, -1.0])
    old = torch.log(torch.tensor([0.5, 0.5]))
    new = torch.log(torch.tensor([1.0, 1.0]))    # ratio 2 for both
    # positive advantage: min(2, 1.2) * 1 = 1.2; negative: min(-2, -1.2) = -2
    assert float(ppo.clipped_surrogate_loss(new, old, adv, 0.2)) == pytest.approx(-(1.2 - 2.0) / 2)


def test_imitation_losses_only_where_return_beats_value():
    returns = torch.tensor([2.0, 0.0])
    values = torch.tensor([1.0, 1.0], requires_grad=True)
    logp = torch.log(torch.tensor([0.25, 0.25])).requires_grad_()
    actor = ppo.imitation_actor_loss(logp, returns, values)
    critic = ppo.imitation_critic_loss(returns, values)
    assert actor.item() == pytest.approx(-np.log(0.25) * 1.0 / 2)   # eq. 6, second sample masked
    assert critic.item() == pytest.approx(0.5 * 1.0 / 2)             # eq. 7
    (actor + critic).backward()
    assert logp.grad[1] == 0 and values.grad[1] == 0                  # R < V: nothing learned
    assert values.grad[0] < 0                                         # V pulled up towards R


@pytest.mark.parametrize("change, message", [
    (dict(actions=np.array([0, 1, 7, 0])), "actions must be in"),
    (dict(rewards=np.array([0.0, np.nan, 0.0, 0.0], np.float32)), "rewards holds NaN"),
    (dict(log_probs=np.zeros(3, np.float32)), "log_probs has 3 entries"),
    (dict(observations=np.zeros((4, 2), np.float32)), "observations must be"),
])
def test_bad_segments_are_refused(change, message):
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=8), LOW, HIGH, 2, seed=0)
    with pytest.raises(rollouts.SegmentError, match=message):
        learner.add(segment(**change))
    assert learner.steps == 0 and len(learner.sil) == 0


def test_versions_from_the_future_are_refused():
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=4), LOW, HIGH, 2, seed=0)
    learner.add(segment(2, version=0, sequence=0))
    with pytest.raises(rollouts.SegmentError, match="has not published"):
        learner.add(segment(2, version=3, sequence=1))
    learner.add(segment(2, version=0, sequence=2, dones=[False, True]))
    assert learner.steps == 2 + 2 and learner.sil.episodes == 1 and len(learner.sil) == 2  # the refused hole not glued


def test_old_pi_rl_steps_stay_out_of_ppo_but_feed_b_rl_and_old_guided_steps_are_never_stale():
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=4, max_staleness=1), LOW, HIGH, 2, seed=0)
    for _ in range(3):
        assert learner.add(segment(version=learner.version))
    assert learner.version == 3
    assert not learner.add(segment(version=1, dones=[False, False, False, True]))  # 2 versions behind
    assert learner.stale == 1 and learner.pending == [] and learner.steps == 16 and learner.sil.episodes == 1
    guided = segment(version=0, from_rl=np.zeros(4, bool))
    assert learner.add(guided) and learner.stale == 1 and learner.version == 4
    assert learner.stats["rollouts_stale"] == 1


def test_lost_and_repeated_rollouts_are_counted_per_actor_and_a_hole_drops_the_open_episode():
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=100), LOW, HIGH, 2, seed=0)
    learner.add(segment(3, actor="a", sequence=0))
    learner.add(segment(3, actor="b", sequence=0))
    with pytest.raises(rollouts.SegmentError, match="repeats") as repeated:
        learner.add(segment(3, actor="a", sequence=0))
    assert repeated.value.counter == "repeated_rollout" and learner.steps == 6
    learner.add(segment(2, actor="a", sequence=3, dones=[False, True]))  # 1 and 2 never came
    assert learner.lost == 2 and learner.sil.episodes == 1 and len(learner.sil) == 2  # not 3 + 2 steps glued
    learner.add(segment(3, actor="b", sequence=1))
    assert learner.lost == 2 and {k: p.sequence for k, p in learner.actors.items()} == {"a": 3, "b": 1}


def test_a_restarted_actor_numbers_from_0_again_in_a_later_session_and_its_earlier_one_is_over():
    """Its machine rebooted: the same actor id, a later session. Before sessions its segments were
    refused as repeats until their count passed the old one's (found by restarting `--only actors`)."""
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=100), LOW, HIGH, 2, seed=0)
    learner.add(segment(3, actor="a", sequence=0, session=10, dones=[False, False, True]))
    learner.add(segment(3, actor="a", sequence=1, session=10))  # an episode open at the crash
    assert learner.actors["a"] == ActorProgress(session=10, sequence=1, steps=6, episodes=1)
    learner.add(segment(2, actor="a", sequence=0, session=20, dones=[False, True]))
    assert learner.restarts == 1 and learner.lost == 0 and learner.steps == 8
    assert learner.sil.episodes == 2 and len(learner.sil) == 5  # the crashed actor's open 3 steps not glued on
    # its steps and episodes go on: the restarted actor's sim numbers its episodes on from them
    assert learner.actors["a"] == ActorProgress(session=20, sequence=0, steps=8, episodes=2)
    with pytest.raises(rollouts.SegmentError, match="which its restart") as late:
        learner.add(segment(3, actor="a", sequence=2, session=10))  # still on its way from before the crash
    assert late.value.counter == "repeated_rollout" and learner.steps == 8
    learner.add(segment(3, actor="a", sequence=2, session=20))  # 1 of the new session never came
    assert learner.lost == 1 and learner.restarts == 1 and learner.actors["a"].steps == 11


def test_a_resumed_learner_refuses_the_rollouts_its_checkpoint_has_when_running_actors_send_them_again(tmp_path):
    """Actors that outlive their learner keep a history of their rollouts for late joiners, and a
    learner resumed beside them gets it: before, it learned from every one of them again."""
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=100), LOW, HIGH, 2, seed=0)
    for k in range(3):
        learner.add(segment(3, actor="a", sequence=k, session=10))
    learner.add(segment(2, actor="b", sequence=0, session=11))
    save_checkpoint(str(tmp_path), "rl_checkpoint.pt", learner.checkpoint())
    resumed = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=100), LOW, HIGH, 2, seed=0)
    resumed.restore(load_checkpoint(tmp_path / "rl_checkpoint.pt"))  # weights_only
    assert resumed.steps == 11 and {a: (p.session, p.sequence, p.steps) for a, p in resumed.actors.items()} == {
        "a": (10, 2, 0), "b": (11, 0, 0)}  # steps from 0: a resumed run's actors start their shares from its steps
    for k in range(3):  # the history replayed
        with pytest.raises(rollouts.SegmentError, match="repeats") as repeated:
            resumed.add(segment(3, actor="a", sequence=k, session=10))
        assert repeated.value.counter == "repeated_rollout"
    resumed.add(segment(3, actor="a", sequence=3, session=10))  # cut after the checkpoint: new to it
    assert resumed.steps == 14 and resumed.lost == 0 and resumed.actors["a"].steps == 3


def test_episodes_are_assembled_across_segments_per_actor():
    buffer = ppo.SelfImitationBuffer(3, capacity=100, gamma=1.0)
    buffer.add(segment(3, actor="a"))
    buffer.add(segment(3, actor="b", dones=[False, False, True]))
    assert buffer.episodes == 1 and len(buffer) == 3
    buffer.add(segment(2, actor="a", dones=[False, True]))
    assert buffer.episodes == 2 and len(buffer) == 8
    assert buffer.returns[3:8] == pytest.approx([-0.25, -0.2, -0.15, -0.1, -0.05])


def test_timed_out_episodes_stay_out_of_b_rl():
    """A time-out's return depends on where the step limit cut it: counted, never imitated."""
    buffer = ppo.SelfImitationBuffer(3, capacity=100, gamma=1.0)
    buffer.add(segment(4, dones=[False, True, False, False], timeouts=np.array([False, True, False, False]),
                       timeout_observations=np.zeros((1, 3), np.float32)))
    assert buffer.episodes == 0 and buffer.timeouts == 1 and len(buffer) == 0
    buffer.add(segment(2, dones=[False, True]))  # the episode begun in the first segment ends in the task
    assert buffer.episodes == 1 and len(buffer) == 4
    assert buffer.returns[:4] == pytest.approx([-0.2, -0.15, -0.1, -0.05])


def test_a_timeout_that_does_not_end_its_episode_is_refused():
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=64), LOW, HIGH, 2, seed=0)
    with pytest.raises(rollouts.SegmentError, match="timed out"):
        learner.add(segment(3, timeouts=np.array([False, True, False]), timeout_observations=np.zeros((1, 3), np.float32)))
    assert learner.steps == 0


def test_guided_actor_marks_the_step_that_timed_out():
    actor = GuidedActor(0, seed=0, hf_policy=UniformPolicy(len(LOW), 2), rl_policy=rl_policy(2, hidden=8, seed=0),
                        guided_steps=0, segment_steps=3)
    obs = np.full(3, 0.5, np.float32)
    actor.on_state(obs, 0.0, False, False, 0, 0)
    actor.on_state(obs, -0.05, False, False, 0, 1)
    assert actor.on_state(obs * 2, -0.05, True, True, 0, 2) == (None, None)  # the limit: the episode ends
    actor.on_state(obs, 0.0, False, False, 1, 0)
    _, seg = actor.on_state(obs, 10.0, True, False, 1, 1)  # the goal
    assert list(seg.dones) == [False, True, True] and list(seg.timeouts) == [False, True, False]
    assert seg.timeout_observations.tolist() == [[1.0, 1.0, 1.0]]  # where the time-out cut the episode


def test_self_imitation_pulls_pi_rl_towards_a_good_episode():
    """Only imitation runs (no pi_RL steps): pi_RL's probability of the rewarded actions rises."""
    config = ppo.PPOConfig(rollout_steps=4, sil_updates=8, sil_batch=4, learning_rate=1e-2)
    learner = ppo.PPOLearner(config, LOW, HIGH, 2, seed=0)
    good = segment(4, dones=[False, False, False, True], rewards=np.array([0, 0, 0, 10.0], np.float32),
                   from_rl=np.zeros(4, bool), actions=np.array([1, 1, 1, 1]))
    before = action_probs(numpy_params(learner.net), good.observations)[:, 1].mean()
    for _ in range(10):
        good.policy_version = learner.version
        learner.add(good)
    after = action_probs(numpy_params(learner.net), good.observations)[:, 1].mean()
    assert learner.stats["ppo_samples"] == 0 and after > before + 0.2


def test_rl_policy_numpy_matches_torch():
    net = ppo.make_actor_critic(LOW, HIGH, 4, 8, seed=3)
    assert actor_critic_layout(3, 4, 8) == layout_of(net)  # what the actors check a message against
    policy = rl_policy(4, hidden=8, seed=3)
    obs = np.random.default_rng(0).random((5, 3), np.float32)
    with torch.no_grad():
        logits, _ = net(torch.as_tensor(obs))
    assert policy.probs(obs) == pytest.approx(torch.softmax(logits, -1).numpy(), abs=1e-6)


def test_an_actor_waits_for_the_learners_first_weights():
    actor = GuidedActor(0, seed=0, hf_policy=UniformPolicy(len(LOW), 2), rl_policy=RLPolicy(len(LOW), 2, 8),
                        guided_steps=0, segment_steps=3)
    assert not actor.ready
    with pytest.raises(RuntimeError, match="rl policy has no weights yet"):
        actor.on_state(np.full(3, 0.5, np.float32), 0.0, False, False, 0, 0)
    actor.rl_policy.load(3, *message_fields(flatten(ppo.make_actor_critic(LOW, HIGH, 2, 8, seed=0))))
    assert actor.ready and actor.on_state(np.full(3, 0.5, np.float32), 0.0, False, False, 0, 0)[0] in (0, 1)
    assert actor.segment_version == 3  # its first segment is stamped with the version it acted with


def test_guided_actor_hands_over_from_pi_hf_to_pi_rl():
    rl = rl_policy(2, hidden=8, seed=0)
    actor = GuidedActor(0, seed=0, hf_policy=UniformPolicy(len(LOW), 2), rl_policy=rl, guided_steps=3, segment_steps=5)
    obs = np.full(3, 0.5, np.float32)
    segments = []
    for step in range(7):
        action, seg = actor.on_state(obs, -0.05, False, False, 0, step)
        segments += [seg] if seg is not None else []
    (seg,) = segments
    assert list(seg.from_rl) == [False, False, False, True, True] and len(seg.actions) == 5


def test_run_rl_is_deterministic():
    config = RLRunConfig(seed=2, actors=2, ppo=ppo.PPOConfig(total_steps=1024, rollout_steps=256), eval_every=512)
    a, b = run_rl(config), run_rl(config)
    assert a.curve == b.curve and a.episodes == b.episodes
    assert np.array_equal(a.learner.weights()[2], b.learner.weights()[2])
    assert a.steps >= 1024 and a.learner.version == a.steps // 256


def test_rollout_messages_round_trip_and_bad_ones_are_refused():
    from bci_learning.ppo_learner_node import segment_from_message
    from bci_learning.rl_actor_node import rollout_message
    seg = segment(5, dones=[False, False, True, False, False], timeouts=np.array([False, False, True, False, False]),
                  timeout_observations=np.array([[0.1, 0.2, 0.3]], np.float32), sequence=7,
                  session=1_797_615_746_269_198_818)  # a start time in ns: over 32 bits
    back = segment_from_message(rollout_message(seg))
    for name in ("observations", "actions", "rewards", "dones", "timeouts", "timeout_observations", "log_probs", "from_rl", "last_observation", "sequence", "session"):
        assert np.array_equal(getattr(back, name), getattr(seg, name)), name
    learner = ppo.PPOLearner(ppo.PPOConfig(rollout_steps=64), LOW, HIGH, 2, seed=0)
    short = rollout_message(seg)
    short.observations = short.observations[:-1]
    with pytest.raises(rollouts.SegmentError, match="observation values"):
        segment_from_message(short)
    nan = rollout_message(seg)
    nan.rewards[1] = float("nan")
    with pytest.raises(rollouts.SegmentError, match="NaN"):
        learner.add(segment_from_message(nan))
    assert learner.steps == 0


def test_an_actor_counts_its_segments_the_learner_has_not_acknowledged():
    actor = GuidedActor(0, seed=0, hf_policy=UniformPolicy(len(LOW), 2), rl_policy=rl_policy(2, hidden=8, seed=0),
                        guided_steps=0, segment_steps=2)
    obs = np.full(3, 0.5, np.float32)
    cut = [actor.on_state(obs, -0.05, False, False, 0, step)[1] is not None for step in range(7)]
    assert cut == [False, False, True, False, True, False, True] and actor.unacknowledged == 3
    actor.acknowledge(1)
    assert actor.unacknowledged == 1
    actor.acknowledge(0)  # an older acknowledgement, arriving late, takes nothing back
    assert actor.unacknowledged == 1
    actor.acknowledge(99)  # an acknowledgement beyond what was sent (a learner of an earlier run) counts only what was
    assert actor.unacknowledged == 0 and actor.acknowledged == 2


def test_an_actor_reads_its_progress_from_the_learners_stats_and_refuses_a_garbled_one():
    assert progress_from_stats("1", ["0", "1"], [4, 7], [5, 5], [80, 96], [2, 3]) == ActorProgress(5, 7, 96, 3)
    assert progress_from_stats("2", ["0", "1"], [4, 7], [5, 5], [80, 96], [2, 3]) is None  # nothing from actor 2 yet
    with pytest.raises(ValueError, match="2 actor ids for 1 acknowledgements, 2 sessions, 2 step counts and 2 episode"):
        progress_from_stats("0", ["0", "1"], [4], [5, 5], [80, 96], [2, 3])


def test_an_actor_takes_acknowledgements_of_its_own_session_only():
    actor = GuidedActor(0, seed=0, hf_policy=UniformPolicy(len(LOW), 2), rl_policy=rl_policy(2, hidden=8, seed=0),
                        guided_steps=0, segment_steps=2, session=20)
    obs = np.full(3, 0.5, np.float32)
    for step in range(5):
        actor.on_state(obs, -0.05, False, False, 0, step)
    assert actor.unacknowledged == 2
    actor.on_progress(ActorProgress(session=10, sequence=57, steps=900))  # its predecessor's: acknowledges nothing
    assert actor.unacknowledged == 2
    actor.on_progress(ActorProgress(session=20, sequence=0, steps=2))
    assert actor.unacknowledged == 1


def test_a_restarted_actor_goes_on_from_its_predecessors_steps_and_pi_hf_does_not_act_for_them_again():
    def actor():
        return GuidedActor(0, seed=0, hf_policy=UniformPolicy(len(LOW), 2), rl_policy=rl_policy(2, hidden=8, seed=0),
                           guided_steps=5, segment_steps=4, session=20)
    restarted, first = actor(), actor()
    assert not first.resume(None)  # nothing received from actor 0 yet: its first session
    assert not restarted.resume(ActorProgress(session=20, sequence=3, steps=4))  # its own session: nothing to take up
    assert restarted.resume(ActorProgress(session=10, sequence=0, steps=3))
    assert restarted.resume(ActorProgress(session=10, sequence=1, steps=4))  # a later stats message: a later count
    assert not restarted.resume(ActorProgress(session=10, sequence=0, steps=3))  # an older one takes nothing back
    obs = np.full(3, 0.5, np.float32)
    _, seg = zip(*(restarted.on_state(obs, -0.05, False, False, 0, step) for step in range(5)))
    assert list(seg[4].from_rl) == [False, True, True, True] and seg[4].session == 20 and seg[4].sequence == 0
    assert not restarted.resume(ActorProgress(session=10, sequence=2, steps=8))  # it has acted: too late
    assert restarted.steps == 9


def test_a_learner_claims_a_run_directory_only_without_a_checkpoint_of_before_or_to_resume_it(tmp_path):
    claim_checkpoint("", "rl_checkpoint.pt", "")  # no run directory: nothing is ever written
    claim_checkpoint(str(tmp_path), "rl_checkpoint.pt", "")
    save_checkpoint(str(tmp_path), "rl_checkpoint.pt", {"version": 3})
    with pytest.raises(ValueError, match="already holds rl_checkpoint.pt"):
        claim_checkpoint(str(tmp_path), "rl_checkpoint.pt", "")
    with pytest.raises(ValueError, match="already holds rl_checkpoint.pt"):
        claim_checkpoint(str(tmp_path), "rl_checkpoint.pt", str(tmp_path / "other" / "rl_checkpoint.pt"))
    claim_checkpoint(str(tmp_path), "rl_checkpoint.pt", str(tmp_path / "." / "rl_checkpoint.pt"))  # going on from it
    claim_checkpoint(str(tmp_path), "hf_checkpoint.pt", "")


def test_a_checkpoint_that_does_not_fit_on_the_disk_raises_naming_it_and_the_last_one_stays(tmp_path):
    from small_disk import small_disk
    with small_disk(tmp_path / "disk", 4 * 2 ** 20) as disk:
        save_checkpoint(str(disk.path), "rl_checkpoint.pt", {"version": 3})
        disk.leave(64 * 1024)
        with pytest.raises(OSError, match=r"could not write .*rl_checkpoint.pt \(0\.\d MiB free on its disk; "
                                          r"the last one is kept\)"):
            save_checkpoint(str(disk.path), "rl_checkpoint.pt", {"version": 4, "w": torch.zeros(2 ** 18)})
        assert load_checkpoint(disk.path / "rl_checkpoint.pt", "version")["version"] == 3
        assert not list(disk.path.glob("*.tmp"))
        disk.make_room()
        save_checkpoint(str(disk.path), "rl_checkpoint.pt", {"version": 4, "w": torch.zeros(2 ** 18)})
        assert load_checkpoint(disk.path / "rl_checkpoint.pt", "version")["version"] == 4
