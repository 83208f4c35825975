"""actor: proposes an action for every new state from the current policy, and proposes
again for the waiting state whenever new weights arrive (the first ones too: until the
learner's first version arrives, a state waits). Acts in numpy: no torch in this process."""
import numpy as np
from bci_msgs.msg import Proposal, State, Weights
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, finite, run

from .policies import POLICIES
from .weights import WeightsLayoutError


class ActorNode(BciNode):
    def __init__(self):
        super().__init__("actor", ["bad_state", "bad_weights"])
        env = self.declare_task()
        self.declare_seed()
        self.declare_parameter("policy", "hf", one_of=tuple(POLICIES))
        self.declare_parameter("hidden", 32, at_least=1)
        self.declare_parameter("temperature", 0.1, above=0.0)
        self.seed = self.get_parameter("seed").value
        self.obs_dim = len(env.observation_bounds()[0])
        self.policy = POLICIES[self.get_parameter("policy").value](
            self.obs_dim, env.action_space.n, hidden=self.get_parameter("hidden").value,
            temperature=self.get_parameter("temperature").value)
        self.latest = None  # the newest state that is waiting for an action
        self.pub = self.create_publisher(Proposal, "proposal", STREAM_QOS)
        self.create_subscription(State, "state", self.on_state, STREAM_QOS)
        self.create_subscription(Weights, f"{self.policy.policy_id}/weights", self.on_weights, LATCHED_QOS)

    def on_state(self, s: State) -> None:
        if len(s.observation) != self.obs_dim or not finite(s.observation):
            self.counters.reject("bad_state", f"episode {s.episode} step {s.step}: observation must be "
                                              f"{self.obs_dim} finite values, got {list(s.observation)[:12]}")
            return
        self.latest = None if s.done else s
        if self.latest is not None and self.policy.ready:
            self.propose(s)

    def on_weights(self, w: Weights) -> None:
        if w.version <= self.policy.version and w.version != 0:
            return
        try:
            self.policy.load(w.version, w.names, w.ndims, w.shapes, w.data)
        except (WeightsLayoutError, ValueError) as err:
            self.counters.reject("bad_weights", f"{w.policy_id} version {w.version}: {err}; keeping version "
                                                f"{self.policy.version}")
            return
        if self.latest is not None:
            self.propose(self.latest)

    def propose(self, s: State) -> None:
        action, confidence, probs = self.policy.act(np.asarray(s.observation, np.float32), self.seed, s.episode, s.step)
        msg = Proposal(episode=s.episode, step=s.step, action=action, confidence=float(confidence),
                       probs=[float(p) for p in probs], policy_id=self.policy.policy_id,
                       policy_version=self.policy.version)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(msg)


def main(args=None):
    run(ActorNode, args)
