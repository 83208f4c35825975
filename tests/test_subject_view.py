"""The subject's view: the sim's pybullet window on a virtual X screen (Xvfb), read back
pixel by pixel, and the on-screen onsets the queries carry."""
import contextlib
import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from bci_learning.run_summary import read_topics
from bci_sim.node_utils import seconds
from bci_sim.reaching import ReachingConfig, load_table
from bci_sim.reaching_world import ReachingWorld
from graph_run import ROOT, launch, read_start, stamp
from PIL import Image, ImageGrab


@contextlib.contextmanager
def xvfb(size: str = "1024x768x24"):
    """An X display of our own: Xvfb (scripts/test_deps.sh installs it) on a free number."""
    number = next(n for n in range(90, 200) if not os.path.exists(f"/tmp/.X{n}-lock")
                  and not os.path.exists(f"/tmp/.X11-unix/X{n}"))
    server = subprocess.Popen(["Xvfb", f":{number}", "-screen", "0", size, "-nolisten", "tcp"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 20
    while not os.path.exists(f"/tmp/.X11-unix/X{number}") and time.time() < deadline:
        time.sleep(0.05)
    assert server.poll() is None, "Xvfb did not start"
    try:
        yield f":{number}"
    finally:
        server.terminate()
        server.wait(10)


@pytest.fixture(scope="module")
def display():
    with xvfb() as name:
        yield name


def window(display) -> np.ndarray | None:
    """The window's pixels, or None when the X server refused the connection: PIL's ImageGrab
    connects for each grab, an Xvfb started bare resets whenever its last client leaves and
    refuses connections meanwhile, and a refused grab here (PIL's "X connection failed") is a
    frame missed, not a failure of the view."""
    try:
        return np.asarray(ImageGrab.grab(bbox=(0, 0, *ReachingWorld.WINDOW), xdisplay=display))
    except OSError:
        return None


def test_the_subject_sees_the_arm_move_and_queries_carry_its_on_screen_onset(tmp_path, display):
    pace = 0.6
    # the arbiter waits long for each onset: a loaded machine (CI's) has drawn the first frame
    # over 1 s late, and past --onset-timeout a query goes out stamped with its decision instead
    proc = launch(tmp_path, "gui", "--gui", "--labels", "6", "--no-aq", "--human-pace", str(pace),
                  "--feedback-timeout", "1.0", "--onset-timeout", "10", "--rl-steps", "0", "--seed", "9",
                  env={**os.environ, "DISPLAY": display})
    read_start(proc)
    shots, refused = [], 0
    while proc.poll() is None:  # the window as the X server holds it, until the run closes it
        shot = window(display)
        if shot is None:
            refused += 1
        else:
            shots.append(shot)
        time.sleep(0.1)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 0, out
    assert refused <= len(shots) // 10, f"{refused} grabs refused, {len(shots)} taken"

    def scene(shot):  # the wall (dark grey) and the arm's coloured links
        shot = shot.astype(int)
        return (shot.max(axis=2) < 70).mean(), (shot.max(axis=2) - shot.min(axis=2) > 100).mean()

    shows = [scene(s)[0] > 0.01 and scene(s)[1] > 0.001 for s in shots]
    assert any(shows), [scene(s) for s in shots]
    shown = shots[shows.index(True):]  # from the window's first frame (the nodes' start-up varies with load)
    showing = [s for s, ok in zip(shots, shows) if ok]
    assert len(showing) >= len(shown) // 2, [scene(s) for s in shown]
    moved = [(a != b).any(axis=2).sum() for a, b in zip(showing, showing[1:])]
    assert max(moved) > 200  # the arm moves on screen between frames
    if os.environ.get("BCI_SCREENSHOT"):  # the README's picture
        Image.fromarray(showing[len(showing) // 2]).save(os.environ["BCI_SCREENSHOT"])

    assert yaml.safe_load((tmp_path / "gui" / "params.yaml").read_text())["/bci/arbiter"]["ros__parameters"][
        "onset_timeout_s"] == 10
    topics = read_topics(tmp_path / "gui")
    queries = [q for _, q in topics["query"]]
    next_state = load_table(ReachingConfig()).next_state
    blocked = [next_state[q.state_id, q.action] == q.state_id for q in queries]  # the workspace's edge: the arm stays
    assert len(queries) == 6 and sum(blocked) == 1  # seed 9 runs into the edge once in its first six steps
    # a blocked move shows nothing new on screen: its onset is the pose's, never a frame still drawing
    assert [q.onset_source for q in queries] == ["pose" if b else "screen" for b in blocked]
    actions = {(a.episode, a.step): stamp(a) for _, a in topics["action"] if a.queried}
    onsets = {(o.episode, o.step): o for _, o in topics["onset"]}
    ended = {(s.episode, s.step): stamp(s) for _, s in topics["state"]}  # a motion ends with its next state
    joints = np.array([t for t, _ in topics["joint_states"]]) * 1e-9
    frames_per_motion = []
    for q in queries:
        onset = seconds(q.onset)
        decided = actions[(q.episode, q.step)]
        # the onset marks this motion, after its decision and before its end; how soon is
        # scripts/bench.py's figure (a loaded machine draws the first frame late, not never)
        assert 0 < onset - decided == pytest.approx(q.onset_delay_s, abs=0.01)
        if q is not queries[-1]:  # the last label ends the run while its motion may still be drawing
            assert onset < ended[(q.episode, q.step + 1)]
        assert stamp(onsets[(q.episode, q.step)]) == pytest.approx(onset, abs=1e-6)
        frames_per_motion.append(np.count_nonzero((joints >= onset) & (joints < onset + pace)))
    # animated over the human pace, not jumped (one motion on a loaded machine may drop frames)
    assert min(frames_per_motion) >= 3 and np.median(frames_per_motion) >= 0.5 * 30 * pace, frames_per_motion


def test_evaluate_plays_a_runs_policy_in_a_window_and_keeps_its_json_clean(tmp_path, display):
    """scripts/evaluate.py --gui: the greedy episode in a pybullet window, whose threads print
    their start and shutdown on stdout unless sent to stderr."""
    proc = launch(tmp_path, "short", "--labels", "3", "--no-aq", "--human-pace", "0.1", "--rl-steps", "0")
    assert proc.wait(timeout=120) == 0
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), str(tmp_path / "short"),
                        "--policy", "hf", "--gui", "--episodes", "1", "--pace", "0.01", "--json"],
                       capture_output=True, text=True, env={**os.environ, "DISPLAY": display}, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["policies"]["hf"]["version"] == 3
    assert "btShutDownExampleBrowser" in p.stderr  # the window was opened, and closed


def test_a_display_no_x_server_answers_is_refused_in_a_line_not_waited_on(tmp_path):
    """pybullet's GUI connect never returns without an X server (an ssh -X session gone, an
    Xvfb not started): the launcher, evaluate.py and the sim ask the server first."""
    from ament_index_python.packages import get_package_prefix
    free = next(n for n in range(300, 400) if not os.path.exists(f"/tmp/.X11-unix/X{n}"))
    env = {**os.environ, "DISPLAY": f":{free}", "ROS_DOMAIN_ID": "232", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    why = f"needs an X server at DISPLAY=:{free}, and none answers: start one (Xvfb :{free} &)"
    sim = pathlib.Path(get_package_prefix("bci_sim"), "lib", "bci_sim", "sim")
    for command, said in (([sys.executable, ROOT / "scripts" / "launch.py", "--gui", "--out", tmp_path], "--gui"),
                          ([sys.executable, ROOT / "scripts" / "evaluate.py", tmp_path, "--gui"], "--gui"),
                          ([sim, "--ros-args", "-p", "gui:=true"], "[sim] refused its parameters: gui")):
        p = subprocess.run([str(c) for c in command], capture_output=True, text=True, env=env, timeout=60)
        assert p.returncode == 2 and f"{said} {why}" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not list(tmp_path.iterdir())


# the sim's window, read back by the sim's own reader and by PIL's, with nothing moving in it
READ_BACK = """
import json, os, time
import numpy as np
from PIL import ImageGrab
from bci_sim.reaching import ReachingConfig, ReachingWorld
world = ReachingWorld(ReachingConfig(), gui=True)
world.show()
time.sleep(1.0)  # the window's first frames drawn
ours = world.screen()
theirs = np.asarray(ImageGrab.grab(bbox=(0, 0, *world.WINDOW), xdisplay=os.environ["DISPLAY"]))
world.close()
coloured = (ours.max(axis=2).astype(int) - ours.min(axis=2) > 100).mean()
print(json.dumps({"shape": ours.shape, "dtype": str(ours.dtype), "differ": int((ours != theirs).any(axis=2).sum()),
                  "coloured": coloured}))
"""


def test_the_sims_screen_reader_sees_the_pixels_pil_sees_and_keeps_to_a_small_screen(display):
    """scene.XScreen reads the window over a connection it keeps (PIL's ImageGrab opens one a
    grab, and a motion's onset is stamped only as precisely as a grab is quick): the same
    pixels in the same colour order, and on a screen smaller than the window only what is on it
    (a rectangle past the screen's edge is an X error that ends the process)."""
    from bci_sim.scene import XScreen
    p = subprocess.run([sys.executable, "-c", READ_BACK], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "DISPLAY": display})
    assert p.returncode == 0, p.stderr[-1000:]
    read = json.loads(p.stdout.strip().splitlines()[-1])
    assert read["shape"] == [600, 800, 3] and read["dtype"] == "uint8" and read["differ"] == 0
    assert read["coloured"] > 0.001  # the arm's links: a colour order swapped would not match PIL's
    with xvfb("640x480x24") as small:
        screen = XScreen(small)
        try:
            assert screen.grab(800, 600).shape == (480, 640, 3)
        finally:
            screen.close()
    assert XScreen("").grab(800, 600) is None


# a scene with nothing in it, opened and closed in a window as the sim opens its own
OPEN_AND_CLOSE = """
from bci_sim.scene import PybulletScene
class Empty(PybulletScene):
    def camera(self):
        return dict(cameraDistance=1.0, cameraYaw=0, cameraPitch=-30, cameraTargetPosition=[0, 0, 0])
    def set_joints(self, angles):
        pass
for _ in range(5):
    Empty(gui=True).close()
"""


def test_a_bare_x_server_resetting_after_its_last_client_left_still_takes_the_window(display):
    """An Xvfb started without -noreset resets each time its last client leaves, and refuses
    connections meanwhile, long enough to see on a loaded machine: the display check's own
    connection left it so, pybullet's connect right after it found no server ('cannot connect to
    X server'), and the sim died (or hung: pybullet's connect then never returns)."""
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(3)]
    try:
        p = subprocess.run([sys.executable, "-c", OPEN_AND_CLOSE], capture_output=True, text=True, timeout=120,
                           env={**os.environ, "DISPLAY": display})
    except subprocess.TimeoutExpired as hung:
        pytest.fail(f"pybullet's connect hung: {hung.stderr[-300:] if hung.stderr else ''}")
    finally:
        for b in busy:
            b.kill()
    assert p.returncode == 0 and "cannot connect to X server" not in p.stdout + p.stderr, p.stdout[-500:]


def test_a_remote_display_that_never_answers_is_refused_within_seconds(monkeypatch):
    """An X server's port that takes the connection and says nothing (a host gone behind a
    forwarded port, a hung server): XOpenDisplay would wait for TCP's own timeout, or forever."""
    import socket
    from bci_sim.scene import DISPLAY_WAIT_S, display_error

    def bound(port):
        try:
            silent.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False
    with socket.socket() as silent:
        port = next(p for p in range(6300, 6400) if bound(p))  # display :300 and on
        silent.listen()
        monkeypatch.setenv("DISPLAY", f"127.0.0.1:{port - 6000}")
        t = time.monotonic()
        why = display_error()
        waited = time.monotonic() - t
    assert why == f"needs an X server at DISPLAY=127.0.0.1:{port - 6000}, and none answered within 5 s"
    assert DISPLAY_WAIT_S <= waited < DISPLAY_WAIT_S + 2
