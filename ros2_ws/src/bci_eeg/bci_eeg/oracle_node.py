"""oracle: answers every query on `query` with a noisy ground-truth label on `feedback_raw`.

It stands where the EEG decoder stands; downstream nodes cannot tell them apart.
"""
from bci_msgs.msg import Feedback, Query
from bci_sim.node_utils import STREAM_QOS, BciNode, run, seconds

from .oracle import NoisyOracle


class OracleNode(BciNode):
    def __init__(self):
        super().__init__("oracle", ["bad_query"])
        self.good = self.declare_task().table.optimal
        self.declare_seed()
        self.declare_parameter("accuracy", 0.7)
        self.oracle = NoisyOracle(self.good, self.get_parameter("accuracy").value, self.get_parameter("seed").value)
        self.pub = self.create_publisher(Feedback, "feedback_raw", STREAM_QOS)
        self.create_subscription(Query, "query", self.on_query, STREAM_QOS)

    def on_query(self, q: Query) -> None:
        try:
            j = self.oracle.judge(q.query_id, q.state_id, q.action)
        except ValueError as err:
            self.counters.reject("bad_query", f"query {q.query_id}: {err}")
            return
        self.counters.add("truth_good" if j.truth else "truth_bad")
        msg = Feedback(query_id=q.query_id, label=j.label, probability=j.probability, source="oracle",
                       episode=q.episode, step=q.step, state_id=q.state_id, observation=q.observation,
                       action=q.action)
        now = self.get_clock().now()
        msg.header.stamp = now.to_msg()
        msg.latency_s = max(0.0, now.nanoseconds * 1e-9 - seconds(q.onset))
        self.pub.publish(msg)


def main(args=None):
    run(OracleNode, args)
