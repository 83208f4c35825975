"""evaluator: greedy pi_HF from every start cell after each `eval_every` labels -> `eval`."""
from bci_msgs.msg import Evaluation, Weights
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, run
from bci_sim.tasks import make_env

from .policies import HFPolicy
from .weights import WeightsLayoutError


class EvaluatorNode(BciNode):
    def __init__(self):
        super().__init__("evaluator", ["bad_weights"])
        self.declare_parameter("task", "reaching")
        self.declare_parameter("eval_every", 10)
        self.declare_parameter("hidden", 32)
        self.env = make_env(self.get_parameter("task").value)
        self.policy = HFPolicy(*self.env.observation_bounds(), self.env.action_space.n, self.get_parameter("hidden").value)
        self.eval_every = self.get_parameter("eval_every").value
        self.pub = self.create_publisher(Evaluation, "eval", STREAM_QOS)
        self.create_subscription(Weights, "hf/weights", self.on_weights, LATCHED_QOS)

    def on_weights(self, w: Weights) -> None:
        if w.version % self.eval_every:
            return
        try:
            self.policy.load(w.version, w.names, w.ndims, w.shapes, w.data)
        except WeightsLayoutError as err:
            self.counters.reject("bad_weights", f"hf version {w.version}: {err}")
            return
        result = self.env.evaluate(self.policy.greedy)
        msg = Evaluation(policy_id="hf", version=w.version, labels=w.version, n_starts=result["n_starts"],
                         spl=result["spl"], success_rate=result["success_rate"])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(msg)


def main(args=None):
    run(EvaluatorNode, args)
