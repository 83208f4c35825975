"""The paper's 3D reaching task as a gymnasium environment (core: no rclpy).

A 6-DOF arm moves its end effector on a 21 x 21 x 11 grid over a 0.5 x 1.0 x 0.675 m
workspace with six actions (+-x/y/z by 0.025/0.05/0.0675 m). The state is the
end-effector position and six axis-aligned laser ranges (R^9). A wall stands between the
start cells and the goal; the arm has to go over it. Everything pybullet decides about a
cell is computed once, cached on disk, and a step is a table lookup (backend "table");
backend "pybullet" asks pybullet again at every step and must agree with the table.
"""
from dataclasses import asdict, dataclass, field
import hashlib
import json
import os
import pathlib

import gymnasium as gym
import numpy as np

from .grid import optimal_actions, shortest_path_lengths, spl
from .reaching_world import AXES, ReachingWorld, resolve_urdf
from .seeding import keyed_rng

OUTCOME_RUNNING, OUTCOME_GOAL, OUTCOME_COLLISION, OUTCOME_TIMEOUT = 0, 1, 2, 3
ACTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")

@dataclass(frozen=True)
class ReachingConfig:
    urdf: str = "xarm/xarm6_robot.urdf"
    ee_link: int = -1                                   # -1: the last link
    base_position: tuple = (0.0, 0.0, 0.0)
    rest_pose: tuple = (0.0, -0.5, -0.5, 0.0, 1.0, 0.0)
    shape: tuple = (21, 21, 11)                        # cells along x, y, z
    ws_lo: tuple = (0.15, -0.5, 0.05)                  # workspace corner, m
    ws_size: tuple = (0.5, 1.0, 0.675)                 # 0.025 / 0.05 / 0.0675 m steps
    # A wall across the whole width between start and goal, up to the 10th layer.
    obstacle_lo: tuple = (0.1, -0.03, 0.0)
    obstacle_hi: tuple = (0.7, 0.03, 0.69)
    # The self-collision box: the space just in front of the arm's base.
    self_box_lo: tuple = (0.1, -0.14, 0.0)
    self_box_hi: tuple = (0.23, 0.14, 0.30)
    goal_cell: tuple = (10, 19, 0)
    start_lo: tuple = (6, 1, 1)                        # start cells: a 9 x 3 x 3 block
    start_shape: tuple = (9, 3, 3)
    max_steps: int = 80
    laser_max: float = 0.2                             # m: a proximity sensor; with 1.0 the ranges mostly
                                                       # restate the position and F-hat misses the wall (RESULTS.md)
    ik_iterations: int = 200
    ik_tolerance: float = 0.01
    arm_collisions: bool = False                       # True: arm links touching the wall collide too
    boundary_collides: bool = False                    # False (paper: only obstacles end an episode): a
                                                       # move off the workspace or out of IK's reach leaves
                                                       # the arm where it is; True: it is a collision
    reward: str = "sparse"                             # "sparse" or "rich"
    step_reward: float = -0.05
    goal_reward: float = 10.0
    collision_reward: float = -5.0
    c_d: float = -0.01                                 # rich reward: c_d * distance to goal

    @property
    def ws_hi(self) -> np.ndarray:
        return np.add(self.ws_lo, self.ws_size)

    @property
    def spacing(self) -> np.ndarray:
        return np.divide(self.ws_size, np.subtract(self.shape, 1))

    @property
    def n_states(self) -> int:
        return int(np.prod(self.shape))

    def cell_position(self, cell) -> np.ndarray:
        return np.asarray(self.ws_lo) + np.asarray(cell) * self.spacing

    def cell_index(self, cell) -> int:
        return int(np.ravel_multi_index(tuple(int(c) for c in cell), self.shape))

    def index_cell(self, index: int) -> tuple:
        return tuple(int(c) for c in np.unravel_index(int(index), self.shape))

    def scene_boxes(self) -> list:
        """(name, lo, hi, rgba) of the boxes the scene shows: the pybullet world and the
        `scene` markers for Foxglove both draw these."""
        goal = self.cell_position(self.goal_cell)
        return [("obstacle", self.obstacle_lo, self.obstacle_hi, (0.2, 0.2, 0.2, 0.9)),
                ("self_collision", self.self_box_lo, self.self_box_hi, (0.6, 0.6, 0.9, 0.3)),
                ("goal", tuple(goal - 0.02), tuple(goal + 0.02), (1.0, 0.0, 0.0, 1.0))]

    def start_states(self) -> np.ndarray:
        offsets = np.stack(np.meshgrid(*[np.arange(n) for n in self.start_shape], indexing="ij"), -1)
        cells = offsets.reshape(-1, 3) + np.asarray(self.start_lo)
        return np.ravel_multi_index(cells.T, self.shape).astype(np.int64)

    def geometry_key(self) -> str:
        """Hash of everything the cached table depends on (reward settings excluded)."""
        geometry = {k: v for k, v in asdict(self).items() if k not in (
            "max_steps", "reward", "step_reward", "goal_reward", "collision_reward", "c_d")}
        urdf = pathlib.Path(resolve_urdf(self.urdf)).read_bytes()
        blob = json.dumps(geometry, sort_keys=True).encode() + urdf
        return hashlib.sha256(blob).hexdigest()[:16]

    @classmethod
    def from_dict(cls, values: dict) -> "ReachingConfig":
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown reaching config keys: {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

@dataclass
class ReachingTable:
    """Per-cell facts from pybullet plus the shortest paths derived from them."""
    reachable: np.ndarray      # (S,) bool
    collision: np.ndarray      # (S,) bool
    observation: np.ndarray    # (S, 9) float32: position + lasers
    joints: np.ndarray         # (S, J) float32
    next_state: np.ndarray     # (S, 6) int64: where each action leads (itself when blocked)
    dist: np.ndarray           # (S,) int32: steps to the goal (UNREACHABLE if none)
    optimal: np.ndarray        # (S, 6) bool: action starts a shortest path
    joint_names: list = field(default_factory=list)

    def save(self, path: pathlib.Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez_compressed(tmp, joint_names=np.array(self.joint_names), **{
            k: v for k, v in asdict(self).items() if k != "joint_names"})
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: pathlib.Path) -> "ReachingTable":
        with np.load(path, allow_pickle=False) as data:
            values = {k: data[k] for k in data.files}
        values["joint_names"] = [str(n) for n in values["joint_names"]]
        return cls(**values)

def transitions(config: ReachingConfig, free_to_stand: np.ndarray) -> np.ndarray:
    """next_state[s, a]: a move off the grid or into an unreachable cell leaves s where it is."""
    cells = np.stack(np.unravel_index(np.arange(config.n_states), config.shape), -1)
    targets = cells[:, None, :] + AXES[None]
    inside = np.all((targets >= 0) & (targets < np.asarray(config.shape)), axis=-1)
    clipped = np.clip(targets, 0, np.asarray(config.shape) - 1)
    index = np.ravel_multi_index(np.moveaxis(clipped, -1, 0), config.shape)
    moves = inside & free_to_stand[index]
    return np.where(moves, index, np.arange(config.n_states)[:, None]).astype(np.int64)

def build_table(config: ReachingConfig, world: ReachingWorld | None = None) -> ReachingTable:
    own = world is None
    world = world or ReachingWorld(config)
    try:
        infos = [world.probe(config.index_cell(s)) for s in range(config.n_states)]
        joint_names = list(world.joint_names)
    finally:
        if own:
            world.close()
    reachable = np.array([i.reachable for i in infos])
    collision = np.array([i.collision for i in infos])
    positions = np.array([config.cell_position(config.index_cell(s)) for s in range(config.n_states)])
    observation = np.concatenate([positions, np.stack([i.lasers for i in infos])], 1).astype(np.float32)
    # A cell can be entered when IK reaches it; entering a colliding one ends the episode.
    next_state = transitions(config, reachable)
    free = reachable & ~collision
    goal = config.cell_index(config.goal_cell)
    dist = shortest_path_lengths(next_state, free, goal)
    return ReachingTable(reachable, collision, observation, np.stack([i.joints for i in infos]).astype(np.float32),
                         next_state, dist, optimal_actions(next_state, free, dist), joint_names)

def cache_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("BCI_CACHE_DIR", pathlib.Path.home() / ".cache" / "bci"))

def load_table(config: ReachingConfig) -> ReachingTable:
    """The table for `config`, built with pybullet on first use and cached on disk."""
    path = cache_dir() / f"reaching-{config.geometry_key()}.npz"
    if path.exists():
        return ReachingTable.load(path)
    table = build_table(config)
    table.save(path)
    return table

class ReachingEnv(gym.Env):
    """Gymnasium reaching task. info carries state_id, outcome, optimal_steps and spl."""

    metadata = {"render_modes": []}

    def __init__(self, config: ReachingConfig = ReachingConfig(), backend: str = "table", seed: int = 0):
        if backend not in ("table", "pybullet"):
            raise ValueError(f"backend must be 'table' or 'pybullet', not {backend!r}")
        self.config = config
        self.table = load_table(config)
        self.backend = backend
        self.world = ReachingWorld(config) if backend == "pybullet" else None
        self.seed_value = int(seed)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(9,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(6)
        self.goal_state = config.cell_index(config.goal_cell)
        self.goal_position = config.cell_position(config.goal_cell)
        self.starts = config.start_states()
        self.episode = -1
        self.state = int(self.starts[0])
        self.steps = 0
        self.start_state = self.state
        self.episode_return = 0.0

    # -- the two backends answer the same three questions -------------------------------
    def _move(self, s: int, a: int) -> tuple:
        """(next state, collided): blocked moves stay put; they collide if boundary_collides."""
        if self.world is None:
            t = int(self.table.next_state[s, a])
            return t, bool(self.table.collision[t]) or (t == s and self.config.boundary_collides)
        cell = np.add(self.config.index_cell(s), AXES[a])
        inside = np.all(cell >= 0) and np.all(cell < self.config.shape)
        if not inside or not self.world.probe(tuple(cell)).reachable:
            return s, self.config.boundary_collides
        return self.config.cell_index(cell), self.world.probe(tuple(cell)).collision

    def observe(self, s: int) -> np.ndarray:
        if self.world is None:
            return self.table.observation[s].copy()
        cell = self.config.index_cell(s)
        position = self.config.cell_position(cell)
        return np.concatenate([position, self.world.probe(cell).lasers]).astype(np.float32)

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
        if not 0 <= a < 6:
            raise ValueError(f"action must be in 0..5, got {action!r}")
        cfg = self.config
        self.state, collided = self._move(self.state, a)
        self.steps += 1
        if collided:
            outcome, reward = OUTCOME_COLLISION, cfg.collision_reward
        elif self.state == self.goal_state:
            outcome, reward = OUTCOME_GOAL, cfg.goal_reward
        else:
            outcome, reward = OUTCOME_RUNNING, 0.0
        obs = self.observe(self.state)
        if cfg.reward == "rich":
            reward += cfg.c_d * float(np.linalg.norm(obs[:3] - self.goal_position))
        else:
            reward += cfg.step_reward
        terminated = outcome != OUTCOME_RUNNING
        truncated = not terminated and self.steps >= cfg.max_steps
        if truncated:
            outcome = OUTCOME_TIMEOUT
        self.episode_return += reward
        return obs, float(reward), terminated, truncated, self._info(outcome)

    def _info(self, outcome: int) -> dict:
        optimal = int(self.table.dist[self.start_state])
        return {"state_id": self.state, "episode": self.episode, "step": self.steps, "outcome": outcome,
                "optimal_steps": optimal, "episode_return": self.episode_return,
                "spl": spl(outcome == OUTCOME_GOAL, optimal, self.steps)}

    def observation_bounds(self) -> tuple:
        """Per-dimension (low, high) of every observation the task can produce."""
        return self.table.observation.min(0), self.table.observation.max(0)

    def evaluate(self, act) -> dict:
        """Run a deterministic policy from every start cell at once (on the table), as SPL.

        `act` maps a batch of observations to actions. Collision is checked before the goal,
        as in step(); an episode ends at the goal, a collision or max_steps.
        """
        t, starts = self.table, self.starts
        states, steps = starts.copy(), np.zeros(len(starts), np.int64)
        alive, success = np.ones(len(starts), bool), np.zeros(len(starts), bool)
        for _ in range(self.config.max_steps):
            idx = np.flatnonzero(alive)
            if not len(idx):
                break
            before = states[idx]
            states[idx] = t.next_state[before, np.asarray(act(t.observation[before]), np.int64)]
            steps[idx] += 1
            hit = t.collision[states[idx]] | ((states[idx] == before) & self.config.boundary_collides)
            goal = states[idx] == self.goal_state
            success[idx[goal & ~hit]] = True
            alive[idx[hit | goal]] = False
        optimal = t.dist[starts]
        per_start = np.where(success, optimal / np.maximum(steps, optimal), 0.0)
        return {"spl": float(per_start.mean()), "success_rate": float(success.mean()), "n_starts": len(starts)}

    def good_actions(self, state_id: int) -> np.ndarray:
        """Ground truth of the oracle: actions that start a shortest path from the state."""
        return self.table.optimal[int(state_id)]

    def joint_angles(self, state_id: int) -> np.ndarray:
        return self.table.joints[int(state_id)]

    def close(self):
        if self.world is not None:
            self.world.close()
            self.world = None
