"""pi_RL: PPO with self-imitation from pi_HF's guided exploration (stage 3 of Algorithm 1; core).
Hyperparameters: PPOConfig (ppo_config.py); the experience it learns from: rollouts.Segment.

Off-policy steps. For the first `guided_fraction` of t_RL the behaviour policy is pi_HF.
Those steps are not pi_RL's, so the PPO terms (clipped surrogate, value, entropy) use only
the steps pi_RL chose (its importance ratio is taken against the log-probability the actor
recorded, which also covers actors a few versions behind). Every episode that reached the
goal or collided, from either policy, goes to the self-imitation buffer B_RL; the filtered
imitation loss (eqs. 5-7) is how pi_HF's good episodes reach pi_RL.

Time-outs. The step count is not in the state, so an episode cut at the step limit did not
end because of its actions, and its discounted sum is not their return. In GAE a time-out
ends the recursion but its target bootstraps from V(s_T), the value of the state it was cut
in (partial-episode bootstrapping, Pardo et al. 2018; SB3 does the same); a goal or a
collision ends it with 0. B_RL counts time-outs and drops them. Valued as endings, turning
on the spot for 120 steps (-3.50) beat a crash (about -5.05): PPO learned it, and the
filter R > V picked those episodes to imitate (docs/RESULTS.md, "Time-outs in the RL stage").
"""
from dataclasses import asdict, replace

import numpy as np
import torch
from torch import nn

from .nets import flatten, register_input_scaling, restoring, scale_input
from .ppo_config import PPOConfig
from .rollouts import ActorProgress, Segment, SegmentError, check_segment


class ActorCritic(nn.Module):
    """Separate one-hidden-layer policy and value networks, inputs scaled by the task bounds."""

    def __init__(self, obs_low, obs_high, n_actions: int, hidden: int = 32):
        super().__init__()
        register_input_scaling(self, obs_low, obs_high)
        self.pi = nn.Sequential(nn.Linear(len(obs_low), hidden), nn.Tanh(), nn.Linear(hidden, n_actions))
        self.v = nn.Sequential(nn.Linear(len(obs_low), hidden), nn.Tanh(), nn.Linear(hidden, 1))
        for net, gain in ((self.pi, 0.01), (self.v, 1.0)):  # orthogonal init, small policy head (CleanRL)
            nn.init.orthogonal_(net[0].weight, np.sqrt(2))
            nn.init.zeros_(net[0].bias)
            nn.init.orthogonal_(net[2].weight, gain)
            nn.init.zeros_(net[2].bias)

    def forward(self, obs: torch.Tensor) -> tuple:
        """(logits, value) for a batch of observations."""
        x = scale_input(self, obs)
        return self.pi(x), self.v(x).squeeze(-1)


def make_actor_critic(obs_low, obs_high, n_actions: int, hidden: int, seed: int) -> ActorCritic:
    """Initial weights drawn from `seed` alone (the global torch RNG is left as it was)."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return ActorCritic(obs_low, obs_high, n_actions, hidden)


# -- the loss terms -------------------------------------------------------------------------
def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, last_value: float,
        gamma: float, lam: float, end_values: np.ndarray | None = None) -> tuple:
    """Generalised advantage estimation (Schulman et al. 2016, eq. 16); returns (A, A + V).
    end_values[t]: the value after step t when the episode ended there (V(s_T) at a time-out,
    0 at the goal or a collision; None: 0 everywhere)."""
    advantages = np.zeros(len(rewards), np.float32)
    running = 0.0
    for t in reversed(range(len(rewards))):
        if dones[t]:
            next_value, live = (0.0 if end_values is None else end_values[t]), 0.0
        else:
            next_value, live = (last_value if t == len(rewards) - 1 else values[t + 1]), 1.0
        delta = rewards[t] + gamma * next_value - values[t]
        running = delta + gamma * lam * live * running
        advantages[t] = running
    return advantages, advantages + values


def clipped_surrogate_loss(new_logp, old_logp, advantages, clip: float) -> torch.Tensor:
    """L^CLIP of PPO (Schulman et al. 2017, eq. 7), negated for minimisation."""
    ratio = torch.exp(new_logp - old_logp)
    return -torch.min(ratio * advantages, torch.clamp(ratio, 1 - clip, 1 + clip) * advantages).mean()


def value_loss(values, returns) -> torch.Tensor:
    return 0.5 * ((values - returns) ** 2).mean()


def imitation_actor_loss(logp, returns, values) -> torch.Tensor:
    """Paper eq. 6: -log pi(a|s) (R - V) 1[R > V], the advantage held constant."""
    gap = (returns - values).detach()
    return -(logp * gap * (gap > 0)).mean()


def imitation_critic_loss(returns, values) -> torch.Tensor:
    """Paper eq. 7: 1/2 ||R - V||^2 1[R > V]."""
    gap = returns - values
    return 0.5 * (gap ** 2 * (gap.detach() > 0)).mean()


def action_log_prob(log_probs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    return log_probs.gather(-1, actions[:, None]).squeeze(-1)


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """R_t = sum_k gamma^(k-t) r_k over the rest of the episode (Algorithm 1)."""
    out = np.zeros(len(rewards), np.float32)
    running = 0.0
    for t in reversed(range(len(rewards))):
        running = rewards[t] + gamma * running
        out[t] = running
    return out


# -- experience ---------------------------------------------------------------------------------
class SelfImitationBuffer:
    """B_RL: (s, a, R) of every episode that reached the goal or collided, assembled per actor
    from its segments; episodes that timed out are counted and dropped (module docstring, "Time-outs")."""

    def __init__(self, obs_dim: int, capacity: int, gamma: float):
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros(capacity, np.int64)
        self.returns = np.zeros(capacity, np.float32)
        self.capacity, self.gamma = capacity, gamma
        self.size, self.cursor, self.episodes, self.timeouts = 0, 0, 0, 0
        self.open = {}  # actor_id -> (obs, actions, rewards) of its unfinished episode

    def __len__(self) -> int:
        return self.size

    def add(self, seg: Segment) -> None:
        obs, actions, rewards = self.open.pop(seg.actor_id, ([], [], []))
        for t in range(len(seg.actions)):
            obs.append(seg.observations[t])
            actions.append(int(seg.actions[t]))
            rewards.append(float(seg.rewards[t]))
            if seg.timeouts[t]:
                self.timeouts += 1
            elif seg.dones[t]:
                self._store(np.asarray(obs), np.asarray(actions), discounted_returns(np.asarray(rewards), self.gamma))
            if seg.dones[t]:
                obs, actions, rewards = [], [], []
        if actions:
            self.open[seg.actor_id] = (obs, actions, rewards)

    def _store(self, obs, actions, returns) -> None:
        self.episodes += 1
        idx = (self.cursor + np.arange(len(actions))) % self.capacity
        self.obs[idx], self.actions[idx], self.returns[idx] = obs, actions, returns
        self.cursor = int((self.cursor + len(actions)) % self.capacity)
        self.size = min(self.capacity, self.size + len(actions))

    def sample(self, rng: np.random.Generator, batch: int) -> tuple:
        idx = rng.integers(self.size, size=min(batch, self.size))
        return self.obs[idx], self.actions[idx], self.returns[idx]


class PPOLearner:
    """Consumes segments from any number of actors; updates once rollout_steps have arrived."""

    def __init__(self, config: PPOConfig, obs_low, obs_high, n_actions: int, seed: int):
        config.validate()
        self.config = config
        self.net = make_actor_critic(obs_low, obs_high, n_actions, config.hidden, seed)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=config.learning_rate, eps=1e-5, fused=True)
        self.obs_dim, self.n_actions = len(obs_low), n_actions
        self.rng = np.random.default_rng(seed)
        self.sil = SelfImitationBuffer(self.obs_dim, config.sil_capacity, config.gamma)
        self.pending = []
        self.version = 0
        self.steps = 0
        self.stats = {}
        self.actors = {}     # actor_id -> ActorProgress: what has arrived from it (rollouts.py, "Sessions")
        self.lost = 0        # segments that never arrived (gaps in an actor's sequence)
        self.restarts = 0    # actors heard from again in a later session
        self.stale = 0       # segments kept out of the PPO batch for their old pi_RL weights (add)

    def add(self, seg: Segment) -> bool:
        """Take one segment; True when it completed a batch and an update ran.

        Staleness bounds what PPO trains on, nothing else: a segment whose pi_RL steps were
        chosen by weights more than max_staleness versions old stays out of the PPO batch and
        is counted (`stale`), yet feeds B_RL and counts toward t_RL like every other, because
        imitation (eqs. 5-7) learns from any policy's past episodes. pi_HF's guided steps are
        never PPO's, so a segment of them is never stale, however far behind its actor runs."""
        check_segment(seg, self.obs_dim, self.n_actions)
        progress = self._count_sequence(seg)
        if seg.policy_version > self.version:
            self.sil.open.pop(seg.actor_id, None)  # refused: its actor's open episode now has a hole in it
            raise SegmentError(f"rollout from version {seg.policy_version}, which this learner has not published "
                               f"(latest {self.version})")
        self.sil.add(seg)
        self.steps += len(seg.actions)
        if progress is not None:
            progress.steps += len(seg.actions)
            progress.episodes += int(seg.dones.sum())
        if seg.from_rl.any() and self.version - seg.policy_version > self.config.max_staleness:
            self.stale += 1
            return False
        self.pending.append(seg)
        if sum(len(s.actions) for s in self.pending) < self.config.rollout_steps:
            return False
        self.update()
        return True

    def _count_sequence(self, seg: Segment) -> ActorProgress | None:
        if seg.sequence is None:
            return None
        progress = self.actors.get(seg.actor_id)
        if progress is not None and seg.session < progress.session:
            raise SegmentError(f"rollout {seg.sequence} of actor {seg.actor_id} comes from session {seg.session}, "
                               f"which its restart (session {progress.session}) ended", "repeated_rollout")
        if progress is None or seg.session > progress.session:  # first heard of, or restarted: numbered from 0 again
            if progress is not None:
                self.restarts += 1
                self.sil.open.pop(seg.actor_id, None)  # its open episode ended with the actor
            progress = self.actors[seg.actor_id] = ActorProgress(seg.session, -1) if progress is None \
                else replace(progress, session=seg.session, sequence=-1)  # its steps and episodes go on
        last = progress.sequence
        if seg.sequence <= last:
            raise SegmentError(f"rollout {seg.sequence} of actor {seg.actor_id} repeats one already received "
                               f"(last {last})", "repeated_rollout")
        progress.sequence = seg.sequence
        if seg.sequence > last + 1:  # lost on the way: the actor's open episode now has a hole in it
            self.lost += seg.sequence - last - 1
            self.sil.open.pop(seg.actor_id, None)
        return progress

    def _advantages(self) -> tuple:
        obs, actions, logp, adv, ret, rl = [], [], [], [], [], []
        with torch.no_grad():
            for seg in self.pending:
                values = self.net(torch.as_tensor(seg.observations))[1].numpy()
                last = float(self.net(torch.as_tensor(seg.last_observation[None]))[1])
                end_values = np.zeros(len(values), np.float32)
                if len(seg.timeout_observations):
                    end_values[seg.timeouts] = self.net(torch.as_tensor(seg.timeout_observations))[1].numpy()
                a, r = gae(seg.rewards, values, seg.dones, last, self.config.gamma, self.config.gae_lambda, end_values)
                obs.append(seg.observations), actions.append(seg.actions), logp.append(seg.log_probs)
                adv.append(a), ret.append(r), rl.append(seg.from_rl)
        rl = np.concatenate(rl)
        pick = lambda parts: np.concatenate(parts)[rl]
        return pick(obs), pick(actions), pick(logp), pick(adv), pick(ret)

    def update(self) -> dict:
        cfg = self.config
        obs, actions, old_logp, advantages, returns = (torch.as_tensor(x) for x in self._advantages())
        self.pending = []
        stats = {"ppo_samples": len(actions), "sil_size": len(self.sil), "sil_episodes": self.sil.episodes,
                 "sil_timeouts": self.sil.timeouts,
                 "rollouts_lost": self.lost, "rollouts_stale": self.stale, "actor_restarts": self.restarts}
        if len(actions) >= cfg.minibatches:
            stats.update(self._ppo_epochs(obs, actions.long(), old_logp, advantages, returns))
        if len(self.sil) and cfg.sil_updates:
            stats.update(self._imitation_steps())
        self.version += 1
        self.stats = stats
        return stats

    def _step(self, loss: torch.Tensor) -> None:
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.net.parameters(), self.config.max_grad_norm, foreach=True)
        self.optimizer.step()

    def _ppo_epochs(self, obs, actions, old_logp, advantages, returns) -> dict:
        cfg = self.config
        size = len(actions) // cfg.minibatches
        for _ in range(cfg.update_epochs):
            order = torch.as_tensor(self.rng.permutation(len(actions)))
            for start in range(0, size * cfg.minibatches, size):
                mb = order[start:start + size]
                logits, values = self.net(obs[mb])
                logp = torch.log_softmax(logits, -1)
                adv = advantages[mb]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8) if len(mb) > 1 else adv
                pg = clipped_surrogate_loss(action_log_prob(logp, actions[mb]), old_logp[mb], adv, cfg.clip_coef)
                vf = value_loss(values, returns[mb])
                entropy = -(logp.exp() * logp).sum(-1).mean()
                self._step(pg + cfg.vf_coef * vf - cfg.ent_coef * entropy)
        return {"policy_loss": pg.item(), "value_loss": vf.item(), "entropy": entropy.item()}

    def _imitation_steps(self) -> dict:
        cfg = self.config
        for _ in range(cfg.sil_updates):
            obs, actions, returns = (torch.as_tensor(x) for x in self.sil.sample(self.rng, cfg.sil_batch))
            logits, values = self.net(obs)
            logp = action_log_prob(torch.log_softmax(logits, -1), actions)
            actor = imitation_actor_loss(logp, returns, values)
            critic = imitation_critic_loss(returns, values)
            self._step(cfg.sil_coef * (actor + critic))
        return {"imitation_actor_loss": actor.item(), "imitation_critic_loss": critic.item(),
                "imitation_active": float(((returns - values.detach()) > 0).float().mean())}

    def weights(self) -> tuple:
        return flatten(self.net)

    def checkpoint(self) -> dict:
        """Tensors and plain values only (torch.load(weights_only=True)); B_RL included, so a
        resumed learner still imitates the episodes it had (the open ones are lost), and what it
        had from each actor, so that it refuses those rollouts when actors still running send
        them again (their publishers keep a history for late joiners)."""
        sil = self.sil
        return {"config": asdict(self.config), "version": self.version, "steps": self.steps,
                "actors": {a: [p.session, p.sequence] for a, p in self.actors.items()},
                "net": self.net.state_dict(), "optimizer": self.optimizer.state_dict(),
                "sil_obs": torch.from_numpy(sil.obs[:sil.size].copy()),
                "sil_actions": torch.from_numpy(sil.actions[:sil.size].copy()),
                "sil_returns": torch.from_numpy(sil.returns[:sil.size].copy()),
                "sil_cursor": sil.cursor, "sil_episodes": sil.episodes, "sil_timeouts": sil.timeouts}

    def restore(self, checkpoint: dict) -> None:
        """Continue from checkpoint() (nets.load_checkpoint reads the file)."""
        with restoring("the PPO learner"):
            self.net.load_state_dict(checkpoint["net"])
            self.optimizer.load_state_dict(checkpoint["optimizer"])
            self.version, self.steps = int(checkpoint["version"]), int(checkpoint["steps"])
            # steps count from 0 again: the actors' guided shares of a resumed run start from its steps
            self.actors = {a: ActorProgress(int(session), int(sequence))
                           for a, (session, sequence) in checkpoint.get("actors", {}).items()}
            n = len(checkpoint["sil_actions"])
            self.sil.obs[:n] = checkpoint["sil_obs"].numpy()
            self.sil.actions[:n] = checkpoint["sil_actions"].numpy()
            self.sil.returns[:n] = checkpoint["sil_returns"].numpy()
            self.sil.size, self.sil.cursor = n, int(checkpoint["sil_cursor"])
            self.sil.episodes = int(checkpoint["sil_episodes"])
            self.sil.timeouts = int(checkpoint.get("sil_timeouts", 0))  # absent from checkpoints written before it
