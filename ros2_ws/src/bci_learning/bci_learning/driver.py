"""The graph's cores driven in one process (no DDS): same seed and config, same decisions.

Each call below is what a node does on a message: the sim steps the env, the actor
proposes with the latest weights, the arbiter gates, the oracle answers, the HF learner
applies the label and publishes a new version, the actor proposes again for the waiting
state. The clock is virtual: a query costs human_pace_s of (simulated) human time.
"""
from dataclasses import dataclass, field, replace

from bci_eeg.oracle import NoisyOracle
from bci_sim.table_env import OUTCOME_GOAL, OUTCOME_TIMEOUT
from bci_sim.tasks import make_env

from . import gating
from .akinola2019 import BaselineConfig, FeedbackLearner, MixturePolicy, rl_importance
from .hf_learning import HFConfig, HFLearner
from .nets import one_thread
from .policies import HFPolicy, RLPolicy, UniformPolicy
from .ppo import PPOConfig, PPOLearner
from .rollouts import GuidedActor
from .weights import message_fields


@dataclass(frozen=True)
class HFRunConfig:
    task: str = "reaching"
    urdf: str = ""                  # the robot; "": the task's own
    seed: int = 0
    accuracy: float = 0.7
    gate: gating.GateConfig = field(default_factory=gating.GateConfig)
    hf: HFConfig = field(default_factory=HFConfig)
    eval_every: int = 10            # evaluate greedy pi_HF every this many labels
    max_steps: int = 200_000        # safety stop for a policy that never asks


@dataclass
class HFRunResult:
    log: list                       # the arbiter's decisions: go / query / label / ack
    curve: list                     # (labels, SPL, success rate) of greedy pi_HF
    labels: int
    queries: int
    revisit_queries: int            # asked only because the episode had been in the state (gating.Arbiter)
    steps: int
    episodes: int                   # episodes begun
    purified_size: int
    purified_accuracy: float
    label_accuracy: float           # the labels' accuracy against the ground truth (all of B_HF)
    spl: float                      # final greedy pi_HF SPL over the start set
    goal_rate: float                # episodes pi_HF reaches the goal in acting as it does in RL's guided steps
    learner: HFLearner
    policy: HFPolicy                # pi_HF with the last weights, as the actor holds it


@one_thread()  # as the hf_learner node: the same seed gives the graph's decisions whatever the caller's threads
def run_hf(config: HFRunConfig, judge=None) -> HFRunResult:
    """Stage 2 of Algorithm 1. judge: what answers the queries (default the noisy oracle at
    config.accuracy; bci_eeg.online.SimulatedEegJudge for the EEG path)."""
    env = make_env(config.task, seed=config.seed, urdf=config.urdf)
    low, high = env.observation_bounds()
    n_actions = env.action_space.n
    learner = HFLearner(config.hf, low, high, n_actions, config.seed, truth=env.table.optimal)
    policy = HFPolicy(len(low), n_actions, config.hf.hidden, config.hf.temperature)
    policy.load(learner.version, *message_fields(learner.weights()))  # as the hf_learner publishes at start
    oracle = judge or NoisyOracle(env.table.optimal, config.accuracy, config.seed)
    gate = gating.Arbiter(replace(config.gate, wait_for_learner=True, n_actions=n_actions))
    curve = [(0, *_evaluate(env, policy))]
    now = 0.0
    episodes = 1

    def propose(obs, info):
        action, conf, probs = policy.act(obs, config.seed, info["episode"], info["step"])
        return gating.Proposal(info["episode"], info["step"], action, conf, tuple(probs), "hf", policy.version)

    obs, info = env.reset()
    effects = gate.on_state(info["episode"], info["step"], info["state_id"], obs.tolist(), False, now)
    effects += gate.on_proposal(propose(obs, info), now)
    while effects and gate.steps < config.max_steps:
        effect = effects.pop(0)
        if isinstance(effect, gating.Release):
            now += effect.pace_s
            obs, _, term, trunc, info = env.step(effect.proposal.action)
            if term or trunc:
                effects += gate.on_state(info["episode"], info["step"], info["state_id"], obs.tolist(), True, now)
                obs, info = env.reset()
                episodes += 1
            effects += gate.on_state(info["episode"], info["step"], info["state_id"], obs.tolist(), False, now)
            effects += gate.on_proposal(propose(obs, info), now)
        elif isinstance(effect, gating.Ask):
            judgement = oracle.judge(effect.query_id, effect.state_id, effect.action)
            effects += gate.on_feedback(effect.query_id, judgement.label, judgement.probability,
                                        "oracle" if judge is None else "eeg", now)
        elif isinstance(effect, gating.Label) and effect.label != gating.LABEL_NONE:
            learner.add_label(effect.ask.observation, effect.ask.action, effect.label, effect.ask.state_id)
            policy.load(learner.version, *message_fields(learner.weights()))
            done = bool(config.hf.label_budget) and learner.labels >= config.hf.label_budget
            if learner.labels % config.eval_every == 0 or done:  # as the evaluator node: also the last version
                curve.append((learner.labels, *_evaluate(env, policy)))
            effects += gate.on_learner(learner.labels, learner.version, done, now)
            effects += gate.on_proposal(propose(obs, info), now)  # the actor re-proposes with the new weights
        elif isinstance(effect, gating.Finish):
            break
    spl, _ = _evaluate(env, policy)
    return HFRunResult(gate.log, curve, learner.labels, gate.queries, gate.revisit_queries, gate.steps, episodes,
                       len(learner.purified), learner.purified_accuracy(), learner.label_accuracy(), spl,
                       behaviour_goal_rate(env, policy, config.seed), learner, policy)


def behaviour_goal_rate(env, policy, seed: int, episodes: int = 100) -> float:
    """Fraction of episodes in which the stochastic policy (a_t ~ pi(.|s_t), as the guided steps
    of RL draw it) reaches the goal; episodes numbered apart from the training ones."""
    goals = 0
    for k in range(episodes):
        obs, info = env.reset(options={"episode": 10**9 + k})
        done = False
        while not done:
            action, _, _ = policy.act(obs, seed, info["episode"], info["step"])
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        goals += int(info["outcome"] == OUTCOME_GOAL)
    return goals / episodes


@dataclass(frozen=True)
class RLRunConfig:
    task: str = "reaching"
    urdf: str = ""                  # the robot; "": the task's own
    seed: int = 0
    reward: str = "sparse"           # "sparse" or "rich" (paper, Experiments)
    actors: int = 1
    ppo: PPOConfig = field(default_factory=PPOConfig)
    eval_every: int = 5_000          # evaluate greedy pi_RL every this many RL steps
    akinola: BaselineConfig | None = None  # the baseline of Akinola et al. 2019: feedback at every step mixed
                                           # into pi_RL (bci_learning.akinola2019) instead of pi_HF's guidance
    accuracy: float = 0.7            # ... judged by the noisy oracle at this accuracy


@dataclass
class RLRunResult:
    curve: list                     # (RL steps, SPL, success rate) of greedy pi_RL
    spl: float                      # final greedy pi_RL SPL over the start set
    steps: int
    episodes: int                   # episodes that ended
    guided_goals: int               # episodes that reached the goal while pi_HF acted
    rl_goals: int                   # ... and while pi_RL acted
    learner: PPOLearner
    policy: RLPolicy
    labels: int = 0                 # the baseline's judgements (one per step while its feedback policy acts)
    feedback_spl: float = float("nan")  # the baseline's feedback policy alone (argmax F), greedy, at the end


@one_thread()  # as the ppo_learner node
def run_rl(config: RLRunConfig, hf_policy=None) -> RLRunResult:
    """Stage 3 of Algorithm 1 with K actors stepped in turn; hf_policy None: no guidance (RL sparse/rich,
    or the Akinola et al. 2019 baseline when config.akinola is set)."""
    cfg = config.ppo
    envs = [make_env(config.task, seed=config.seed * 1000 + k, reward=config.reward, urdf=config.urdf)
            for k in range(config.actors)]
    low, high = envs[0].observation_bounds()
    n_actions = envs[0].action_space.n
    learner = PPOLearner(cfg, low, high, n_actions, config.seed)
    guided_steps = int(cfg.guided_fraction * cfg.total_steps) // config.actors if hf_policy is not None else 0
    segment_steps = max(1, cfg.rollout_steps // config.actors)
    baseline = config.akinola
    if baseline is not None:
        truth = envs[0].table.optimal
        feedback, oracle = FeedbackLearner(baseline, low, high, n_actions, config.seed, truth), \
            NoisyOracle(truth, config.accuracy, config.seed)
        make_policy = lambda: MixturePolicy(len(low), n_actions, cfg.hidden, baseline)
    else:
        make_policy = lambda: RLPolicy(len(low), n_actions, cfg.hidden)
    actors = [GuidedActor(k, config.seed, hf_policy or UniformPolicy(len(low), n_actions), make_policy(),
                          guided_steps, segment_steps) for k in range(config.actors)]
    evaluator = RLPolicy(len(low), n_actions, cfg.hidden)
    weights = message_fields(learner.weights())  # the first version, as the ppo_learner publishes at start
    for policy in [a.rl_policy for a in actors] + [evaluator]:
        policy.load(learner.version, *weights)
    if baseline is not None:
        _share_feedback(actors, feedback)
    taken = 0  # actions taken by all actors
    curve = [(0, *_evaluate(envs[0], evaluator))]
    goals = {True: 0, False: 0}
    episodes = 0
    states = [env.reset() + (0.0, False) for env in envs]  # (obs, info, reward, done)
    while learner.steps < cfg.total_steps:
        for k, (env, actor) in enumerate(zip(envs, actors)):
            obs, info, reward, done = states[k]
            was_guided = actor.guided
            action, segment = actor.on_state(obs, reward, done, info["outcome"] == OUTCOME_TIMEOUT, info["episode"],
                                             info["step"])
            if segment is not None and learner.add(segment):
                weights = message_fields(learner.weights())
                for a in actors:
                    a.rl_policy.load(learner.version, *weights)
                if baseline is not None:
                    feedback.update()
                    _share_feedback(actors, feedback)
                if learner.steps // config.eval_every > curve[-1][0] // config.eval_every:
                    evaluator.load(learner.version, *weights)
                    curve.append((learner.steps, *_evaluate(envs[0], evaluator)))
            if action is None:  # the episode ended in this state
                episodes += 1
                goals[not was_guided] += int(info["outcome"] == 1)
                states[k] = env.reset() + (0.0, False)
                continue
            if baseline is not None:  # every step judged while the feedback policy acts
                if taken < baseline.feedback_steps:
                    feedback.add_label(obs, action, oracle.judge(taken, info["state_id"], action).label,
                                       info["state_id"])
                for a in actors:
                    a.rl_policy.rho = rl_importance(taken + 1, baseline)
            taken += 1
            obs, reward, term, trunc, info = env.step(action)
            states[k] = (obs, info, reward, term or trunc)
    evaluator.load(learner.version, *message_fields(learner.weights()))
    spl, success = _evaluate(envs[0], evaluator)
    if curve[-1][0] != learner.steps:
        curve.append((learner.steps, spl, success))
    extra = {} if baseline is None else {"labels": feedback.labels,
                                         "feedback_spl": envs[0].evaluate(feedback.greedy)["spl"]}
    return RLRunResult(curve, spl, learner.steps, episodes, goals[False], goals[True], learner, evaluator, **extra)


def _share_feedback(actors, feedback: FeedbackLearner) -> None:
    """The baseline's current F to every actor's mixture policy (one copy of the parameters)."""
    params = feedback.params()
    for a in actors:
        a.rl_policy.feedback_params = params


def _evaluate(env, policy) -> tuple:
    result = env.evaluate(policy.greedy)
    return result["spl"], result["success_rate"]
