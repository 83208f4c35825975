"""The paper's 3D reaching task as a gymnasium environment (core: no rclpy).

A 6-DOF arm moves its end effector on a 21 x 21 x 11 grid over a 0.5 x 1.0 x 0.675 m
workspace with six actions (+-x/y/z by 0.025/0.05/0.0675 m). The state is the
end-effector position and six axis-aligned laser ranges (R^9). A wall stands between the
start cells and the goal; the arm has to go over it. Everything pybullet decides about a
cell is computed once, cached on disk, and a step is a table lookup (backend "table");
backend "pybullet" asks pybullet again at every step and must agree with the table.
"""
from dataclasses import dataclass

import numpy as np

from .reaching_world import AXES, ReachingWorld
from .scene import resolve_urdf
from .table_env import TableEnv, TaskConfig, TaskTable, cached_table, paths
ACTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True)
class ReachingConfig(TaskConfig):
    task = "reaching"
    action_names = ACTION_NAMES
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


@dataclass
class ReachingTable(TaskTable):
    reachable: np.ndarray      # (S,) bool: IK reaches the cell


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
    collision = collision | ~reachable  # an unreachable cell is never entered; it is no path either
    goal = np.zeros(config.n_states, bool)
    goal[config.cell_index(config.goal_cell)] = True
    dist, optimal = paths(next_state, collision, goal)
    return ReachingTable(collision, observation, np.stack([i.joints for i in infos]).astype(np.float32),
                         next_state, goal, dist, optimal, joint_names, reachable)


def load_table(config: ReachingConfig) -> ReachingTable:
    """The table for `config`, built with pybullet on first use and cached on disk."""
    return cached_table(ReachingTable, f"reaching-{config.geometry_key()}", lambda: build_table(config))


class ReachingEnv(TableEnv):
    """The reaching task; backend "pybullet" asks pybullet at every step instead of the table."""

    def __init__(self, config: ReachingConfig = ReachingConfig(), backend: str = "table", seed: int = 0):
        if backend not in ("table", "pybullet"):
            raise ValueError(f"backend must be 'table' or 'pybullet', not {backend!r}")
        self.config = config
        self.table = load_table(config)
        self.backend = backend
        self.blocked_collides = config.boundary_collides
        self.goal_state = config.cell_index(config.goal_cell)
        self.goal_position = config.cell_position(config.goal_cell)
        self.starts = config.start_states()
        super().__init__(seed)
        self.world = ReachingWorld(config) if backend == "pybullet" else None

    # -- the two backends answer the same three questions -------------------------------
    def _move(self, s: int, a: int) -> tuple:
        """(next state, collided): blocked moves stay put; they collide if boundary_collides."""
        if self.world is None:
            return super()._move(s, a)
        cell = np.add(self.config.index_cell(s), AXES[a])
        inside = np.all(cell >= 0) and np.all(cell < self.config.shape)
        if not inside or not self.world.probe(tuple(cell)).reachable:
            return s, self.blocked_collides
        return self.config.cell_index(cell), self.world.probe(tuple(cell)).collision

    def observe(self, s: int) -> np.ndarray:
        if self.world is None:
            return super().observe(s)
        cell = self.config.index_cell(s)
        position = self.config.cell_position(cell)
        return np.concatenate([position, self.world.probe(cell).lasers]).astype(np.float32)

    def shaping(self, s: int) -> float:
        """Rich reward (paper, Experiments): c_d * distance to the goal."""
        return self.config.c_d * float(np.linalg.norm(self.config.cell_position(self.config.index_cell(s))
                                                      - self.goal_position))

    def position(self, s: int) -> np.ndarray:
        """The end effector's position in the state, m."""
        return self.config.cell_position(self.config.index_cell(s))

    def robot_description(self) -> str:
        with open(resolve_urdf(self.config.urdf)) as f:
            return f.read()

    def scene(self, gui: bool = False) -> ReachingWorld:
        return ReachingWorld(self.config, gui=gui)

    def close(self):
        if self.world is not None:
            self.world.close()
            self.world = None
