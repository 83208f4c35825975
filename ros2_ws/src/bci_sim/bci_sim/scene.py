"""What every task's pybullet scene shares: a private client (DIRECT, or the subject's GUI
window), boxes, the camera image and the window's pixels read back from the X server."""
import abc
import contextlib
import ctypes
import ctypes.util
import functools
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
    x11 = libx11()
    if x11 is None:
        yield f"needs libX11 to open a window on DISPLAY={display}"
        return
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


class XImage(ctypes.Structure):
    """The head of Xlib's XImage, as far as reading a ZPixmap needs it."""
    _fields_ = [("width", ctypes.c_int), ("height", ctypes.c_int), ("xoffset", ctypes.c_int),
                ("format", ctypes.c_int), ("data", ctypes.c_void_p), ("byte_order", ctypes.c_int),
                ("bitmap_unit", ctypes.c_int), ("bitmap_bit_order", ctypes.c_int), ("bitmap_pad", ctypes.c_int),
                ("depth", ctypes.c_int), ("bytes_per_line", ctypes.c_int), ("bits_per_pixel", ctypes.c_int),
                ("red_mask", ctypes.c_ulong), ("green_mask", ctypes.c_ulong), ("blue_mask", ctypes.c_ulong)]


@functools.cache
def libx11() -> ctypes.CDLL | None:
    """Xlib, with the signatures of the calls made here (None where it is not installed)."""
    lib = ctypes.util.find_library("X11")
    if lib is None:
        return None
    x11 = ctypes.CDLL(lib)
    pointer, ulong = ctypes.c_void_p, ctypes.c_ulong
    for name, args, result in (("XOpenDisplay", [ctypes.c_char_p], pointer), ("XCloseDisplay", [pointer], ctypes.c_int),
                               ("XDefaultScreen", [pointer], ctypes.c_int),
                               ("XRootWindow", [pointer, ctypes.c_int], ulong),
                               ("XDisplayWidth", [pointer, ctypes.c_int], ctypes.c_int),
                               ("XDisplayHeight", [pointer, ctypes.c_int], ctypes.c_int),
                               ("XGetImage", [pointer, ulong, ctypes.c_int, ctypes.c_int, ctypes.c_uint, ctypes.c_uint,
                                              ulong, ctypes.c_int], ctypes.POINTER(XImage)),
                               ("XDestroyImage", [ctypes.POINTER(XImage)], ctypes.c_int)):
        getattr(x11, name).argtypes, getattr(x11, name).restype = args, result
    # pybullet's GUI thread uses Xlib beside the sim's own thread, which Xlib allows once
    # XInitThreads has run before any other Xlib call (x_display's comes before pybullet's GUI)
    x11.XInitThreads()
    return x11


class XScreen:
    """The screen's pixels read over a connection of our own to the X server, kept open, where
    PIL's ImageGrab opens one per grab and reads the whole screen: with the sim's window open
    on Xvfb, p50 1.6 ms a grab of the window against 3.0 ms (2-core AMD EPYC VM; the README has
    the onsets side by side). A motion's onset is stamped only as soon as the grab that sees it ends."""

    ALL_PLANES, Z_PIXMAP, LSB_FIRST = 0xFFFFFFFF, 2, 0

    def __init__(self, display: str):
        self.x11 = libx11()
        self.connection = self.x11.XOpenDisplay(display.encode()) if self.x11 and display else None
        if self.connection:
            x11, connection = self.x11, self.connection
            screen = x11.XDefaultScreen(connection)
            self.root = x11.XRootWindow(connection, screen)
            self.size = x11.XDisplayWidth(connection, screen), x11.XDisplayHeight(connection, screen)

    def grab(self, width: int, height: int) -> np.ndarray | None:
        """The top-left width x height pixels, RGB (height, width, 3), cut to the screen's size
        (Xlib's default error handler ends the process on a rectangle past the root window's
        edge); None without a connection or in a pixel format other than 32 bits."""
        if not self.connection:
            return None
        image = self.x11.XGetImage(self.connection, self.root, 0, 0, min(width, self.size[0]),
                                   min(height, self.size[1]), self.ALL_PLANES, self.Z_PIXMAP)
        if not image:
            return None
        try:
            head = image.contents
            if head.bits_per_pixel != 32:
                return None
            # Xlib's buffer, seen in place: the channel selection below is the one copy made of it
            raw = np.ctypeslib.as_array(ctypes.cast(head.data, ctypes.POINTER(ctypes.c_uint8)),
                                        shape=(head.height, head.bytes_per_line // 4, 4))
            byte = [((mask & -mask).bit_length() - 1) // 8 for mask in (head.red_mask, head.green_mask, head.blue_mask)]
            return raw[:, :head.width, [b if head.byte_order == self.LSB_FIRST else 3 - b for b in byte]]
        finally:
            self.x11.XDestroyImage(image)

    def close(self) -> None:
        if self.connection:
            self.x11.XCloseDisplay(self.connection)
            self.connection = None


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
            self.x_screen = XScreen(os.environ["DISPLAY"]) if gui else None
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
        return self.x_screen.grab(*self.WINDOW) if self.x_screen else None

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
        if self.x_screen:
            self.x_screen.close()
