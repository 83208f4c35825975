"""The navigation scene in pybullet: a Husky in a walled arena with obstacles and a goal pillar.

`NavigationWorld` is the one place where pybullet decides what a pose is: whether the
Husky's collision model touches a wall or an obstacle there (`collides`), and the laser
ranges from it (`ranges`); the cached lattice table is built from these two.
"""
import math

import numpy as np
import pybullet

from .scene import PybulletScene

JOINT_NAMES = ("base_x", "base_y", "base_yaw")  # a planar joint chain to the Husky's base_footprint


class NavigationWorld(PybulletScene):
    def __init__(self, config, gui: bool = False):
        super().__init__(gui)
        self.config = config
        self.robot = self.load_robot(config.urdf, [0, 0, 0])
        boxes = config.scene_boxes()
        self.obstacles = [self.box(lo, hi, rgba) for name, lo, hi, rgba in boxes if name != "goal"]
        for name, lo, hi, rgba in boxes:
            if name == "goal":
                self.box(lo, hi, rgba, collides=False)  # the pillar marks the goal; reaching it is no crash
        w, h = config.arena
        self.floor = self.box((0.0, 0.0, -0.05), (w, h, 0.0), (0.85, 0.85, 0.8, 1.0), collides=False)
        self.show()
        # bound once: the table build calls them for each of ~450,000 poses, and every attribute
        # of the client is a lookup through BulletClient.__getattr__
        self._place = self.client.resetBasePositionAndOrientation
        self._closest = self.client.getClosestPoints

    def camera(self) -> dict:
        """The subject's viewpoint (paper Fig. 2, top): the arena from above and behind the start."""
        start = np.asarray(self.config.start_lo) + self.config.start_size / 2
        target = (start + np.asarray(self.config.goal)) / 2
        return {"cameraDistance": 6.5, "cameraYaw": -90.0, "cameraPitch": -55.0,
                "cameraTargetPosition": [float(target[0]), float(target[1]), 0.0]}

    def set_joints(self, pose) -> None:
        """Show the robot at pose (x, y, yaw)."""
        x, y, yaw = (float(v) for v in pose)
        self._place(self.robot, [x, y, 0.0], [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])  # about z

    def collides(self, pose, obstacles=None) -> bool:
        """The Husky's collision shapes touch a wall or an obstacle at pose (x, y, yaw); only the
        `obstacles` given (indices in scene_boxes' order, the goal left out), if any are."""
        self.set_joints(pose)
        bodies = self.obstacles if obstacles is None else [self.obstacles[o] for o in obstacles]
        return any(self._closest(self.robot, body, distance=0.0) for body in bodies)

    def ranges(self, positions: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(P, D) laser ranges, m: from every position (P, 2) at laser height along every
        direction (D angles, rad) to the first wall or obstacle, at most laser_max."""
        cfg = self.config
        self.set_joints((-100.0, -100.0, 0.0))  # out of the rays' way
        unit = np.stack([np.cos(directions), np.sin(directions)], -1)
        starts = np.repeat(np.c_[positions, np.full(len(positions), cfg.laser_height)], len(directions), 0)
        ends = starts.copy()
        ends[:, :2] += np.tile(unit, (len(positions), 1)) * cfg.laser_max
        fractions = np.ones(len(starts))
        batch = pybullet.MAX_RAY_INTERSECTION_BATCH_SIZE
        for lo in range(0, len(starts), batch):
            hits = self.client.rayTestBatch(starts[lo:lo + batch].tolist(), ends[lo:lo + batch].tolist())
            fractions[lo:lo + len(hits)] = [hit[2] if hit[0] >= 0 else 1.0 for hit in hits]
        return (fractions * cfg.laser_max).reshape(len(positions), len(directions))
