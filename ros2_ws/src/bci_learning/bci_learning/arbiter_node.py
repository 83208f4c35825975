"""arbiter: gates proposals by confidence, asks for feedback, passes labels on.

All decisions are made by gating.Arbiter; this node only converts messages.
"""
import math

from bci_msgs.msg import Action, Feedback, LearnerStats, MotionOnset, Phase, Proposal, Query, State
from bci_sim.node_utils import LATCHED_QOS, STREAM_QOS, BciNode, phase_after_hf, run, seconds
from rclpy.time import Time

from . import gating


class ArbiterNode(BciNode):
    def __init__(self):
        super().__init__("arbiter", ["bad_state", "bad_proposal", "stale_proposal", "unknown_query", "bad_feedback",
                                     "unknown_onset"])
        self.declare_parameter("rl_steps", 0, at_least=0)  # > 0: the RL phase follows the HF phase
        self.declare_parameter("first_query_id", 0, at_least=0)  # a resumed run goes on with the first run's numbering
        config = self.declare_config(gating.GateConfig)
        config.validate()
        self.gate = gating.Arbiter(config, queries=self.get_parameter("first_query_id").value)
        self.action_pub = self.create_publisher(Action, "action", STREAM_QOS)
        self.query_pub = self.create_publisher(Query, "query", STREAM_QOS)
        self.feedback_pub = self.create_publisher(Feedback, "feedback", STREAM_QOS)
        self.phase_pub = self.create_publisher(Phase, "phase", LATCHED_QOS)
        self.stats_pub = self.create_publisher(LearnerStats, "arbiter/stats", LATCHED_QOS)
        self.create_subscription(State, "state", self.on_state, STREAM_QOS)
        self.create_subscription(Proposal, "proposal", self.on_proposal, STREAM_QOS)
        self.create_subscription(Feedback, "feedback_raw", self.on_feedback_raw, STREAM_QOS)
        self.create_subscription(MotionOnset, "onset", self.on_onset, STREAM_QOS)
        self.create_subscription(LearnerStats, "hf/stats", self.on_learner, LATCHED_QOS)
        self.subscribe_phase(self.on_phase)
        self.create_timer(0.02, lambda: self.apply(self.gate.on_tick, self.now()))
        self.create_timer(0.5, self.publish_stats)

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def apply(self, call, *args) -> None:
        try:
            effects = call(*args)
        except gating.Rejected as err:
            self.counters.reject(err.counter, str(err))
            return
        for effect in effects:
            self.emit(effect)
        if any(not isinstance(e, gating.Release) for e in effects):  # fast steps: the 0.5 s timer reports them
            self.publish_stats()

    def on_state(self, s: State) -> None:
        self.apply(self.gate.on_state, s.episode, s.step, s.state_id, list(s.observation), s.done, self.now())

    def on_proposal(self, p: Proposal) -> None:
        proposal = gating.Proposal(p.episode, p.step, p.action, p.confidence, tuple(p.probs),
                                   p.policy_id, p.policy_version)
        self.apply(self.gate.on_proposal, proposal, self.now())

    def on_feedback_raw(self, f: Feedback) -> None:
        self.apply(self.gate.on_feedback, f.query_id, f.label, f.probability, f.source, self.now())

    def on_onset(self, o: MotionOnset) -> None:
        self.apply(self.gate.on_onset, o.episode, o.step, seconds(o.header.stamp), o.source, self.now())

    def on_learner(self, s: LearnerStats) -> None:
        self.apply(self.gate.on_learner, s.labels, s.version, s.done, self.now())

    def on_phase(self, msg: Phase) -> None:
        if msg.phase in (Phase.PHASE_RL, Phase.PHASE_DONE) and not self.gate.finished:
            self.gate.end_phase()
            self.publish_stats()

    def emit(self, effect) -> None:
        stamp = self.get_clock().now().to_msg()
        if isinstance(effect, gating.Release):
            p = effect.proposal
            msg = Action(episode=p.episode, step=p.step, action=p.action, queried=effect.queried,
                         pace_s=effect.pace_s, policy_id=p.policy_id, policy_version=p.policy_version)
            msg.header.stamp = stamp
            self.action_pub.publish(msg)
        elif isinstance(effect, gating.Ask):
            msg = Query(query_id=effect.query_id, onset=Time(seconds=effect.onset).to_msg(),
                        onset_delay_s=effect.onset_delay_s, onset_source=effect.onset_source, episode=effect.episode,
                        step=effect.step, state_id=effect.state_id, observation=list(effect.observation),
                        action=effect.action, confidence=effect.confidence)
            msg.header.stamp = stamp
            self.query_pub.publish(msg)
        elif isinstance(effect, gating.Label):
            q = effect.ask
            msg = Feedback(query_id=q.query_id, label=effect.label, probability=effect.probability,
                           source=effect.source, latency_s=effect.latency_s, episode=q.episode, step=q.step,
                           state_id=q.state_id, observation=list(q.observation), action=q.action)
            msg.header.stamp = stamp
            self.feedback_pub.publish(msg)
        elif isinstance(effect, gating.Finish):
            self.get_logger().info(f"phase done: {effect.reason}")
            msg = Phase(phase=phase_after_hf(self.get_parameter("rl_steps").value), labels=self.gate.labels,
                        reason=effect.reason)
            msg.header.stamp = stamp
            self.phase_pub.publish(msg)

    def publish_stats(self) -> None:
        g = self.gate
        msg = LearnerStats(learner="arbiter", labels=g.labels, queries=g.queries, steps=g.steps, loss=math.nan,
                           purified_accuracy=math.nan, label_accuracy=math.nan,
                           names=["timeouts", "onsets_missed", "revisit_queries"],
                           values=[float(g.timeouts), float(g.onsets_missed), float(g.revisit_queries)])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.stats_pub.publish(msg)


def main(args=None):
    run(ArbiterNode, args)
