"""ppo_learner: PPO with self-imitation on the rollouts of any number of actors; broadcasts
versioned pi_RL weights and ends the run at t_RL steps. All learning is ppo.PPOLearner."""
import numpy as np
import torch
from bci_msgs.msg import LearnerStats, Phase, Rollout
from bci_sim.node_utils import STREAM_QOS, run

from .learner_node import LearnerNode
from .nets import load_checkpoint
from .ppo import PPOConfig, PPOLearner
from .rollouts import Segment, SegmentError


def segment_from_message(msg: Rollout) -> Segment:
    """Rollout -> Segment; shapes are checked by rollouts.check_segment, not trusted."""
    n, dim = len(msg.actions), int(msg.obs_dim)
    obs = np.asarray(msg.observations, np.float32)
    ends = np.asarray(msg.timeout_observations, np.float32)
    if dim == 0 or obs.size != n * dim or ends.size % dim:
        raise SegmentError(f"{obs.size} observation values for {n} steps of {dim}, {ends.size} final ones")
    return Segment(actor_id=msg.actor_id, policy_version=int(msg.policy_version), sequence=int(msg.sequence),
                   session=int(msg.session),
                   observations=obs.reshape(n, dim),
                   actions=np.frombuffer(bytes(msg.actions), np.uint8).astype(np.int64),
                   rewards=np.asarray(msg.rewards, np.float32), dones=np.asarray(msg.dones, bool),
                   timeouts=np.asarray(msg.timeouts, bool), timeout_observations=ends.reshape(-1, dim),
                   log_probs=np.asarray(msg.log_probs, np.float32),
                   from_rl=np.asarray([b == "rl" for b in msg.behaviour], bool),
                   last_observation=np.asarray(msg.last_observation, np.float32))


class PPOLearnerNode(LearnerNode):
    def __init__(self):
        super().__init__("ppo_learner", "rl", "rl_checkpoint.pt", checkpoint_every=20,  # updates
                         counters=["bad_rollout", "repeated_rollout"])
        config = self.declare_config(PPOConfig)
        self.learner = PPOLearner(config, *self.env.observation_bounds(), self.env.action_space.n,
                                  self.get_parameter("seed").value)
        if self.resume:
            self.learner.restore(load_checkpoint(self.resume))
            self.get_logger().info(f"resumed at version {self.learner.version}, {self.learner.steps} steps")
        self.done = False
        self.create_subscription(Rollout, "rollout", self.on_rollout, STREAM_QOS)
        self.publish()

    def on_rollout(self, msg: Rollout) -> None:
        if self.done:
            return
        restarts = self.learner.restarts
        try:
            updated = self.learner.add(segment_from_message(msg))
        except SegmentError as err:
            self.counters.reject(err.counter, f"actor {msg.actor_id}: {err}")
            updated = False
        if self.learner.restarts > restarts:  # counted even when the restarted actor's first rollout is refused
            self.get_logger().warning(f"actor {msg.actor_id} restarted (session {msg.session}): its rollouts "
                                      f"are numbered from 0 again, its open episode is dropped")
        if not updated:
            return
        self.done = self.learner.steps >= self.learner.config.total_steps
        self.publish()
        if self.learner.version % self.checkpoint_every == 0 or self.done:
            self.save_checkpoint()
        if self.done:
            self.publish_phase(Phase.PHASE_DONE, f"t_RL of {self.learner.config.total_steps} steps reached")

    def publish(self) -> None:
        stamp = self.get_clock().now().to_msg()
        names = sorted(self.learner.stats)
        actors = self.learner.actors
        s = LearnerStats(learner="rl", version=self.learner.version, steps=self.learner.steps, done=self.done,
                         loss=float(self.learner.stats.get("policy_loss", float("nan"))),
                         purified_accuracy=float("nan"), label_accuracy=float("nan"),
                         names=names, values=[float(self.learner.stats[n]) for n in names],
                         actor_ids=list(actors), received=[p.sequence for p in actors.values()],
                         sessions=[p.session for p in actors.values()], actor_steps=[p.steps for p in actors.values()],
                         actor_episodes=[p.episodes for p in actors.values()])
        s.header.stamp = stamp
        self.stats_pub.publish(s)  # before the weights: the evaluator labels them with these steps
        self.publish_weights(stamp)


def main(args=None):
    torch.set_num_threads(1)
    run(PPOLearnerNode, args)
