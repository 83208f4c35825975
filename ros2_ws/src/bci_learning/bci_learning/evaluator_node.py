"""evaluator: greedy pi_HF (every `eval_every` labels) and greedy pi_RL (every `eval_every_rl`
PPO updates) from every start cell -> `eval`, so a run's MCAP holds both SPL curves; also the
version each learner ended its phase with (its stats say done), so that a curve ends at the
policy the learner left."""
from bci_msgs.msg import Evaluation, LearnerStats, Weights
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, run

from .policies import HFPolicy, RLPolicy
from .weights import WeightsLayoutError


class EvaluatorNode(BciNode):
    def __init__(self):
        super().__init__("evaluator", ["bad_weights"])
        self.env = self.declare_task()
        self.declare_parameter("eval_every", 10, at_least=1)
        self.declare_parameter("eval_every_rl", 10, at_least=1)
        self.declare_parameter("hidden", 32, at_least=1)
        obs_dim, n = len(self.env.observation_bounds()[0]), self.env.action_space.n
        hidden = self.get_parameter("hidden").value
        self.policies = {"hf": HFPolicy(obs_dim, n, hidden), "rl": RLPolicy(obs_dim, n, hidden)}
        self.every = {"hf": self.get_parameter("eval_every").value, "rl": self.get_parameter("eval_every_rl").value}
        self.rl_steps = {}     # pi_RL version -> RL steps behind it, from rl/stats
        self.waiting = {}      # pi_RL version -> its Evaluation, until rl/stats says its steps
        self.latest = {}       # policy id -> its newest Weights
        self.final = {}        # policy id -> the version its learner ended its phase with
        self.judged = set()    # (policy id, version) evaluated
        self.pub = self.create_publisher(Evaluation, "eval", STREAM_QOS)
        for policy_id in self.policies:
            self.create_subscription(Weights, f"{policy_id}/weights", lambda w, p=policy_id: self.on_weights(p, w),
                                     LATCHED_QOS)
            self.create_subscription(LearnerStats, f"{policy_id}/stats", lambda s, p=policy_id: self.on_stats(p, s),
                                     LATCHED_QOS)

    def on_stats(self, policy_id: str, s: LearnerStats) -> None:
        # weights and stats travel on two topics, so either may come first
        if policy_id == "rl":
            self.rl_steps[s.version] = int(s.steps)
            if s.version in self.waiting:
                self.publish(self.waiting.pop(s.version), int(s.steps))
        if s.done:
            self.final[policy_id] = s.version
            w = self.latest.get(policy_id)
            if w is not None and w.version == s.version:
                self.judge(policy_id, w)

    def on_weights(self, policy_id: str, w: Weights) -> None:
        self.latest[policy_id] = w
        if w.version % self.every[policy_id] == 0 or w.version == self.final.get(policy_id):
            self.judge(policy_id, w)

    def judge(self, policy_id: str, w: Weights) -> None:
        if (policy_id, w.version) in self.judged:
            return
        policy = self.policies[policy_id]
        try:
            policy.load(w.version, w.names, w.ndims, w.shapes, w.data)
        except WeightsLayoutError as err:
            self.counters.reject("bad_weights", f"{policy_id} version {w.version}: {err}")
            return
        self.judged.add((policy_id, w.version))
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
