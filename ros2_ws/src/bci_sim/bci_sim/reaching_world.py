"""The reaching scene in pybullet: arm, obstacle, self-collision box, goal, lasers.

`ReachingWorld.probe(cell)` is the one place where pybullet decides what a grid cell is
(reachable by IK, in collision, laser ranges, joint angles); the cached table is built
from it and the live backend calls it every step, so both agree by construction.
"""
from dataclasses import dataclass
import numpy as np
import pybullet

from .scene import PybulletScene

# Directions of the six lasers and of the six actions: +x, -x, +y, -y, +z, -z.
AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)


@dataclass(frozen=True)
class CellInfo:
    reachable: bool          # IK reaches the cell centre within the tolerance
    collision: bool          # end effector inside an obstacle, or the arm touching one
    lasers: np.ndarray       # (6,) ranges along AXES, m
    joints: np.ndarray       # (n_joints,) joint angles of the IK solution, rad


class ReachingWorld(PybulletScene):
    """The arm on its table with the wall, the self-collision box and the goal."""

    def __init__(self, config, gui: bool = False):
        super().__init__(gui)
        self.config = config
        self.robot = self.load_robot(config.urdf, config.base_position, useFixedBase=True)
        self.joints = [j for j in range(self.client.getNumJoints(self.robot))
                       if self.client.getJointInfo(self.robot, j)[2] != pybullet.JOINT_FIXED]
        self.joint_names = [self.client.getJointInfo(self.robot, j)[1].decode() for j in self.joints]
        self.ee_link = self.client.getNumJoints(self.robot) - 1 if config.ee_link < 0 else config.ee_link
        boxes = {name: (lo, hi, rgba) for name, lo, hi, rgba in config.scene_boxes()}
        self.obstacles = [self.box(*boxes["obstacle"]), self.box(*boxes["self_collision"])]
        self.box(*boxes["goal"], collides=False)
        self.table = self.box((-1.0, -1.0, -0.05), (1.5, 1.0, 0.0), (0.8, 0.7, 0.6, 1.0))
        self.show()

    def camera(self) -> dict:
        """The subject's viewpoint (paper Fig. 1): from the front and above, the wall between
        the start block (left) and the goal (right), the whole arm in view."""
        cfg = self.config
        target = (np.asarray(cfg.ws_lo) + cfg.ws_hi) / 2
        return {"cameraDistance": 1.0, "cameraYaw": 65.0, "cameraPitch": -25.0,
                "cameraTargetPosition": [float(target[0]) - 0.1, float(target[1]), float(target[2]) - 0.1]}

    def set_joints(self, angles) -> None:
        for j, q in zip(self.joints, angles):
            self.client.resetJointState(self.robot, j, float(q))

    def solve_ik(self, position) -> np.ndarray:
        """Joint angles reaching `position`, always from the rest pose (deterministic)."""
        self.set_joints(self.config.rest_pose[:len(self.joints)])
        q = self.client.calculateInverseKinematics(
            self.robot, self.ee_link, list(position),
            maxNumIterations=self.config.ik_iterations, residualThreshold=1e-5)
        return np.asarray(q[:len(self.joints)], dtype=np.float64)

    def end_effector(self) -> np.ndarray:
        return np.asarray(self.client.getLinkState(self.robot, self.ee_link, computeForwardKinematics=True)[4])

    def lasers(self, position) -> np.ndarray:
        """Ranges from `position` along the six axes to the nearest body or workspace face."""
        cfg = self.config
        p = np.asarray(position, float)
        to_face = np.concatenate([[cfg.ws_hi[i] - p[i], p[i] - cfg.ws_lo[i]] for i in range(3)])
        ends = p + AXES * cfg.laser_max
        hits = self.client.rayTestBatch([p.tolist()] * 6, ends.tolist())
        ranges = np.full(6, cfg.laser_max)
        for i, hit in enumerate(hits):
            if hit[0] >= 0 and hit[0] != self.robot:
                ranges[i] = hit[2] * cfg.laser_max
        return np.minimum(ranges, np.maximum(to_face, 0.0))

    def probe(self, cell) -> CellInfo:
        cfg = self.config
        target = cfg.cell_position(cell)
        q = self.solve_ik(target)
        self.set_joints(q)
        reachable = bool(np.linalg.norm(self.end_effector() - target) <= cfg.ik_tolerance)
        inside = any(np.all(target >= lo) and np.all(target <= hi) for lo, hi in (
            (cfg.obstacle_lo, cfg.obstacle_hi), (cfg.self_box_lo, cfg.self_box_hi)))
        touching = reachable and cfg.arm_collisions and any(
            self.client.getClosestPoints(self.robot, body, distance=0.0) for body in self.obstacles[:1])
        return CellInfo(reachable, bool(inside or touching), self.lasers(target).astype(np.float32), q)

