"""The RL phase's actor (core: no rclpy): guided exploration and segments for the learner.

Each of the K actors acts with pi_HF for its share of the guided steps
(guided_fraction * t_RL / K), then with pi_RL (Algorithm 1), and cuts its experience into
segments of `segment_steps` steps for the PPO learner.
"""
import numpy as np

from .ppo import Segment


class GuidedActor:
    def __init__(self, actor_index: int, seed: int, hf_policy, rl_policy, guided_steps: int, segment_steps: int):
        self.actor_index, self.seed = actor_index, seed
        self.hf_policy, self.rl_policy = hf_policy, rl_policy
        self.guided_steps, self.segment_steps = guided_steps, segment_steps
        self.steps = 0
        self.pending = None      # (obs, action, log_prob, from_rl) waiting for its outcome
        self.rows = []           # (obs, action, reward, done, timeout, log_prob, from_rl) of this segment
        self.timeout_observations = []  # where this segment's timed-out episodes were cut (V(s_T) bootstraps)
        self.segments = 0        # segments cut so far: the next one's sequence number
        self.segment_version = rl_policy.version

    @property
    def guided(self) -> bool:
        return self.steps < self.guided_steps

    def on_state(self, observation: np.ndarray, reward: float, done: bool, timeout: bool, episode: int, step: int):
        """A state from the sim -> (action to take or None when the episode ended, finished segment or None);
        timeout: the episode ended here at the step limit."""
        segment = None
        if self.pending is not None and step > 0:
            obs, action, logp, from_rl = self.pending
            self.rows.append((obs, action, reward, done, done and timeout, logp, from_rl))
            if done and timeout:
                self.timeout_observations.append(np.asarray(observation, np.float32))
            self.pending = None
            if len(self.rows) >= self.segment_steps:
                segment = self._cut(observation)
        if done:
            return None, segment
        policy = self.hf_policy if self.guided else self.rl_policy
        action, _, probs = policy.act(observation, self.seed, episode, step, self.actor_index)
        self.pending = (np.asarray(observation, np.float32), action, float(np.log(max(probs[action], 1e-12))),
                        policy is self.rl_policy)
        self.steps += 1
        return action, segment

    def _cut(self, last_observation: np.ndarray) -> Segment:
        obs, actions, rewards, dones, timeouts, logps, from_rl = zip(*self.rows)
        seg = Segment(actor_id=str(self.actor_index), policy_version=self.segment_version,
                      observations=np.stack(obs), actions=np.asarray(actions, np.int64),
                      rewards=np.asarray(rewards, np.float32), dones=np.asarray(dones, bool),
                      timeouts=np.asarray(timeouts, bool),
                      timeout_observations=np.asarray(self.timeout_observations, np.float32).reshape(
                          len(self.timeout_observations), len(last_observation)),
                      log_probs=np.asarray(logps, np.float32), from_rl=np.asarray(from_rl, bool),
                      last_observation=np.asarray(last_observation, np.float32), sequence=self.segments)
        self.segments += 1
        self.rows, self.timeout_observations = [], []
        self.segment_version = self.rl_policy.version
        return seg
