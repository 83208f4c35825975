"""The reaching scene in pybullet: arm, obstacle, self-collision box, goal, lasers.

`ReachingWorld.probe(cell)` is the one place where pybullet decides what a grid cell is
(reachable by IK, in collision, laser ranges, joint angles); the cached table is built
from it and the live backend calls it every step, so both agree by construction.
"""
from dataclasses import dataclass
import os
import time

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils import bullet_client

# Directions of the six lasers and of the six actions: +x, -x, +y, -y, +z, -z.
AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)


@dataclass(frozen=True)
class CellInfo:
    reachable: bool          # IK reaches the cell centre within the tolerance
    collision: bool          # end effector inside an obstacle, or the arm touching one
    lasers: np.ndarray       # (6,) ranges along AXES, m
    joints: np.ndarray       # (n_joints,) joint angles of the IK solution, rad


def resolve_urdf(path: str) -> str:
    """A URDF path as given, or relative to pybullet_data (e.g. 'xarm/xarm6_robot.urdf')."""
    if os.path.isabs(path) or os.path.exists(path):
        return os.path.abspath(path)
    return os.path.join(pybullet_data.getDataPath(), path)


def package_asset(uri: str, urdf: str) -> bytes | None:
    """The file a URDF's `package://<pkg>/<path>` mesh URI names, looked up beside the URDF (as
    pybullet_data lays out xarm_description), for the Foxglove live view; None for anything
    else, including a path that would leave the URDF's folder."""
    if not uri.startswith("package://"):
        return None
    root = os.path.realpath(os.path.dirname(resolve_urdf(urdf)))
    path = os.path.realpath(os.path.join(root, uri[len("package://"):]))
    if not path.startswith(root + os.sep) or not os.path.isfile(path):
        return None
    with open(path, "rb") as f:
        return f.read()


class ReachingWorld:
    """A private pybullet instance (DIRECT, or a GUI window for the subject) holding the scene."""

    WINDOW = (800, 600)  # the subject's window, placed at the screen's top-left corner

    def __init__(self, config, gui: bool = False):
        self.config = config
        options = f"--width={self.WINDOW[0]} --height={self.WINDOW[1]}" if gui else ""
        self.client = bullet_client.BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT,
                                                 options=options)
        self.gui = gui
        self.client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.robot = self.client.loadURDF(resolve_urdf(config.urdf), config.base_position, useFixedBase=True)
        self.joints = [j for j in range(self.client.getNumJoints(self.robot))
                       if self.client.getJointInfo(self.robot, j)[2] != pybullet.JOINT_FIXED]
        self.joint_names = [self.client.getJointInfo(self.robot, j)[1].decode() for j in self.joints]
        self.ee_link = self.client.getNumJoints(self.robot) - 1 if config.ee_link < 0 else config.ee_link
        boxes = {name: (lo, hi, rgba) for name, lo, hi, rgba in config.scene_boxes()}
        self.obstacles = [self._box(*boxes["obstacle"]), self._box(*boxes["self_collision"])]
        self._box(*boxes["goal"], collides=False)
        self.table = self._box((-1.0, -1.0, -0.05), (1.5, 1.0, 0.0), (0.8, 0.7, 0.6, 1.0))
        if gui:
            self.client.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)  # the scene only, no side panels
            self.client.configureDebugVisualizer(pybullet.COV_ENABLE_SHADOWS, 0)  # frames fast on software GL too
            self.client.resetDebugVisualizerCamera(**self.camera())

    def camera(self) -> dict:
        """The subject's viewpoint (paper Fig. 1): from the front and above, the wall between
        the start block (left) and the goal (right), the whole arm in view."""
        cfg = self.config
        target = (np.asarray(cfg.ws_lo) + cfg.ws_hi) / 2
        return {"cameraDistance": 1.0, "cameraYaw": 65.0, "cameraPitch": -25.0,
                "cameraTargetPosition": [float(target[0]) - 0.1, float(target[1]), float(target[2]) - 0.1]}

    def render(self, width: int, height: int) -> np.ndarray:
        """An RGB image (height, width, 3) of the scene from camera(), by pybullet's CPU renderer."""
        cam = self.camera()
        view = self.client.computeViewMatrixFromYawPitchRoll(cam["cameraTargetPosition"], cam["cameraDistance"],
                                                             cam["cameraYaw"], cam["cameraPitch"], 0.0, 2)
        projection = self.client.computeProjectionMatrixFOV(80.0, width / height, 0.05, 10.0)  # as the GUI's
        _, _, rgba, _, _ = self.client.getCameraImage(width, height, view, projection,
                                                      renderer=pybullet.ER_TINY_RENDERER)
        return np.asarray(rgba, np.uint8).reshape(height, width, 4)[:, :, :3]

    def screen(self) -> np.ndarray | None:
        """The window's pixels as the X server holds them (None without a readable X display)."""
        from PIL import ImageGrab
        try:
            return np.asarray(ImageGrab.grab(bbox=(0, 0, *self.WINDOW), xdisplay=os.environ.get("DISPLAY")))
        except OSError:
            return None

    def first_seen(self, poses, period_s: float) -> int | None:
        """Show `poses` one every period_s until the window's pixels differ from before the
        first (a pose a fraction of a step on can look the same); the index of the pose that
        made them change, or None (no readable screen, or no change)."""
        before = self.screen() if self.gui else None
        for i, angles in enumerate(poses):
            self.set_joints(angles)
            deadline = time.monotonic() + period_s
            while before is not None and time.monotonic() < deadline:
                now = self.screen()
                if now is not None and now.shape == before.shape and not np.array_equal(now, before):
                    return i
                time.sleep(0.002)
        return None

    def _box(self, lo, hi, rgba, collides: bool = True):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        half = (hi - lo) / 2
        c = self.client
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half.tolist()) if collides else -1
        visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=rgba)
        return c.createMultiBody(0, shape, visual, basePosition=((lo + hi) / 2).tolist())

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

    def close(self) -> None:
        self.client.disconnect()
