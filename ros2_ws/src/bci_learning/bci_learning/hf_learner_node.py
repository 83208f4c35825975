"""hf_learner: learns F-hat from `feedback`, publishes versioned weights and stats, and ends
the HF phase at K labels. All learning is hf_learning.HFLearner; this node converts.

Resumed after a crash, it restores its last checkpoint and then re-applies, in their order,
the labels of the first run's MCAP that the checkpoint does not hold: every label the
arbiter passed on counts once, whatever the moment the learner died."""
import torch
from bci_msgs.msg import Feedback, LearnerStats
from bci_sim.node_utils import STREAM_QOS, phase_after_hf, run

from .hf_learning import HFConfig, HFLearner, RejectedFeedback, check_feedback
from .learner_node import LearnerNode
from .nets import load_checkpoint
from .run_summary import read_topics


class HFLearnerNode(LearnerNode):
    def __init__(self):
        super().__init__("hf_learner", "hf", "hf_checkpoint.pt", checkpoint_every=50,  # labels
                         counters=["bad_feedback", "repeated_query"])
        # > 0: the RL phase follows; 0: the run ends with the HF phase
        self.declare_parameter("rl_steps", 0, at_least=0)
        self.declare_parameter("resume_log", "")  # the interrupted run's MCAP: its HF phase goes on here
        self.declare_parameter("serve_only", False)  # a resumed RL phase: pi_HF's weights for the actors, no labels
        config = self.declare_config(HFConfig)
        low, high = self.env.observation_bounds()
        self.obs_low, self.obs_high, self.n_actions = low, high, self.env.action_space.n
        self.learner = HFLearner(config, low, high, self.n_actions, self.get_parameter("seed").value,
                                 truth=self.env.table.optimal)
        self.seen_queries, self.timeouts, self.done = set(), 0, self.get_parameter("serve_only").value
        if self.resume:
            checkpoint = load_checkpoint(self.resume, "query_ids")
            self.learner.restore(checkpoint)
            self.seen_queries = set(checkpoint["query_ids"].tolist())
        if self.get_parameter("resume_log").value:
            self.replay(self.get_parameter("resume_log").value)
        self.create_subscription(Feedback, "feedback", self.on_feedback, STREAM_QOS)
        self.publish()  # the F-hat every actor starts from (version 0 on a new run)

    def replay(self, mcap: str) -> None:
        before = self.learner.labels
        for _, f in read_topics(mcap, topics=("feedback",)).get("feedback", []):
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
        self.publish_phase(phase_after_hf(self.get_parameter("rl_steps").value), reason, labels=self.learner.labels)

    def publish(self) -> None:
        stamp = self.get_clock().now().to_msg()
        self.publish_weights(stamp)
        L = self.learner
        s = LearnerStats(learner="hf", version=L.version, labels=L.labels, loss=L.last_loss, done=self.done,
                         purified_size=len(L.purified), purified_accuracy=L.purified_accuracy(),
                         label_accuracy=L.label_accuracy(),
                         names=["timeouts", "labels_good"], values=[float(self.timeouts), float(L.buffer.labels.sum())])
        s.header.stamp = stamp
        self.stats_pub.publish(s)

    def checkpoint(self) -> dict:
        return {**self.learner.checkpoint(), "query_ids": torch.tensor(sorted(self.seen_queries), dtype=torch.int64)}


def main(args=None):
    torch.set_num_threads(1)
    run(HFLearnerNode, args)
