"""evaluator: greedy pi_HF (every `eval_every` labels) and greedy pi_RL (every `eval_every_rl`
PPO updates) from every start cell -> `eval`, so a run's MCAP holds both SPL curves."""
from bci_msgs.msg import Evaluation, LearnerStats, Weights
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, run
from bci_sim.tasks import make_env

from .policies import HFPolicy, RLPolicy
from .weights import WeightsLayoutError


class EvaluatorNode(BciNode):
    def __init__(self):
        super().__init__("evaluator", ["bad_weights"])
        self.declare_parameter("task", "reaching")
        self.declare_parameter("eval_every", 10)
        self.declare_parameter("eval_every_rl", 10)
        self.declare_parameter("hidden", 32)
        self.env = make_env(self.get_parameter("task").value)
        bounds, n = self.env.observation_bounds(), self.env.action_space.n
        hidden = self.get_parameter("hidden").value
        self.policies = {"hf": HFPolicy(*bounds, n, hidden), "rl": RLPolicy(*bounds, n, hidden)}
        self.every = {"hf": self.get_parameter("eval_every").value, "rl": self.get_parameter("eval_every_rl").value}
        self.rl_steps = 0  # RL steps behind the newest pi_RL weights, from rl/stats
        self.pub = self.create_publisher(Evaluation, "eval", STREAM_QOS)
        self.create_subscription(Weights, "hf/weights", lambda w: self.on_weights("hf", w), LATCHED_QOS)
        self.create_subscription(Weights, "rl/weights", lambda w: self.on_weights("rl", w), LATCHED_QOS)
        self.create_subscription(LearnerStats, "rl/stats", self.on_rl_stats, LATCHED_QOS)

    def on_rl_stats(self, s: LearnerStats) -> None:
        self.rl_steps = int(s.steps)

    def on_weights(self, policy_id: str, w: Weights) -> None:
        if w.version % self.every[policy_id]:
            return
        policy = self.policies[policy_id]
        try:
            policy.load(w.version, w.names, w.ndims, w.shapes, w.data)
        except WeightsLayoutError as err:
            self.counters.reject("bad_weights", f"{policy_id} version {w.version}: {err}")
            return
        result = self.env.evaluate(policy.greedy)
        msg = Evaluation(policy_id=policy_id, version=w.version, n_starts=result["n_starts"],
                         spl=result["spl"], success_rate=result["success_rate"])
        if policy_id == "hf":
            msg.labels = w.version
        else:
            msg.steps = self.rl_steps
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(msg)


def main(args=None):
    run(EvaluatorNode, args)
