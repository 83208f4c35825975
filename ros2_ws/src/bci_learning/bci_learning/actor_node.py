"""actor: proposes an action for every new state from the current policy."""
import numpy as np
from bci_msgs.msg import Proposal, State
from bci_sim.node_utils import STREAM_QOS, BciNode, finite, run

from .policies import POLICIES


class ActorNode(BciNode):
    def __init__(self):
        super().__init__("actor", ["bad_state"])
        self.declare_parameter("seed", 0)
        self.declare_parameter("policy", "uniform")
        self.declare_parameter("n_actions", 6)
        self.declare_parameter("obs_dim", 9)
        self.seed = self.get_parameter("seed").value
        self.obs_dim = self.get_parameter("obs_dim").value
        self.policy = POLICIES[self.get_parameter("policy").value](self.get_parameter("n_actions").value)
        self.pub = self.create_publisher(Proposal, "proposal", STREAM_QOS)
        self.create_subscription(State, "state", self.on_state, STREAM_QOS)

    def on_state(self, s: State) -> None:
        if len(s.observation) != self.obs_dim or not finite(s.observation):
            self.counters.reject("bad_state", f"episode {s.episode} step {s.step}: observation must be "
                                              f"{self.obs_dim} finite values, got {list(s.observation)[:12]}")
            return
        if s.done:
            return
        action, confidence, probs = self.policy.act(np.asarray(s.observation, np.float32), self.seed, s.episode, s.step)
        msg = Proposal(episode=s.episode, step=s.step, action=action, confidence=float(confidence),
                       probs=[float(p) for p in probs], policy_id=self.policy.policy_id,
                       policy_version=self.policy.version)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(msg)


def main(args=None):
    run(ActorNode, args)
