"""rl_actor: one of the RL phase's K actors. Acts on its own sim's states with pi_HF for its
share of the guided steps, then pi_RL, and sends its experience to the PPO learner as
Rollout segments. The acting and cutting are rollouts.GuidedActor; this node converts.
It acts in numpy on the learners' weights, so it waits for their first versions; no torch here."""
import numpy as np
from bci_msgs.msg import Action, Phase, Rollout, State, Weights
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, finite, run
from bci_sim.tasks import make_env

from .policies import HFPolicy, RLPolicy, UniformPolicy
from .ppo_config import PPOConfig
from .rollouts import GuidedActor
from .weights import WeightsLayoutError


class RLActorNode(BciNode):
    def __init__(self):
        super().__init__("rl_actor", ["bad_state", "bad_weights"])
        for name, default in (("task", "reaching"), ("seed", 0), ("actor_index", 0), ("actors", 1), ("hidden", 32),
                              ("temperature", 0.1), ("guided", True), ("total_steps", PPOConfig.total_steps),
                              ("guided_fraction", PPOConfig.guided_fraction),
                              ("rollout_steps", PPOConfig.rollout_steps), ("start_steps", 0)):
            self.declare_parameter(name, default)
        p = {n: self.get_parameter(n).value for n in ("task", "seed", "actor_index", "actors", "hidden", "temperature",
                                                       "guided", "total_steps", "guided_fraction", "rollout_steps",
                                                       "start_steps")}
        env = make_env(p["task"])
        self.obs_dim, n_actions = len(env.observation_bounds()[0]), env.action_space.n
        hf = HFPolicy(self.obs_dim, n_actions, p["hidden"], p["temperature"]) if p["guided"] \
            else UniformPolicy(self.obs_dim, n_actions)
        rl = RLPolicy(self.obs_dim, n_actions, p["hidden"])
        # this actor's share of the guided steps that are left (all of them, unless resumed)
        guided_steps = max(0, int(p["guided_fraction"] * p["total_steps"]) - p["start_steps"]) // p["actors"] \
            if p["guided"] else 0
        self.core = GuidedActor(p["actor_index"], p["seed"], hf, rl, guided_steps,
                                max(1, p["rollout_steps"] // p["actors"]))
        self.actor_id = str(p["actor_index"])
        self.active = False
        self.waiting = None  # a state that arrived before the RL phase began or before both policies had weights
        self.action_pub = self.create_publisher(Action, "action", STREAM_QOS)
        self.rollout_pub = self.create_publisher(Rollout, "rollout", STREAM_QOS)
        self.create_subscription(State, "state", self.on_state, STREAM_QOS)
        self.create_subscription(Phase, "phase", self.on_phase, LATCHED_QOS)
        self.create_subscription(Weights, "hf/weights", lambda w: self.on_weights(hf, w), LATCHED_QOS)
        self.create_subscription(Weights, "rl/weights", lambda w: self.on_weights(rl, w), LATCHED_QOS)

    def on_phase(self, msg: Phase) -> None:
        self.active = msg.phase == Phase.PHASE_RL
        self.take_waiting()

    @property
    def acting(self) -> bool:
        """The RL phase has begun and both policies hold weights."""
        return self.active and self.core.ready

    def take_waiting(self) -> None:
        if self.acting and self.waiting is not None:
            self.on_state(self.waiting)

    def on_weights(self, policy, w: Weights) -> None:
        if w.version <= policy.version and w.version != 0:
            return
        try:
            policy.load(w.version, w.names, w.ndims, w.shapes, w.data)
        except (WeightsLayoutError, ValueError) as err:
            self.counters.reject("bad_weights", f"{w.policy_id} version {w.version}: {err}; keeping version "
                                                f"{policy.version}")
            return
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
            self.rollout_pub.publish(rollout_message(segment))
        if action is not None:
            msg = Action(episode=s.episode, step=s.step, action=int(action), queried=False, pace_s=0.0,
                         policy_id="rl" if self.core.pending[3] else "hf",
                         policy_version=self.core.rl_policy.version)
            msg.header.stamp = self.get_clock().now().to_msg()
            self.action_pub.publish(msg)


def rollout_message(seg) -> Rollout:
    return Rollout(actor_id=seg.actor_id, policy_version=seg.policy_version, sequence=seg.sequence,
                   obs_dim=seg.observations.shape[1],
                   observations=seg.observations.ravel().tolist(), actions=bytes(seg.actions.astype(np.uint8)),
                   rewards=seg.rewards.tolist(), dones=seg.dones.tolist(), timeouts=seg.timeouts.tolist(),
                   timeout_observations=seg.timeout_observations.ravel().tolist(), log_probs=seg.log_probs.tolist(),
                   behaviour=["rl" if r else "hf" for r in seg.from_rl],
                   last_observation=seg.last_observation.tolist())


def main(args=None):
    run(RLActorNode, args)
