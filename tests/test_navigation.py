"""The navigation task: geometry, the lattice's shortest paths, pybullet's facts, and a short
run of the real graph on it."""
import json
import pathlib
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from bci_learning.run_summary import load_run, read_topics
from bci_sim.grid import UNREACHABLE
from bci_sim.navigation import FORWARD, LEFT, RIGHT, NavigationEnv, wrap
from bci_sim.navigation_world import NavigationWorld
from bci_sim.table_env import OUTCOME_COLLISION, OUTCOME_GOAL
from bci_sim.tasks import make_env
from graph_run import ROOT, launch, replay_matches


@pytest.fixture(scope="module")
def env():
    return NavigationEnv(seed=0)


def test_paper_geometry(env):
    cfg = env.config
    assert cfg.arena == (11.0, 12.0) and cfg.max_steps == 120
    assert env.observation_space.shape == (13,) and env.action_space.n == 3
    poses = env.table.joints[env.starts]
    assert len(env.starts) == 25 and np.ptp(poses[:, 0]) == pytest.approx(0.2) and np.ptp(poses[:, 1]) == pytest.approx(0.2)
    assert not env.table.collision[env.starts].any()
    assert set(env.table.dist[env.starts].tolist()) <= set(range(17, 20))  # paper: optimal paths of 17-19 steps


def test_actions_move_0_3_m_forward_and_turn_30_deg(env):
    t = env.table
    free = np.flatnonzero(~t.collision)[::97]
    step = t.joints[t.next_state[free, FORWARD], :2] - t.joints[free, :2]
    assert np.all(np.abs(np.hypot(step[:, 0], step[:, 1]) - 0.3) < 0.011)  # the lattice vector nearest 0.3 m
    heading = np.arctan2(step[:, 1], step[:, 0])
    assert np.all(np.abs(wrap(heading - t.joints[free, 2])) < np.radians(2))  # along the heading
    for action, sign in ((LEFT, 1), (RIGHT, -1)):
        after = t.joints[t.next_state[free, action]]
        assert np.allclose(after[:, :2], t.joints[free, :2])
        assert np.allclose(wrap(after[:, 2] - t.joints[free, 2]), sign * np.radians(30), atol=1e-5)


def test_observation_is_lasers_goal_and_yaw(env):
    cfg, t = env.config, env.table
    obs = t.observation[env.starts[0]]
    x, y, yaw = t.joints[env.starts[0]]
    assert obs[10] == pytest.approx(np.hypot(cfg.goal[0] - x, cfg.goal[1] - y), abs=1e-5)
    assert obs[11] == pytest.approx(wrap(np.arctan2(cfg.goal[1] - y, cfg.goal[0] - x) - yaw), abs=1e-5)
    assert obs[12] == pytest.approx(yaw)
    # the lasers at +-10 deg hit the first obstacle's near face, x = 3.3 m
    assert obs[4] == pytest.approx((3.3 - x) / np.cos(np.radians(10)), abs=0.01)
    assert obs[5] == pytest.approx((3.3 - x) / np.cos(np.radians(10)), abs=0.01)
    assert 0 <= t.observation[:, :10].min() and t.observation[:, :10].max() <= cfg.laser_max


def test_table_agrees_with_pybullet(env):
    """Collision and lasers of sampled poses asked of a fresh pybullet scene again."""
    cfg, t = env.config, env.table
    world = NavigationWorld(cfg)
    try:
        rng = np.random.default_rng(0)
        near = np.flatnonzero(t.collision)[rng.integers(t.collision.sum(), size=100)]
        far = np.flatnonzero(~t.collision)[rng.integers((~t.collision).sum(), size=100)]
        for s in np.r_[near, far]:
            assert world.collides(t.joints[s]) == t.collision[s], t.joints[s]
        for s in far[:20]:
            x, y, yaw = t.joints[s]
            ranges = world.ranges(np.array([[x, y]]), yaw + cfg.laser_offsets())[0]
            assert np.allclose(ranges, t.observation[s, :10], atol=1e-4)
    finally:
        world.close()


def test_shortest_paths_on_the_lattice(env):
    t = env.table
    free = ~t.collision
    known = free & (t.dist != UNREACHABLE) & ~t.goal
    # Bellman: every free state's distance is one more than its best successor's
    successor = np.where(free[t.next_state], t.dist[t.next_state], UNREACHABLE).astype(np.int64)
    assert np.array_equal(successor[known].min(axis=1) + 1, t.dist[known])
    assert np.array_equal(t.optimal[known], successor[known] == t.dist[known, None] - 1)
    # the oracle's good actions drive every start to the goal in the optimal number of steps
    states = env.starts.copy()
    for _ in range(int(t.dist[env.starts].max())):
        states = np.where(t.goal[states], states, t.next_state[states, t.optimal[states].argmax(1)])
        assert not t.collision[states].any()
    assert t.goal[states].all()


def test_episode_ends_and_rewards(env):
    obs, info = env.reset(options={"start_state": int(env.starts[0])})
    reward, terminated = None, False
    while not terminated:  # straight ahead into the first obstacle
        obs, reward, terminated, truncated, info = env.step(FORWARD)
        assert reward in (-0.05, -5.05)  # the step's -0.05 is paid on the last step too
    assert info["outcome"] == OUTCOME_COLLISION and reward == pytest.approx(-5.05)
    obs, info = env.reset(options={"start_state": int(env.starts[0])})
    while True:  # the oracle's path
        obs, reward, terminated, truncated, info = env.step(int(env.good_actions(info["state_id"]).argmax()))
        if terminated:
            break
    assert info["outcome"] == OUTCOME_GOAL and info["spl"] == 1.0 and reward == pytest.approx(10.0 - 0.05)
    rich = make_env("navigation", reward="rich")
    obs, info = rich.reset()
    _, reward, *_ = rich.step(LEFT)
    d, bearing = rich.table.observation[rich.state, 10:12]
    assert reward == pytest.approx(-0.01 * d - 0.003 * abs(bearing))


def test_yaw_is_animated_the_short_way_round(env):
    q0, q1 = np.array([1.0, 2.0, np.radians(165)]), np.array([1.0, 2.0, np.radians(-165)])
    assert env.interpolate(q0, q1, 0.5)[2] == pytest.approx(np.radians(180))


def test_robot_description_moves_the_husky_with_planar_joints(env):
    root = ET.fromstring(env.robot_description())
    joints = {j.get("name"): j for j in root.iter("joint")}
    assert [joints[n].get("type") for n in env.table.joint_names] == ["prismatic", "prismatic", "continuous"]
    assert joints["base_yaw"].find("child").get("link") == "base_footprint"
    assert all(m.get("filename").startswith("package://meshes/") for m in root.iter("mesh"))


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="unknown navigation config keys"):
        make_env("navigation", lasers=12)
    with pytest.raises(ValueError, match="table backend only"):
        make_env("navigation", backend="pybullet")


def test_graph_runs_the_navigation_task(tmp_path):
    """The same nodes, --task navigation: HF phase with queries, then PPO; the log replays on the core."""
    proc = launch(tmp_path, "nav", "--task", "navigation", "--labels", "6", "--no-aq", "--human-pace", "0.3",
                  "--feedback-timeout", "1.0", "--rl-steps", "1024", "--eval-every-rl", "1", "--seed", "2")
    out = proc.communicate(timeout=240)[0]
    assert proc.returncode == 0, out
    topics = read_topics(tmp_path / "nav")
    assert replay_matches(topics, 2, task="navigation") >= 6  # the HF phase: every step a query
    states = [m for _, m in topics["state"]]
    assert {len(m.observation) for m in states} == {13}
    queries = [m for _, m in topics["query"]]
    assert len(queries) >= 6 and all(0 <= q.action < 3 for q in queries)
    joints = [m for _, m in topics["joint_states"]]
    assert joints and list(joints[0].name) == ["base_x", "base_y", "base_yaw"]
    assert "base_x" in topics["robot_description"][0][1].data
    rollouts = [m for _, m in topics["rollout"]]
    assert sum(len(m.actions) for m in rollouts) >= 1024 and {m.obs_dim for m in rollouts} == {13}
    assert [m for _, m in topics["eval"] if m.policy_id == "rl"]
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "scripts"))
    from inspect_log import hf_path  # what inspect_log.py --view draws
    names, _, placed = hf_path(load_run(tmp_path / "nav", topics=("state", "query")))
    assert names == ("forward", "left", "right")  # not the arm's six
    env = make_env("navigation")  # each query where the Husky stood (it drew the lasers' ranges as a position)
    assert len(placed) == len(queries) and all(np.allclose(at, env.position(q.state_id), atol=1e-5)
                                               for _, q, at in placed)
    # the checkpointed policies run again in the arena: the Husky's URDF warnings stay off the JSON
    gif = tmp_path / "rl.gif"
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), str(tmp_path / "nav"), "--policy", "rl",
                        "--gif", str(gif), "--episodes", "1", "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    figures = json.loads(p.stdout)
    assert figures["task"] == "navigation" and figures["policies"]["rl"]["n_starts"] == len(env.starts)
    assert figures["policies"]["rl"]["logged_spl"] == pytest.approx(figures["policies"]["rl"]["spl"])
    assert gif.stat().st_size > 1000
