"""What both tasks share (core: no rclpy): a finite MDP whose pybullet facts are computed
once per state and cached on disk, stepped as table lookups, as a gymnasium env.

A task supplies its table (collision, observation, pose and transitions of every state,
the goal states) and its start states; shortest paths, the oracle's ground truth, SPL,
rewards, episode ends and the batched evaluation of a policy are decided here, once.
"""
import abc
from dataclasses import asdict, dataclass
import hashlib
import json
import os
import pathlib

import gymnasium as gym
import numpy as np

from .grid import UNREACHABLE, optimal_actions, shortest_path_lengths, spl
from .scene import resolve_urdf, stdout_to_stderr
from .seeding import keyed_rng

OUTCOME_RUNNING, OUTCOME_GOAL, OUTCOME_COLLISION, OUTCOME_TIMEOUT = 0, 1, 2, 3
OUTCOME_NAMES = ("running", "goal", "collision", "time-out")
REWARDS = ("sparse", "rich")  # the paper's RL sparse and RL rich (Experiments)


@dataclass
class TaskTable:
    """Per-state facts from pybullet plus the shortest paths derived from them."""
    collision: np.ndarray      # (S,) bool: entering the state ends the episode
    observation: np.ndarray    # (S, obs_dim) float32
    joints: np.ndarray         # (S, J) float32: the robot's pose in the state, as joint_states shows it
    next_state: np.ndarray     # (S, A) int64: where each action leads (itself when blocked)
    goal: np.ndarray           # (S,) bool
    dist: np.ndarray           # (S,) int32: steps to the nearest goal state (UNREACHABLE if none)
    optimal: np.ndarray        # (S, A) bool: the action starts a shortest path (the oracle's "good")
    joint_names: list

    def save(self, path: pathlib.Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez_compressed(tmp, joint_names=np.array(self.joint_names), **{
            k: v for k, v in asdict(self).items() if k != "joint_names"})
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: pathlib.Path):
        with np.load(path, allow_pickle=False) as data:
            values = {k: data[k] for k in data.files}
        values["joint_names"] = [str(n) for n in values["joint_names"]]
        return cls(**values)


def paths(next_state: np.ndarray, collision: np.ndarray, goal: np.ndarray) -> tuple:
    """(dist, optimal) over the collision-free states."""
    free = ~collision
    dist = shortest_path_lengths(next_state, free, np.flatnonzero(goal & free))
    return dist, optimal_actions(next_state, free, dist)


TABLE_FORMAT = 2  # bumped when the table's fields change: old caches are rebuilt, not misread
EPISODE_FIELDS = ("max_steps", "reward", "step_reward", "goal_reward", "collision_reward", "c_d", "c_theta")


class TaskConfig:
    """What both tasks' config dataclasses share; each sets `task` and `action_names` and defines
    `shape` (the table's state grid)."""

    task = ""
    action_names = ()

    @property
    def n_actions(self) -> int:
        return len(self.action_names)

    @property
    def n_states(self) -> int:
        return int(np.prod(self.shape))

    def geometry_key(self) -> str:
        return geometry_key(self)

    @classmethod
    def from_dict(cls, values: dict):
        """The config from plain values (a params YAML, a launcher): lists become tuples."""
        unknown = set(values) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown {cls.task} config keys: {sorted(unknown)}")
        as_tuple = lambda v: tuple(as_tuple(x) for x in v) if isinstance(v, (list, tuple)) else v
        return cls(**{k: as_tuple(v) for k, v in values.items()})


def geometry_key(config) -> str:
    """Hash of everything a task's cached table depends on: the config without its episode
    and reward settings, the robot's URDF and the table format."""
    geometry = {k: v for k, v in asdict(config).items() if k not in EPISODE_FIELDS}
    urdf = pathlib.Path(resolve_urdf(config.urdf)).read_bytes()
    blob = json.dumps({"format": TABLE_FORMAT, **geometry}, sort_keys=True).encode() + urdf
    return hashlib.sha256(blob).hexdigest()[:16]


def cache_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("BCI_CACHE_DIR", pathlib.Path.home() / ".cache" / "bci"))


def cached_table(table_class, name: str, build):
    """The table cached as `name`.npz, built with `build()` (pybullet) on first use."""
    path = cache_dir() / f"{name}.npz"
    if path.exists():
        return table_class.load(path)
    with stdout_to_stderr():  # loading URDFs, pybullet prints its warnings
        table = build()
    table.save(path)
    return table


class TableEnv(gym.Env, abc.ABC):
    """A task as a gymnasium env; info carries state_id, outcome, optimal_steps and spl.

    Subclasses set `config` (max_steps, reward, step_reward, goal_reward,
    collision_reward), `table`, `starts` and implement `shaping(state)`, the rich reward.
    """

    metadata = {"render_modes": []}
    blocked_collides = False   # a blocked move (next state = state) ends the episode as a collision

    def __init__(self, seed: int = 0):
        if self.config.reward not in REWARDS:  # anything else was stepped as sparse
            raise ValueError(f"reward {self.config.reward!r}: one of {', '.join(REWARDS)}")
        n_states, n_actions = self.table.next_state.shape
        stranded = int(np.sum(self.table.dist[self.starts] == UNREACHABLE))
        if stranded:  # SPL and the oracle's ground truth mean nothing from such a start
            raise ValueError(f"{stranded} of {len(self.starts)} start states have no collision-free path to the "
                             f"goal for this robot ({int(np.sum(~self.table.collision))} of "
                             f"{n_states} states are free)")
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=self.table.observation.shape[1:],
                                                dtype=np.float32)
        self.action_space = gym.spaces.Discrete(n_actions)
        self.seed_value = int(seed)
        self.episode = -1
        self.state = self.start_state = int(self.starts[0])
        self.steps = 0
        self.episode_return = 0.0

    def _move(self, s: int, a: int) -> tuple:
        """(next state, collided)."""
        t = int(self.table.next_state[s, a])
        return t, bool(self.table.collision[t]) or (t == s and self.blocked_collides)

    def observe(self, s: int) -> np.ndarray:
        return self.table.observation[s].copy()

    @abc.abstractmethod
    def shaping(self, s: int) -> float:
        """The rich reward of entering state s (paper, Experiments)."""

    # -- gymnasium API -----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.seed_value = int(seed)
            self.episode = -1
        options = options or {}
        self.episode = int(options.get("episode", self.episode + 1))
        if "start_state" in options:
            self.state = int(options["start_state"])
        else:
            pick = keyed_rng(self.seed_value, "start", self.episode).integers(len(self.starts))
            self.state = int(self.starts[pick])
        self.start_state = self.state
        self.steps = 0
        self.episode_return = 0.0
        return self.observe(self.state), self._info(OUTCOME_RUNNING)

    def step(self, action):
        a = int(action)
        if not 0 <= a < self.action_space.n:
            raise ValueError(f"action must be in 0..{self.action_space.n - 1}, got {action!r}")
        cfg = self.config
        self.state, collided = self._move(self.state, a)
        self.steps += 1
        if collided:  # before the goal: a goal state inside an obstacle is no success
            outcome, reward = OUTCOME_COLLISION, cfg.collision_reward
        elif self.table.goal[self.state]:
            outcome, reward = OUTCOME_GOAL, cfg.goal_reward
        else:
            outcome, reward = OUTCOME_RUNNING, 0.0
        reward += self.shaping(self.state) if cfg.reward == "rich" else cfg.step_reward
        terminated = outcome != OUTCOME_RUNNING
        truncated = not terminated and self.steps >= cfg.max_steps
        if truncated:
            outcome = OUTCOME_TIMEOUT
        self.episode_return += reward
        return self.observe(self.state), float(reward), terminated, truncated, self._info(outcome)

    def _info(self, outcome: int) -> dict:
        optimal = int(self.table.dist[self.start_state])
        return {"state_id": self.state, "episode": self.episode, "step": self.steps, "outcome": outcome,
                "optimal_steps": optimal, "episode_return": self.episode_return,
                "spl": spl(outcome == OUTCOME_GOAL, optimal, self.steps)}

    def observation_bounds(self) -> tuple:
        """Per-dimension (low, high) of every observation the task can produce."""
        return self.table.observation.min(0), self.table.observation.max(0)

    def evaluate(self, act) -> dict:
        """Run a deterministic policy from every start state at once (on the table), as SPL.

        `act` maps a batch of observations to actions. Collision is checked before the goal,
        as in step(); an episode ends at the goal, a collision or max_steps.
        """
        t, starts = self.table, self.starts
        states, steps = starts.copy(), np.zeros(len(starts), np.int64)
        alive, success, crashed = np.ones(len(starts), bool), np.zeros(len(starts), bool), np.zeros(len(starts), bool)
        for _ in range(self.config.max_steps):
            idx = np.flatnonzero(alive)
            if not len(idx):
                break
            before = states[idx]
            states[idx] = t.next_state[before, np.asarray(act(t.observation[before]), np.int64)]
            steps[idx] += 1
            hit = t.collision[states[idx]] | ((states[idx] == before) & self.blocked_collides)
            goal = t.goal[states[idx]]
            success[idx[goal & ~hit]] = True
            crashed[idx[hit]] = True
            alive[idx[hit | goal]] = False
        optimal = t.dist[starts]
        per_start = np.where(success, optimal / np.maximum(steps, optimal), 0.0)
        return {"spl": float(per_start.mean()), "success_rate": float(success.mean()), "n_starts": len(starts),
                "goals": int(success.sum()), "collisions": int(crashed.sum()), "timeouts": int(alive.sum())}

    def good_actions(self, state_id: int) -> np.ndarray:
        """Ground truth of the oracle: actions that start a shortest path from the state."""
        return self.table.optimal[int(state_id)]

    def joint_angles(self, state_id: int) -> np.ndarray:
        return self.table.joints[int(state_id)]

    def interpolate(self, q0: np.ndarray, q1: np.ndarray, fraction: float) -> np.ndarray:
        """The pose a `fraction` of the way from q0 to q1 (a queried action's animation)."""
        return q0 + (q1 - q0) * fraction

    def close(self):
        pass
