"""rl_actor: one of the RL phase's K actors. Acts on its own sim's states with pi_HF for its
share of the guided steps, then pi_RL, and sends its experience to the PPO learner as
Rollout segments. The acting and cutting are rollouts.GuidedActor; this node converts.
It acts in numpy on the learners' weights, so it waits for their first versions; no torch here.
It also waits while `rollout_window` of its segments are unacknowledged in the learner's
stats (rollouts.py, "Flow control"); after `ack_timeout_s` without an acknowledgement it
presumes the oldest lost (counted), so a cut link or a lost stats message cannot stall it.
Its session is its start time: started again mid-run, it goes on from the learner's count of
its steps (rollouts.py, "Sessions"), so it also waits for the learner's first stats."""
import time

import numpy as np
from bci_msgs.msg import Action, LearnerStats, Phase, Rollout, State, Weights
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, finite, run
from rclpy.time import Time

from .policies import HFPolicy, RLPolicy, UniformPolicy
from .ppo_config import PPOConfig
from .rollouts import FlowControl, GuidedActor, progress_from_stats
from .weights import WeightsLayoutError


class RLActorNode(BciNode):
    def __init__(self):
        super().__init__("rl_actor", ["bad_state", "bad_weights", "bad_stats", "presumed_lost"])
        self.declare_seed()
        for name, default, bounds in (("actor_index", 0, {"at_least": 0}), ("actors", 1, {"at_least": 1}),
                                      ("hidden", 32, {"at_least": 1}), ("temperature", 0.1, {"above": 0.0}),
                                      ("guided", True, {}), ("total_steps", PPOConfig.total_steps, {"at_least": 1}),
                                      ("guided_fraction", PPOConfig.guided_fraction, {"at_least": 0.0, "at_most": 1.0}),
                                      ("rollout_steps", PPOConfig.rollout_steps, {"at_least": 1}),
                                      ("start_steps", 0, {"at_least": 0}),
                                      ("rollout_window", FlowControl.window, {"at_least": 0}),
                                      ("ack_timeout_s", FlowControl.ack_timeout_s, {"above": 0.0})):
            self.declare_parameter(name, default, **bounds)
        self.window = self.get_parameter("rollout_window").value
        self.ack_timeout_s = self.get_parameter("ack_timeout_s").value
        p = {n: self.get_parameter(n).value for n in ("seed", "actor_index", "actors", "hidden", "temperature",
                                                       "guided", "total_steps", "guided_fraction", "rollout_steps",
                                                       "start_steps")}
        env = self.declare_task()
        self.obs_dim, n_actions = len(env.observation_bounds()[0]), env.action_space.n
        hf = HFPolicy(self.obs_dim, n_actions, p["hidden"], p["temperature"]) if p["guided"] \
            else UniformPolicy(self.obs_dim, n_actions)
        rl = RLPolicy(self.obs_dim, n_actions, p["hidden"])
        # this actor's share of the guided steps that are left (all of them, unless resumed)
        guided_steps = max(0, int(p["guided_fraction"] * p["total_steps"]) - p["start_steps"]) // p["actors"] \
            if p["guided"] else 0
        self.core = GuidedActor(p["actor_index"], p["seed"], hf, rl, guided_steps,
                                max(1, p["rollout_steps"] // p["actors"]), session=time.time_ns())
        self.actor_id = str(p["actor_index"])
        self.active = False
        self.heard_learner = False  # its stats say whether this actor replaces one of an earlier session
        self.resumed = False        # ... and it did (logged once: the latched stats come in a burst)
        self.waiting = None  # a state that arrived before the RL phase began, before both policies had
                             # weights, or while the window of unacknowledged segments was full
        self.last_progress = time.monotonic()  # the last segment sent or acknowledgement received
        self.weights_stamp = {}  # policy -> publication stamp (ns) of the weights it acts with
        self.action_pub = self.create_publisher(Action, "action", STREAM_QOS)
        self.rollout_pub = self.create_publisher(Rollout, "rollout", STREAM_QOS)
        self.create_subscription(State, "state", self.on_state, STREAM_QOS)
        self.subscribe_phase(self.on_phase)
        self.create_subscription(Weights, "hf/weights", lambda w: self.on_weights(hf, w), LATCHED_QOS)
        self.create_subscription(Weights, "rl/weights", lambda w: self.on_weights(rl, w), LATCHED_QOS)
        self.create_subscription(LearnerStats, "rl/stats", self.on_learner_stats, LATCHED_QOS)
        self.create_timer(min(1.0, self.ack_timeout_s / 2), self.check_acknowledgements)

    def on_phase(self, msg: Phase) -> None:
        self.active = msg.phase == Phase.PHASE_RL
        self.take_waiting()

    @property
    def acting(self) -> bool:
        """The RL phase has begun, the learner was heard, both policies hold weights and the window has room."""
        return self.active and self.heard_learner and self.core.ready and not self.window_full

    @property
    def window_full(self) -> bool:
        return 0 < self.window <= self.core.unacknowledged  # rollout_window 0: no flow control

    def take_waiting(self) -> None:
        if self.acting and self.waiting is not None:
            self.on_state(self.waiting)

    def on_weights(self, policy, w: Weights) -> None:
        # the newest published, not the highest version: a learner resumed from its checkpoint
        # goes back to that version, and rollouts of a version it has not published are refused
        stamp = Time.from_msg(w.header.stamp).nanoseconds
        if stamp <= self.weights_stamp.get(policy, -1):
            return
        try:
            policy.load(w.version, w.names, w.ndims, w.shapes, w.data)
        except (WeightsLayoutError, ValueError) as err:
            self.counters.reject("bad_weights", f"{w.policy_id} version {w.version}: {err}; keeping version "
                                                f"{policy.version}")
            return
        self.weights_stamp[policy] = stamp
        self.take_waiting()

    def on_learner_stats(self, msg: LearnerStats) -> None:
        try:
            progress = progress_from_stats(self.actor_id, msg.actor_ids, msg.received, msg.sessions, msg.actor_steps,
                                           msg.actor_episodes)
        except ValueError as err:
            self.counters.reject("bad_stats", f"rl/stats version {msg.version}: {err}")
            return
        if self.core.resume(progress) and not self.resumed:
            self.resumed = True
            self.get_logger().warning(
                f"restarted: going on from the learner's count of actor {self.actor_id}'s steps ({progress.steps} "
                f"or more); pi_HF acts for {max(0, self.core.guided_steps - progress.steps)} more at most")
        before = self.core.acknowledged
        if progress is not None:
            self.core.on_progress(progress)
        if self.core.acknowledged > before or not self.heard_learner:
            self.heard_learner = True
            self.last_progress = time.monotonic()
            self.take_waiting()

    def check_acknowledgements(self) -> None:
        if not (self.active and self.window_full) or time.monotonic() - self.last_progress < self.ack_timeout_s:
            return
        self.counters.add("presumed_lost")
        self.get_logger().warning(f"no acknowledgement of segment {self.core.acknowledged + 1} in "
                                  f"{self.ack_timeout_s:g} s: presumed lost, sending on")
        self.core.acknowledge(self.core.acknowledged + 1)
        self.last_progress = time.monotonic()
        self.take_waiting()

    def on_state(self, s: State) -> None:
        if len(s.observation) != self.obs_dim or not finite(s.observation) or not np.isfinite(s.reward):
            self.counters.reject("bad_state", f"episode {s.episode} step {s.step}: observation must be "
                                              f"{self.obs_dim} finite values and the reward finite")
            return
        if not self.acting:
            self.waiting = s
            return
        self.waiting = None
        action, segment = self.core.on_state(np.asarray(s.observation, np.float32), s.reward, s.done,
                                             s.outcome == State.OUTCOME_TIMEOUT, s.episode, s.step)
        if segment is not None:
            msg = rollout_message(segment)
            msg.header.stamp = self.get_clock().now().to_msg()
            self.rollout_pub.publish(msg)
            self.last_progress = time.monotonic()
        if action is not None:
            msg = Action(episode=s.episode, step=s.step, action=int(action), queried=False, pace_s=0.0,
                         policy_id="rl" if self.core.pending[3] else "hf",
                         policy_version=self.core.rl_policy.version)
            msg.header.stamp = self.get_clock().now().to_msg()
            self.action_pub.publish(msg)


def rollout_message(seg) -> Rollout:
    return Rollout(actor_id=seg.actor_id, policy_version=seg.policy_version, sequence=seg.sequence, session=seg.session,
                   obs_dim=seg.observations.shape[1],
                   observations=seg.observations.ravel().tolist(), actions=bytes(seg.actions.astype(np.uint8)),
                   rewards=seg.rewards.tolist(), dones=seg.dones.tolist(), timeouts=seg.timeouts.tolist(),
                   timeout_observations=seg.timeout_observations.ravel().tolist(), log_probs=seg.log_probs.tolist(),
                   behaviour=["rl" if r else "hf" for r in seg.from_rl],
                   last_observation=seg.last_observation.tolist())


def main(args=None):
    run(RLActorNode, args)
