"""Active query gating (Algorithm 1, stage 2): the arbiter's decisions, without rclpy.

A proposal whose confidence c_t >= eps_aq is released at once; one below it becomes a
query, and so does any proposal in a state its episode has already been in (with
query_revisits): a confident action that loops, such as pushing against the workspace's
edge, would otherwise never be asked about again and the phase would stall (measured in
docs/RESULTS.md). A query: the action runs at human pace, the gate waits for its label (or
a timeout), passes the label on, and, when a learner is attached, releases nothing more
until the learner reports that it has applied the label. With `wait_for_onset` the query is
announced only when the sim reports that the motion started on screen, stamped with that
onset, so that ErrP epochs lock to what the subject saw (or after `onset_timeout_s`,
stamped with the decision time). The node turns the returned effects into messages; the
in-process driver calls the same methods.
"""
from dataclasses import dataclass, field, replace
import math

from .finite import require_finite

LABEL_BAD, LABEL_GOOD, LABEL_NONE = 0, 1, -1


def unsure(confidence, eps_aq: float):
    """Algorithm 1: c_t < eps_AQ asks the human (works on arrays too, for the experiments)."""
    return confidence < eps_aq


@dataclass(frozen=True)
class GateConfig:
    eps_aq: float = 0.3              # confidence threshold of the active query (experiment.py grid)
    active_query: bool = True        # False: query every step (the "no AQ" ablation)
    query_revisits: bool = True      # also query in a state the episode has visited before (unless eps_aq = 0)
    human_pace_s: float = 1.0        # a queried action takes this long on screen
    feedback_timeout_s: float = 2.0  # after the motion, wait this long for a label
    step_budget: int = 0             # the phase ends after this many actions (0: no limit)
    wait_for_learner: bool = False   # hold the next step until the learner applied the label
    wait_for_onset: bool = False     # announce a query at its on-screen onset, reported by the sim
    onset_timeout_s: float = 1.0     # ... or this long after the decision, stamped with the decision time
    n_actions: int = 6

    def validate(self) -> None:
        require_finite(self)
        if not 0.0 <= self.eps_aq <= 1.0:
            raise ValueError(f"eps_aq must be in [0, 1], got {self.eps_aq}")
        if self.human_pace_s < 0 or self.feedback_timeout_s <= 0 or self.onset_timeout_s <= 0:
            raise ValueError("human_pace_s must be >= 0, feedback_timeout_s and onset_timeout_s > 0")
        if self.step_budget < 0 or self.n_actions < 1:
            raise ValueError("step_budget must be >= 0, n_actions >= 1")


@dataclass(frozen=True)
class Proposal:
    episode: int
    step: int
    action: int
    confidence: float
    probs: tuple
    policy_id: str
    policy_version: int


@dataclass(frozen=True)
class Release:
    """Execute the proposal's action; `queried` ones at human pace."""
    proposal: Proposal
    queried: bool
    pace_s: float


@dataclass(frozen=True)
class Ask:
    query_id: int
    onset: float
    episode: int
    step: int
    state_id: int
    observation: tuple
    action: int
    confidence: float
    onset_delay_s: float = 0.0       # from the decision to `onset`
    onset_source: str = "decision"   # who stamped `onset` (the sim's MotionOnset source, or the decision)


@dataclass(frozen=True)
class Label:
    """A label to pass on as `feedback` (LABEL_NONE when the query timed out)."""
    ask: Ask
    label: int
    probability: float
    source: str
    latency_s: float


@dataclass(frozen=True)
class Finish:
    reason: str


class Rejected(ValueError):
    """Input the gate refuses; `counter` names the statistic it is counted in."""

    def __init__(self, counter: str, why: str):
        super().__init__(why)
        self.counter = counter


@dataclass
class Arbiter:
    config: GateConfig
    state: tuple | None = None        # (episode, step, state_id, observation, done) of the sim's current state
    pending: Proposal | None = None   # the proposal for the current state, not yet released
    early: Proposal | None = None     # a proposal that overtook its state on the way here
    open_query: Ask | None = None
    announced: bool = False           # the open query went out (at its onset, with wait_for_onset)
    deadline: float = math.inf
    awaiting_ack: bool = False
    learner_labels: int = 0           # labels the learner reports applied (all of them, on a resumed run)
    ack_after: int = 0                # the learner's label count that acknowledges the label passed on
    required_version: int = 0
    released_step: tuple | None = None
    labels: int = 0
    queries: int = 0
    timeouts: int = 0
    onsets_missed: int = 0            # queries announced with the decision time: no onset came in time
    revisit_queries: int = 0          # queries asked only for a revisit (the proposal's c_t was >= eps_AQ)
    steps: int = 0
    finished: bool = False
    visited: set = field(default_factory=set)  # state ids the current episode has been in
    revisit: bool = False                      # the current state was seen before in its episode
    log: list = field(default_factory=list)   # decisions in order, for determinism checks

    def on_state(self, episode: int, step: int, state_id: int, observation, done: bool, now: float) -> list:
        if len(observation) == 0 or not all(math.isfinite(v) for v in observation):
            raise Rejected("bad_state", f"state episode {episode} step {step} has a NaN/inf or empty observation")
        if self.state is None or self.state[:2] != (episode, step):  # a new step
            if self.state is not None and self.state[0] != episode:
                self.visited = set()
            self.revisit = state_id in self.visited
            self.visited.add(state_id)
        self.state = (episode, step, state_id, tuple(observation), done)
        if self.pending and (self.pending.episode, self.pending.step) != (episode, step):
            self.pending = None
        if self.early and (self.early.episode, self.early.step) == (episode, step):
            early, self.early = self.early, None
            return self.on_proposal(early, now)  # checked now as if it had come after its state
        return []

    def on_proposal(self, p: Proposal, now: float) -> list:
        if not 0 <= p.action < self.config.n_actions:
            raise Rejected("bad_proposal", f"action {p.action} outside 0..{self.config.n_actions - 1}")
        if not (math.isfinite(p.confidence) and 0.0 <= p.confidence <= 1.0):
            raise Rejected("bad_proposal", f"confidence {p.confidence} is not in [0, 1]")
        if len(p.probs) != self.config.n_actions or not all(math.isfinite(x) and x >= 0 for x in p.probs):
            raise Rejected("bad_proposal", f"probs must be {self.config.n_actions} finite values >= 0")
        if self.state is None or (p.episode, p.step) > self.state[:2]:
            self.early = p  # the actor saw the sim's state before we did; it follows
            return []
        if (p.episode, p.step) != self.state[:2] or self.state[4]:
            raise Rejected("stale_proposal", f"proposal for episode {p.episode} step {p.step} "
                                             f"does not answer the current state {self.state and self.state[:2]}")
        if self.released_step == (p.episode, p.step):
            return []   # a re-proposal (new weights) for a step already on its way
        if p.policy_version < self.required_version:
            return []   # made before the learner applied the last label; a newer one follows
        self.pending = p
        return self._release(now)

    def on_feedback(self, query_id: int, label: int, probability: float, source: str, now: float) -> list:
        q = self.open_query
        if q is None or query_id != q.query_id or not self.announced:
            raise Rejected("unknown_query", f"feedback for query {query_id}, open query is {q and q.query_id}")
        if label not in (LABEL_GOOD, LABEL_BAD) or not (math.isfinite(probability) and 0 <= probability <= 1):
            raise Rejected("bad_feedback", f"label {label} / probability {probability} for query {query_id}")
        self.open_query = None
        self.labels += 1
        effects = [Label(q, label, probability, source, now - q.onset)]
        self.log.append(("label", q.query_id, label))
        if self.config.wait_for_learner:
            self.awaiting_ack, self.ack_after = True, self.learner_labels + 1
        return effects + self._release(now)

    def on_learner(self, labels_applied: int, version: int, done: bool, now: float) -> list:
        if done:
            self.end_phase()  # the label that used up the budget ends the phase here, not one step later
        self.learner_labels = labels_applied
        if self.awaiting_ack and labels_applied >= self.ack_after:
            self.awaiting_ack = False
            self.required_version = version
            self.log.append(("ack", labels_applied, version))
            if self.pending and self.pending.policy_version < version:
                self.pending = None
        return self._release(now)

    def on_onset(self, episode: int, step: int, onset: float, source: str, now: float) -> list:
        """The sim shows the open query's motion since `onset`: announce the query, stamped so."""
        q = self.open_query
        if q is None or self.announced or (q.episode, q.step) != (episode, step) or not math.isfinite(onset):
            raise Rejected("unknown_onset", f"onset for episode {episode} step {step} at {onset}: no query waits for it")
        return [self._announce(replace(q, onset=onset, onset_delay_s=onset - q.onset, onset_source=source))]

    def _announce(self, ask: Ask) -> Ask:
        cfg = self.config
        self.open_query, self.announced = ask, True
        self.deadline = ask.onset + cfg.human_pace_s + cfg.feedback_timeout_s
        return ask

    def on_tick(self, now: float) -> list:
        q = self.open_query
        if q is not None and not self.announced and now >= q.onset + self.config.onset_timeout_s:
            self.onsets_missed += 1
            return [self._announce(replace(q, onset_delay_s=now - q.onset))]
        if q is None or now < self.deadline:
            return []
        self.open_query = None
        self.timeouts += 1
        self.log.append(("timeout", q.query_id))
        return [Label(q, LABEL_NONE, math.nan, "timeout", now - q.onset)] + self._release(now)

    def end_phase(self) -> None:
        """The learner ended the phase (label budget K): release nothing more."""
        self.finished = True

    def _check_budget(self) -> list:
        budget = self.config.step_budget
        if budget and self.steps >= budget and not self.finished:
            self.finished = True
            return [Finish(f"step budget of {budget} reached")]
        return []

    def _release(self, now: float) -> list:
        p = self.pending
        if p is None or self.finished or self.open_query is not None or self.awaiting_ack:
            return []
        cfg = self.config
        self.pending = None
        self.released_step = (p.episode, p.step)
        self.steps += 1
        is_unsure = unsure(p.confidence, cfg.eps_aq)
        revisit_only = cfg.query_revisits and self.revisit and cfg.eps_aq > 0 and not is_unsure
        if cfg.active_query and not (is_unsure or revisit_only):  # eps_aq = 0: never ask
            self.log.append(("go", p.episode, p.step, p.action, p.policy_version))
            return [Release(p, False, 0.0)] + self._check_budget()
        self.revisit_queries += int(cfg.active_query and revisit_only)
        _, _, state_id, observation, _ = self.state
        ask = Ask(self.queries, now, p.episode, p.step, state_id, observation, p.action, p.confidence)
        self.queries += 1
        self.log.append(("query", ask.query_id, p.episode, p.step, p.action, p.policy_version))
        if cfg.wait_for_onset:
            self.open_query, self.announced, self.deadline = ask, False, math.inf
            return [Release(p, True, cfg.human_pace_s)] + self._check_budget()
        return [Release(p, True, cfg.human_pace_s), self._announce(ask)] + self._check_budget()
