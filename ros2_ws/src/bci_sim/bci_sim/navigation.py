"""The paper's navigation task (its Gibson scene, here in pybullet) as a gymnasium env (core: no rclpy).

A Husky drives in an 11 x 12 m walled arena with obstacles to a goal pillar. Three
actions: forward 0.3 m, turn 30 deg left, turn 30 deg right. The state is 10 laser ranges
evenly from 90 deg left to 90 deg right, the distance and relative angle to the goal and
the yaw (R^13). Poses live on a lattice of 0.05 m cells and 12 headings: a forward step
moves by the lattice vector nearest to 0.3 m along the heading (0.29-0.30 m), so the task is
a finite MDP whose shortest paths (SPL, the oracle's ground truth) are exact. pybullet
decides collision (the Husky's own collision model against walls and obstacles) and the
laser ranges of every pose once; the table is cached on disk like the reaching task's.
"""
from dataclasses import dataclass

import numpy as np

from .navigation_world import JOINT_NAMES, NavigationWorld
from .scene import resolve_urdf
from .table_env import TableEnv, TaskConfig, TaskTable, cached_table, paths

FORWARD, LEFT, RIGHT = 0, 1, 2
ACTION_NAMES = ("forward", "left", "right")


@dataclass(frozen=True)
class NavigationConfig(TaskConfig):
    task = "navigation"
    action_names = ACTION_NAMES
    urdf: str = "husky/husky.urdf"
    arena: tuple = (11.0, 12.0)                         # m, walls along its edges
    wall: float = 0.1                                   # wall thickness, inside the arena
    obstacles: tuple = (                                # (x0, y0, x1, y1) boxes, m
        (3.3, 5.5, 3.9, 6.8),      # across the straight line from the start to the goal
        (4.6, 3.0, 5.4, 5.2),      # below the line, behind the first
        (5.6, 7.9, 6.8, 8.7),      # above the goal
        (1.5, 8.6, 2.5, 9.6),
        (7.8, 2.0, 8.8, 3.2),
        (8.3, 9.2, 9.3, 10.4),
    )
    obstacle_height: float = 1.0
    goal: tuple = (5.6, 6.3)                            # the pillar's centre, m
    goal_radius: float = 0.5                            # reached within this distance of the pillar
    start_lo: tuple = (1.9, 5.9)                        # start positions: a 0.2 x 0.2 m square
    start_size: float = 0.2
    start_heading: int = 0                              # facing +x, towards the goal's side
    resolution: float = 0.05                            # lattice cell, m
    forward: float = 0.3
    n_headings: int = 12                                # 30 deg turns
    n_lasers: int = 10
    laser_max: float = 5.0
    laser_height: float = 0.7                           # above the Husky, below the obstacles' tops
    max_steps: int = 120
    reward: str = "sparse"
    step_reward: float = -0.05
    goal_reward: float = 10.0
    collision_reward: float = -5.0
    c_d: float = -0.01                                  # rich: c_d * distance to the goal (m)
    c_theta: float = -0.003                             # ... + c_theta * |angle to the goal| (rad)

    @property
    def shape(self) -> tuple:
        nx, ny = (int(round(s / self.resolution)) + 1 for s in self.arena)
        return nx, ny, self.n_headings

    def step_vectors(self) -> np.ndarray:
        """(n_headings, 2) lattice offsets of a forward step per heading."""
        yaw = self.yaws()
        return np.rint(np.stack([np.cos(yaw), np.sin(yaw)], -1) * self.forward / self.resolution).astype(np.int64)

    def yaws(self) -> np.ndarray:
        """Yaw of each heading index, wrapped to (-pi, pi]."""
        yaw = np.arange(self.n_headings) * 2 * np.pi / self.n_headings
        return np.where(yaw > np.pi, yaw - 2 * np.pi, yaw)

    def laser_offsets(self) -> np.ndarray:
        """Laser directions relative to the heading, from 90 deg left to 90 deg right."""
        return np.linspace(np.pi / 2, -np.pi / 2, self.n_lasers)

    def scene_boxes(self) -> list:
        """(name, lo, hi, rgba) of the boxes the scene shows: walls, obstacles and the goal pillar."""
        w, h, t, z = *self.arena, self.wall, self.obstacle_height
        walls = [((0, 0), (w, t)), ((0, h - t), (w, h)), ((0, 0), (t, h)), ((w - t, 0), (w, h))]
        boxes = [("wall", (*lo, 0.0), (*hi, z), (0.5, 0.5, 0.5, 1.0)) for lo, hi in walls]
        boxes += [("obstacle", (x0, y0, 0.0), (x1, y1, z), (0.2, 0.2, 0.2, 0.9)) for x0, y0, x1, y1 in self.obstacles]
        gx, gy = self.goal
        boxes.append(("goal", (gx - 0.15, gy - 0.15, 0.0), (gx + 0.15, gy + 0.15, 1.5), (0.1, 0.3, 1.0, 1.0)))
        return boxes

    def start_states(self) -> np.ndarray:
        n = int(round(self.start_size / self.resolution)) + 1
        lo = np.rint(np.asarray(self.start_lo) / self.resolution).astype(np.int64)
        ix, iy = np.meshgrid(lo[0] + np.arange(n), lo[1] + np.arange(n), indexing="ij")
        return np.ravel_multi_index((ix.ravel(), iy.ravel(), np.full(n * n, self.start_heading)),
                                    self.shape).astype(np.int64)


def wrap(angle):
    """Angle(s) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angle), 2 * np.pi)


def lattice_poses(config: NavigationConfig) -> np.ndarray:
    """(S, 3) pose (x, y, yaw) of every lattice state."""
    ix, iy, h = np.unravel_index(np.arange(config.n_states), config.shape)
    return np.stack([ix * config.resolution, iy * config.resolution, config.yaws()[h]], -1)


def transitions(config: NavigationConfig) -> np.ndarray:
    """next_state[s, a]; a forward step off the lattice leaves s where it is (such poses are in
    the walls, so they are collisions anyway)."""
    nx, ny, nh = config.shape
    ix, iy, h = np.unravel_index(np.arange(config.n_states), config.shape)
    step = config.step_vectors()[h]
    fx, fy = ix + step[:, 0], iy + step[:, 1]
    inside = (fx >= 0) & (fx < nx) & (fy >= 0) & (fy < ny)
    forward = np.where(inside, np.ravel_multi_index((np.clip(fx, 0, nx - 1), np.clip(fy, 0, ny - 1), h),
                                                    config.shape), np.arange(config.n_states))
    left = np.ravel_multi_index((ix, iy, (h + 1) % nh), config.shape)
    right = np.ravel_multi_index((ix, iy, (h - 1) % nh), config.shape)
    return np.stack([forward, left, right], -1).astype(np.int64)


def near_obstacles(config: NavigationConfig, xy: np.ndarray, margin: float) -> np.ndarray:
    """(positions, obstacles): position p lies within `margin` of wall or obstacle o (scene_boxes'
    order, the goal left out); only there can the robot touch o."""
    boxes = [(lo, hi) for name, lo, hi, _ in config.scene_boxes() if name != "goal"]
    near = np.zeros((len(xy), len(boxes)), bool)
    for o, (lo, hi) in enumerate(boxes):
        gap = np.maximum(np.maximum(np.asarray(lo[:2]) - xy, xy - np.asarray(hi[:2])), 0.0)
        near[:, o] = np.hypot(gap[:, 0], gap[:, 1]) <= margin
    return near


def build_table(config: NavigationConfig, world: NavigationWorld | None = None) -> TaskTable:
    own = world is None
    world = world or NavigationWorld(config)
    nh = config.n_headings
    poses = lattice_poses(config)
    try:
        # Collision: pybullet for every pose against the walls and obstacles within the Husky's
        # reach (1 m) of it.
        collision = np.zeros(config.n_states, bool)
        near = near_obstacles(config, poses[:, :2], 1.0)
        for s in np.flatnonzero(near.any(1)):
            collision[s] = world.collides(poses[s], np.flatnonzero(near[s]))
        # Lasers: absolute directions are multiples of the heading step plus the ten offsets,
        # so each position casts every distinct direction once.
        xy = poses[::nh, :2]
        absolute = wrap(config.yaws()[:, None] + config.laser_offsets()[None])            # (H, L)
        directions, which = np.unique(np.round(absolute, 9), return_inverse=True)
        ranges = world.ranges(xy, directions)                                            # (P, D)
    finally:
        if own:
            world.close()
    lasers = ranges[:, which.reshape(nh, config.n_lasers)].reshape(config.n_states, config.n_lasers)
    to_goal = np.asarray(config.goal) - poses[:, :2]
    distance = np.hypot(to_goal[:, 0], to_goal[:, 1])
    bearing = wrap(np.arctan2(to_goal[:, 1], to_goal[:, 0]) - poses[:, 2])
    observation = np.c_[lasers, distance, bearing, poses[:, 2]].astype(np.float32)
    next_state = transitions(config)
    free = ~collision
    off_lattice = free & (next_state[:, FORWARD] == np.arange(config.n_states))
    if off_lattice.any():
        raise ValueError(f"{off_lattice.sum()} free poses step off the lattice: the arena needs walls at its edges")
    goal = distance <= config.goal_radius
    dist, optimal = paths(next_state, collision, goal)
    return TaskTable(collision, observation, poses.astype(np.float32), next_state, goal, dist, optimal,
                     list(JOINT_NAMES))


def load_table(config: NavigationConfig) -> TaskTable:
    """The table for `config`, built with pybullet on first use (about a minute) and cached on disk."""
    return cached_table(TaskTable, f"navigation-{config.geometry_key()}", lambda: build_table(config))


class NavigationEnv(TableEnv):
    def __init__(self, config: NavigationConfig = NavigationConfig(), seed: int = 0):
        self.config = config
        self.table = load_table(config)
        self.starts = config.start_states()
        super().__init__(seed)

    def shaping(self, s: int) -> float:
        """Rich reward (paper, Experiments): c_d * d_t + c_theta * theta_t."""
        distance, bearing = self.table.observation[s, -3:-1]
        return self.config.c_d * float(distance) + self.config.c_theta * abs(float(bearing))

    def position(self, s: int) -> np.ndarray:
        """The robot's position in the state, m (z = 0)."""
        x, y, _ = self.table.joints[int(s)]
        return np.array([x, y, 0.0])

    def interpolate(self, q0, q1, fraction):
        """Along the shorter way round for the yaw."""
        delta = np.asarray(q1, float) - q0
        delta[2] = wrap(delta[2])
        return q0 + delta * fraction

    def robot_description(self) -> str:
        """The Husky's URDF under a planar joint chain (base_x, base_y, base_yaw) from `world`,
        so that viewers move it with joint_states; meshes as package:// URIs beside the URDF."""
        with open(resolve_urdf(self.config.urdf)) as f:
            urdf = f.read().replace('filename="meshes/', 'filename="package://meshes/')
        chain = ('<link name="world"/><link name="base_x_link"/><link name="base_y_link"/>'
                 '<joint name="base_x" type="prismatic"><parent link="world"/><child link="base_x_link"/>'
                 '<axis xyz="1 0 0"/><limit lower="-100" upper="100" effort="0" velocity="0"/></joint>'
                 '<joint name="base_y" type="prismatic"><parent link="base_x_link"/><child link="base_y_link"/>'
                 '<axis xyz="0 1 0"/><limit lower="-100" upper="100" effort="0" velocity="0"/></joint>'
                 '<joint name="base_yaw" type="continuous"><parent link="base_y_link"/>'
                 '<child link="base_footprint"/><axis xyz="0 0 1"/></joint>')
        start = urdf.index(">", urdf.index("<robot")) + 1
        return urdf[:start] + chain + urdf[start:]

    def scene(self, gui: bool = False) -> NavigationWorld:
        return NavigationWorld(self.config, gui=gui)
