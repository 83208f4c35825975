"""evaluator: greedy pi_HF (every `eval_every` labels) and greedy pi_RL (every `eval_every_rl`
PPO updates) from every start cell -> `eval`, so a run's MCAP holds both SPL curves."""
from bci_msgs.msg import Evaluation, LearnerStats, Weights
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, run

from .policies import HFPolicy, RLPolicy
from .weights import WeightsLayoutError


class EvaluatorNode(BciNode):
    def __init__(self):
        super().__init__("evaluator", ["bad_weights"])
        self.env = self.declare_task()
        self.declare_parameter("eval_every", 10)
        self.declare_parameter("eval_every_rl", 10)
        self.declare_parameter("hidden", 32)
        obs_dim, n = len(self.env.observation_bounds()[0]), self.env.action_space.n
        hidden = self.get_parameter("hidden").value
        self.policies = {"hf": HFPolicy(obs_dim, n, hidden), "rl": RLPolicy(obs_dim, n, hidden)}
        self.every = {"hf": self.get_parameter("eval_every").value, "rl": self.get_parameter("eval_every_rl").value}
        self.rl_steps = {}     # pi_RL version -> RL steps behind it, from rl/stats
        self.waiting = {}      # pi_RL version -> its Evaluation, until rl/stats says its steps
        self.pub = self.create_publisher(Evaluation, "eval", STREAM_QOS)
        self.create_subscription(Weights, "hf/weights", lambda w: self.on_weights("hf", w), LATCHED_QOS)
        self.create_subscription(Weights, "rl/weights", lambda w: self.on_weights("rl", w), LATCHED_QOS)
        self.create_subscription(LearnerStats, "rl/stats", self.on_rl_stats, LATCHED_QOS)

    def on_rl_stats(self, s: LearnerStats) -> None:
        # weights and stats travel on two topics, so either may come first
        self.rl_steps[s.version] = int(s.steps)
        if s.version in self.waiting:
            self.publish(self.waiting.pop(s.version), int(s.steps))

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
            self.publish(msg)
        elif w.version in self.rl_steps or w.version == 0:
            self.publish(msg, self.rl_steps.get(w.version, 0))
        else:
            self.waiting[w.version] = msg

    def publish(self, msg: Evaluation, steps: int = 0) -> None:
        msg.steps = steps
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(msg)


def main(args=None):
    run(EvaluatorNode, args)
