"""What hf_learner and ppo_learner share: the task, seed and run directory they work in, a
checkpoint file of their own there (resumable, never written over by a second learner started
by hand), and their latched weights, stats and phase topics. Each learner's node adds only how
its input becomes core calls."""
from bci_msgs.msg import LearnerStats, Phase, Weights
from bci_sim.node_utils import LATCHED_QOS, BciNode

from .nets import claim_checkpoint, save_checkpoint
from .weights import message_fields


def weights_message(policy_id: str, version: int, weights) -> Weights:
    names, ndims, shapes, data = message_fields(weights)
    return Weights(policy_id=policy_id, version=version, names=names, ndims=ndims, shapes=shapes, data=data.tolist())


class LearnerNode(BciNode):
    """`learner` (set by the subclass) is the core: it has version, weights(), checkpoint()."""

    def __init__(self, name: str, policy_id: str, checkpoint_name: str, checkpoint_every: int, counters):
        super().__init__(name, [*counters, "checkpoint_failed"])
        self.env = self.declare_task()
        self.declare_seed()
        self.declare_parameter("run_dir", "")
        self.declare_parameter("checkpoint_every", checkpoint_every, at_least=1)
        self.declare_parameter("resume", "")  # a checkpoint of this learner's to continue from
        self.run_dir = self.get_parameter("run_dir").value
        self.resume = self.get_parameter("resume").value
        self.checkpoint_every = self.get_parameter("checkpoint_every").value
        self.policy_id, self.checkpoint_name = policy_id, checkpoint_name
        claim_checkpoint(self.run_dir, checkpoint_name, self.resume)
        self.weights_pub = self.create_publisher(Weights, f"{policy_id}/weights", LATCHED_QOS)
        self.stats_pub = self.create_publisher(LearnerStats, f"{policy_id}/stats", LATCHED_QOS)
        self.phase_pub = self.create_publisher(Phase, "phase", LATCHED_QOS)

    def checkpoint(self) -> dict:
        return self.learner.checkpoint()

    def save_checkpoint(self) -> None:
        """A checkpoint that cannot be written (a full disk) is counted; learning goes on."""
        try:
            save_checkpoint(self.run_dir, self.checkpoint_name, self.checkpoint())
        except OSError as err:
            self.counters.fault("checkpoint_failed", str(err))

    def publish_weights(self, stamp) -> None:
        w = weights_message(self.policy_id, self.learner.version, self.learner.weights())
        w.header.stamp = stamp
        self.weights_pub.publish(w)

    def publish_phase(self, phase: int, reason: str, labels: int = 0) -> None:
        msg = Phase(phase=phase, labels=labels, reason=reason)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.phase_pub.publish(msg)

    def on_shutdown(self) -> None:
        self.save_checkpoint()  # first, so that the last diagnostics count a failure
        super().on_shutdown()
