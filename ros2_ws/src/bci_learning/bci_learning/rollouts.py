"""The RL phase's experience (core: no rclpy, no torch): the segments actors send the PPO
learner, how the learner checks them, and the actor's guided exploration that cuts them.

Each of the K actors acts with pi_HF for its share of the guided steps
(guided_fraction * t_RL / K), then with pi_RL (Algorithm 1), and cuts its experience into
segments of `segment_steps` steps for the PPO learner.

Flow control. The learner acknowledges the last segment it has received from each actor
(in its stats, after every update), and an actor with `window` segments sent and not yet
acknowledged waits. Actors that step faster than the learner trains would otherwise fill
its queue with segments that are stale by the time it reads them: in a 10-minute soak of 4
actors on 2 cores the learner had dropped 1,237 of 3,129 (docs/BENCHMARKS.md at 2df651b).

Sessions. An actor numbers its segments from 0 within its session, the time its process
started. One restarted mid-run (its machine rebooted) begins a later session: the learner
takes its segments from 0 again instead of refusing them as repeats, and the new actor goes
on from the steps the learner has received from its predecessors (`GuidedActor.resume`), so
pi_HF acts for its share once (to within the segments still on their way when it read the
count), and its sim numbers its episodes on from theirs, so that the start cells and draws
keyed by episode are new ones (bci_sim's sim node).
"""
from dataclasses import dataclass

import numpy as np


@dataclass
class Segment:
    """Consecutive steps of one actor, as a Rollout message carries them."""
    actor_id: str
    policy_version: int
    observations: np.ndarray         # (n, obs_dim)
    actions: np.ndarray              # (n,) int
    rewards: np.ndarray              # (n,)
    dones: np.ndarray                # (n,) bool: the episode ended after this step
    timeouts: np.ndarray             # (n,) bool: ... at the step limit (a subset of dones)
    timeout_observations: np.ndarray  # (timeouts.sum(), obs_dim): the state each of those ended in
    log_probs: np.ndarray            # (n,) behaviour log-probability of the action
    from_rl: np.ndarray              # (n,) bool: pi_RL chose the action (else pi_HF)
    last_observation: np.ndarray     # (obs_dim,) after the last step
    sequence: int | None = None      # the actor's segment count from 0 in its session (None: not tracked)
    session: int = 0                 # when the actor started, ns (module docstring, "Sessions")


@dataclass(frozen=True)
class FlowControl:
    """How far an actor may run ahead of the learner (module docstring, "Flow control")."""
    window: int = 2               # segments sent and not yet acknowledged (0: no flow control): one in the
                                  # learner's batch and one on the way keeps the actor stepping while it trains
    ack_timeout_s: float = 5.0    # without an acknowledgement for this long, the oldest is presumed lost


@dataclass
class ActorProgress:
    """What the learner has received from one actor (its stats carry it back to the actors)."""
    session: int        # the actor's session of the last segment received
    sequence: int       # that segment's sequence
    steps: int = 0      # steps received from this actor, every session, since the learner (re)started:
                        # a resumed run's actors have the steps before it taken off their guided share
    episodes: int = 0   # episodes those steps ended: a restarted actor's sim numbers its episodes on from them


def progress_from_stats(actor_id: str, actor_ids, received, sessions, actor_steps,
                        actor_episodes) -> ActorProgress | None:
    """What the learner's stats say it received from `actor_id` (None: nothing yet)."""
    if not len(actor_ids) == len(received) == len(sessions) == len(actor_steps) == len(actor_episodes):
        raise ValueError(f"{len(actor_ids)} actor ids for {len(received)} acknowledgements, {len(sessions)} sessions, "
                         f"{len(actor_steps)} step counts and {len(actor_episodes)} episode counts")
    if actor_id not in actor_ids:
        return None
    k = list(actor_ids).index(actor_id)
    return ActorProgress(int(sessions[k]), int(received[k]), int(actor_steps[k]), int(actor_episodes[k]))


class SegmentError(ValueError):
    """A rollout that cannot be learned from; the message says why, `counter` names the statistic."""

    def __init__(self, why: str, counter: str = "bad_rollout"):
        super().__init__(why)
        self.counter = counter


def check_segment(seg: Segment, obs_dim: int, n_actions: int) -> None:
    n = len(seg.actions)
    if n == 0:
        raise SegmentError("empty rollout")
    if seg.observations.shape != (n, obs_dim) or seg.last_observation.shape != (obs_dim,):
        raise SegmentError(f"observations must be {n} x {obs_dim} and the last observation {obs_dim} values, got "
                           f"{seg.observations.shape} and {seg.last_observation.shape}")
    for name in ("rewards", "dones", "timeouts", "log_probs", "from_rl"):
        if len(getattr(seg, name)) != n:
            raise SegmentError(f"{name} has {len(getattr(seg, name))} entries for {n} actions")
    if (seg.timeouts & ~seg.dones).any():
        raise SegmentError("a step timed out without ending its episode")
    if seg.timeout_observations.shape != (int(seg.timeouts.sum()), obs_dim):
        raise SegmentError(f"{int(seg.timeouts.sum())} time-outs need as many final observations of {obs_dim} "
                           f"values, got {seg.timeout_observations.shape}")
    if ((seg.actions < 0) | (seg.actions >= n_actions)).any():
        raise SegmentError(f"actions must be in 0..{n_actions - 1}")
    for name in ("observations", "rewards", "log_probs", "last_observation", "timeout_observations"):
        if not np.isfinite(getattr(seg, name)).all():
            raise SegmentError(f"{name} holds NaN or infinity")


class GuidedActor:
    def __init__(self, actor_index: int, seed: int, hf_policy, rl_policy, guided_steps: int, segment_steps: int,
                 session: int = 0):
        self.actor_index, self.seed, self.session = actor_index, seed, session
        self.hf_policy, self.rl_policy = hf_policy, rl_policy
        self.guided_steps, self.segment_steps = guided_steps, segment_steps
        self.steps = 0
        self.pending = None      # (obs, action, log_prob, from_rl) waiting for its outcome
        self.rows = []           # (obs, action, reward, done, timeout, log_prob, from_rl) of this segment
        self.timeout_observations = []  # where this segment's timed-out episodes were cut (V(s_T) bootstraps)
        self.segments = 0        # segments cut so far: the next one's sequence number
        self.acknowledged = -1   # the last of them the learner has received
        self.segment_version = None  # pi_RL's version when this segment began (set at its first action)

    @property
    def ready(self) -> bool:
        """Both policies hold weights (the learners publish their first version at start)."""
        return self.hf_policy.ready and self.rl_policy.ready

    @property
    def unacknowledged(self) -> int:
        """Segments sent that the learner has not yet acknowledged (flow control, module docstring)."""
        return self.segments - 1 - self.acknowledged

    def acknowledge(self, sequence: int) -> None:
        """The learner has received this actor's segments up to `sequence` (or gave up on them)."""
        self.acknowledged = max(self.acknowledged, min(sequence, self.segments - 1))

    def on_progress(self, progress: ActorProgress) -> None:
        """The learner's account of this actor: acknowledgements of this session's segments."""
        if progress.session == self.session:
            self.acknowledge(progress.sequence)

    def resume(self, progress: ActorProgress | None) -> bool:
        """Before the first action: take up from the actor this one replaces, if the learner has heard
        from an earlier session of this id (module docstring, "Sessions"). True if it took a count."""
        acted = self.pending is not None or self.rows or self.segments
        if acted or progress is None or progress.session >= self.session or progress.steps <= self.steps:
            return False
        self.steps = progress.steps
        return True

    @property
    def guided(self) -> bool:
        return self.steps < self.guided_steps

    def on_state(self, observation: np.ndarray, reward: float, done: bool, timeout: bool, episode: int, step: int):
        """A state from the sim -> (action to take or None when the episode ended, finished segment or None);
        timeout: the episode ended here at the step limit."""
        segment = None
        if self.pending is not None and step > 0:
            obs, action, logp, from_rl = self.pending
            self.rows.append((obs, action, reward, done, done and timeout, logp, from_rl))
            if done and timeout:
                self.timeout_observations.append(np.asarray(observation, np.float32))
            self.pending = None
            if len(self.rows) >= self.segment_steps:
                segment = self._cut(observation)
        if done:
            return None, segment
        policy = self.hf_policy if self.guided else self.rl_policy
        action, _, probs = policy.act(observation, self.seed, episode, step, self.actor_index)
        if self.segment_version is None:
            self.segment_version = self.rl_policy.version
        self.pending = (np.asarray(observation, np.float32), action, float(np.log(max(probs[action], 1e-12))),
                        policy is self.rl_policy)
        self.steps += 1
        return action, segment

    def _cut(self, last_observation: np.ndarray) -> Segment:
        obs, actions, rewards, dones, timeouts, logps, from_rl = zip(*self.rows)
        seg = Segment(actor_id=str(self.actor_index), policy_version=self.segment_version,
                      observations=np.stack(obs), actions=np.asarray(actions, np.int64),
                      rewards=np.asarray(rewards, np.float32), dones=np.asarray(dones, bool),
                      timeouts=np.asarray(timeouts, bool),
                      timeout_observations=np.asarray(self.timeout_observations, np.float32).reshape(
                          len(self.timeout_observations), len(last_observation)),
                      log_probs=np.asarray(logps, np.float32), from_rl=np.asarray(from_rl, bool),
                      last_observation=np.asarray(last_observation, np.float32), sequence=self.segments,
                      session=self.session)
        self.segments += 1
        self.rows, self.timeout_observations = [], []
        self.segment_version = self.rl_policy.version
        return seg
