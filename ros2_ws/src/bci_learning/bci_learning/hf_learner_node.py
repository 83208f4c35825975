"""hf_learner: learns F-hat from `feedback`, publishes versioned weights and stats, and ends
the HF phase at K labels. All learning is hf_learning.HFLearner; this node converts.

Resumed after a crash, it restores its last checkpoint and then re-applies, in their order,
the labels of the first run's MCAP that the checkpoint does not hold: every label the
arbiter passed on counts once, whatever the moment the learner died."""
import torch
from bci_msgs.msg import Feedback, LearnerStats, Phase, Weights
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, run
from bci_sim.tasks import make_env

from .hf_learning import HFConfig, HFLearner, RejectedFeedback, check_feedback
from .nets import claim_checkpoint, load_checkpoint, save_checkpoint
from .run_summary import read_topics
from .weights import message_fields


def weights_message(policy_id: str, version: int, weights) -> Weights:
    names, ndims, shapes, data = message_fields(weights)
    return Weights(policy_id=policy_id, version=version, names=names, ndims=ndims, shapes=shapes, data=data.tolist())


class HFLearnerNode(BciNode):
    def __init__(self):
        super().__init__("hf_learner", ["bad_feedback", "repeated_query", "checkpoint_failed"])
        self.declare_parameter("task", "reaching")
        self.declare_seed()
        self.declare_parameter("run_dir", "")
        self.declare_parameter("checkpoint_every", 50)
        self.declare_parameter("rl_steps", 0)  # > 0: the RL phase follows; 0: the run ends with the HF phase
        self.declare_parameter("resume", "")      # an hf_checkpoint.pt to continue from
        self.declare_parameter("resume_log", "")  # the interrupted run's MCAP: its HF phase goes on here
        config = self.declare_config(HFConfig)
        claim_checkpoint(self.get_parameter("run_dir").value, "hf_checkpoint.pt", self.get_parameter("resume").value)
        env = make_env(self.get_parameter("task").value)
        low, high = env.observation_bounds()
        self.obs_low, self.obs_high, self.n_actions = low, high, env.action_space.n
        self.learner = HFLearner(config, low, high, self.n_actions, self.get_parameter("seed").value,
                                 truth=env.table.optimal)
        self.run_dir = self.get_parameter("run_dir").value
        self.checkpoint_every = self.get_parameter("checkpoint_every").value
        self.seen_queries, self.timeouts, self.done = set(), 0, False
        self.weights_pub = self.create_publisher(Weights, "hf/weights", LATCHED_QOS)
        self.stats_pub = self.create_publisher(LearnerStats, "hf/stats", LATCHED_QOS)
        self.phase_pub = self.create_publisher(Phase, "phase", LATCHED_QOS)
        if self.get_parameter("resume").value:
            checkpoint = load_checkpoint(self.get_parameter("resume").value, "query_ids")
            self.learner.restore(checkpoint)
            self.seen_queries = set(checkpoint["query_ids"].tolist())
        if self.get_parameter("resume_log").value:
            self.replay(self.get_parameter("resume_log").value)
        elif self.get_parameter("resume").value:
            self.done = True  # its phase is over: it only serves pi_HF's weights to the RL actors
        self.create_subscription(Feedback, "feedback", self.on_feedback, STREAM_QOS)
        self.publish()  # the F-hat every actor starts from (version 0 on a new run)

    def replay(self, mcap: str) -> None:
        before = self.learner.labels
        for _, f in read_topics(mcap).get("feedback", []):
            if f.label == Feedback.LABEL_NONE or f.query_id not in self.seen_queries:
                self.take(f)
        self.save_checkpoint()
        self.get_logger().info(f"resumed with {self.learner.labels} labels: {before} from the checkpoint, "
                               f"{self.learner.labels - before} re-applied from {mcap}")
        if self.done:
            self.end_phase("label budget reached before the resume")

    def on_feedback(self, f: Feedback) -> None:
        if not self.take(f):
            return
        self.publish()
        if self.learner.labels % self.checkpoint_every == 0 or self.done:
            self.save_checkpoint()
        if self.done:
            self.end_phase(f"label budget of {self.learner.config.label_budget} reached")

    def take(self, f) -> bool:
        """Apply one feedback message to F-hat; False when it brings no new label."""
        if f.label == Feedback.LABEL_NONE:
            self.timeouts += 1
            return False
        try:
            check_feedback(f.query_id, f.label, f.observation, f.action, self.seen_queries, self.obs_low, self.obs_high,
                           self.n_actions)
        except RejectedFeedback as err:
            self.counters.reject(err.counter, str(err))
            return False
        if self.done:
            return False
        self.seen_queries.add(f.query_id)
        self.learner.add_label(list(f.observation), f.action, f.label, f.state_id)
        budget = self.learner.config.label_budget
        self.done = bool(budget) and self.learner.labels >= budget
        return True

    def end_phase(self, reason: str) -> None:
        rl = self.get_parameter("rl_steps").value > 0
        msg = Phase(phase=Phase.PHASE_RL if rl else Phase.PHASE_DONE, labels=self.learner.labels, reason=reason)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.phase_pub.publish(msg)

    def publish(self) -> None:
        stamp = self.get_clock().now().to_msg()
        w = weights_message("hf", self.learner.version, self.learner.weights())
        w.header.stamp = stamp
        self.weights_pub.publish(w)
        L = self.learner
        s = LearnerStats(learner="hf", version=L.version, labels=L.labels, loss=L.last_loss, done=self.done,
                         purified_size=len(L.purified), purified_accuracy=L.purified_accuracy(),
                         names=["timeouts", "labels_good"], values=[float(self.timeouts), float(L.buffer.labels.sum())])
        s.header.stamp = stamp
        self.stats_pub.publish(s)

    def save_checkpoint(self) -> None:
        """A checkpoint that cannot be written (a full disk) is counted; learning goes on."""
        query_ids = torch.tensor(sorted(self.seen_queries), dtype=torch.int64)
        try:
            save_checkpoint(self.run_dir, "hf_checkpoint.pt", {**self.learner.checkpoint(), "query_ids": query_ids})
        except OSError as err:
            self.counters.fault("checkpoint_failed", str(err))

    def on_shutdown(self) -> None:
        self.save_checkpoint()  # first, so that the last diagnostics count a failure
        super().on_shutdown()


def main(args=None):
    torch.set_num_threads(1)
    run(HFLearnerNode, args)
