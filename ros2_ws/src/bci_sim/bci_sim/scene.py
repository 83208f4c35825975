"""What every task's pybullet scene shares: a private client (DIRECT, or the subject's GUI
window), boxes, the camera image and the window's pixels read back from the X server."""
import abc
import contextlib
import ctypes
import ctypes.util
import os
import sys
import threading
import time

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils import bullet_client


def resolve_urdf(path: str) -> str:
    """A URDF path as given, or relative to pybullet_data (e.g. 'xarm/xarm6_robot.urdf')."""
    if os.path.isabs(path) or os.path.exists(path):
        return os.path.abspath(path)
    return os.path.join(pybullet_data.getDataPath(), path)


def package_asset(uri: str, urdf: str) -> bytes | None:
    """The file a URDF's `package://<pkg>/<path>` mesh URI names, looked up beside the URDF (as
    pybullet_data lays out xarm_description and husky), for the Foxglove live view; None for anything
    else, including a path that would leave the URDF's folder."""
    if not uri.startswith("package://"):
        return None
    root = os.path.realpath(os.path.dirname(resolve_urdf(urdf)))
    path = os.path.realpath(os.path.join(root, uri[len("package://"):]))
    if not path.startswith(root + os.sep) or not os.path.isfile(path):
        return None
    with open(path, "rb") as f:
        return f.read()


@contextlib.contextmanager
def stdout_to_stderr():
    """What C code (pybullet) writes to file descriptor 1 goes to 2 instead, for the duration:
    a command's stdout may carry JSON."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


DISPLAY_WAIT_S = 5.0  # a remote DISPLAY whose host is gone holds XOpenDisplay for TCP's own timeout (minutes)
# An X server started bare (`Xvfb :1 &`) resets when its last client leaves, and refuses connections
# meanwhile: under load 70 of 200 connections right after a disconnect, for up to 0.21 s (2-core AMD EPYC VM)
RESET_WAIT_S = 1.0


def display_error() -> str:
    """Why pybullet's GUI cannot open here, '' when it can."""
    with x_display() as why:
        return why


@contextlib.contextmanager
def x_display():
    """Asks the X server at DISPLAY first, as any X client would (without one that answers,
    pybullet's GUI connect never returns), and yields why the GUI cannot open ('' when it can),
    holding the connection while the block runs: a GUI that connects inside it meets no reset."""
    display = os.environ.get("DISPLAY", "")
    if not display:
        yield "needs a display: set DISPLAY (or run under xvfb-run)"
        return
    lib = ctypes.util.find_library("X11")
    if lib is None:
        yield f"needs libX11 to open a window on DISPLAY={display}"
        return
    x11 = ctypes.CDLL(lib)
    x11.XOpenDisplay.argtypes, x11.XOpenDisplay.restype = [ctypes.c_char_p], ctypes.c_void_p
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    refused_until = time.monotonic() + RESET_WAIT_S
    while True:
        opened = []  # ctypes lets go of the GIL in the call: a thread can wait on it with a time limit
        asking = threading.Thread(target=lambda: opened.append(x11.XOpenDisplay(display.encode())), daemon=True)
        asking.start()
        asking.join(DISPLAY_WAIT_S)
        if not opened:
            yield f"needs an X server at DISPLAY={display}, and none answered within {DISPLAY_WAIT_S:g} s"
            return
        if opened[0] or time.monotonic() > refused_until:
            break
        time.sleep(0.05)
    if not opened[0]:
        yield f"needs an X server at DISPLAY={display}, and none answers: start one (Xvfb {display} &), or run " \
              "under xvfb-run"
        return
    try:
        yield ""
    finally:
        x11.XCloseDisplay(opened[0])


class PybulletScene(abc.ABC):
    """Subclasses load their robot and bodies, and say where the camera looks (camera())
    and how a pose is shown (set_joints())."""

    WINDOW = (800, 600)  # the subject's window, placed at the screen's top-left corner

    def __init__(self, gui: bool = False):
        options = f"--width={self.WINDOW[0]} --height={self.WINDOW[1]}" if gui else ""
        with x_display() if gui else contextlib.nullcontext("") as why:
            if why:
                raise ValueError(f"gui {why}")
            with stdout_to_stderr():  # pybullet prints "argv[0]=" on connect
                self.client = bullet_client.BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT,
                                                         options=options)
        self.gui = gui
        self.client.setAdditionalSearchPath(pybullet_data.getDataPath())

    def load_robot(self, urdf: str, position, **options) -> int:
        with stdout_to_stderr():  # the Husky's links without inertia: pybullet warns of each on stdout
            return self.client.loadURDF(resolve_urdf(urdf), position, **options)

    def show(self) -> None:
        """Once the bodies are loaded: the subject's window shows the scene only, from camera()."""
        if self.gui:
            self.client.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)  # no side panels
            self.client.configureDebugVisualizer(pybullet.COV_ENABLE_SHADOWS, 0)  # frames fast on software GL too
            self.client.resetDebugVisualizerCamera(**self.camera())

    @abc.abstractmethod
    def camera(self) -> dict:
        """resetDebugVisualizerCamera's arguments: where the subject looks from."""

    @abc.abstractmethod
    def set_joints(self, angles) -> None:
        """Show the robot at a pose of the task's joint_states."""

    def box(self, lo, hi, rgba, collides: bool = True) -> int:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        half = (hi - lo) / 2
        c = self.client
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half.tolist()) if collides else -1
        visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=rgba)
        return c.createMultiBody(0, shape, visual, basePosition=((lo + hi) / 2).tolist())

    def render(self, width: int, height: int) -> np.ndarray:
        """An RGB image (height, width, 3) of the scene from camera(), by pybullet's CPU renderer."""
        cam = self.camera()
        view = self.client.computeViewMatrixFromYawPitchRoll(cam["cameraTargetPosition"], cam["cameraDistance"],
                                                             cam["cameraYaw"], cam["cameraPitch"], 0.0, 2)
        projection = self.client.computeProjectionMatrixFOV(80.0, width / height, 0.05, 50.0)  # as the GUI's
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

    def close(self) -> None:
        with stdout_to_stderr():  # a GUI's threads say goodbye on stdout
            self.client.disconnect()
