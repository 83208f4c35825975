import numpy as np
import pytest
from bci_sim.grid import UNREACHABLE, shortest_path_lengths
from bci_sim.reaching import ReachingConfig, ReachingEnv, transitions
from bci_sim.table_env import OUTCOME_COLLISION, OUTCOME_GOAL, OUTCOME_TIMEOUT


def test_paper_geometry(reaching_env):
    cfg = reaching_env.config
    assert cfg.shape == (21, 21, 11)
    assert np.allclose(cfg.spacing, [0.025, 0.05, 0.0675])
    starts = cfg.start_states()
    assert len(starts) == 9 * 3 * 3
    dist = reaching_env.table.dist[starts]
    assert dist.min() == 33 and dist.max() == 41   # the paper: optimal paths of 33-41 steps


def test_obstacle_must_be_gone_around(reaching_env):
    cfg, table = reaching_env.config, reaching_env.table
    goal = cfg.cell_index(cfg.goal_cell)
    without_wall = shortest_path_lengths(table.next_state, table.reachable.copy(), goal)
    starts = cfg.start_states()
    assert np.all(table.dist[starts] > without_wall[starts])
    # every shortest path climbs to the top layer to pass over the wall
    s = int(starts[0])
    top = 0
    while s != goal:
        s = int(table.next_state[s, np.flatnonzero(table.optimal[s])[0]])
        top = max(top, cfg.index_cell(s)[2])
    assert top == cfg.shape[2] - 1


def test_observation_is_position_and_lasers(reaching_env):
    obs, info = reaching_env.reset(options={"start_state": int(reaching_env.starts[0])})
    assert obs.shape == (9,) and obs.dtype == np.float32
    assert np.allclose(obs[:3], reaching_env.config.cell_position(reaching_env.config.index_cell(info["state_id"])))
    assert np.all(obs[3:] >= 0) and np.all(obs[3:] <= reaching_env.config.laser_max)
    # the wall is ahead along +y: the +y laser sees it before the workspace face
    y_to_face = reaching_env.config.ws_hi[1] - obs[1]
    assert obs[3 + 2] < y_to_face


def test_table_and_pybullet_backends_agree():
    table_env, live_env = ReachingEnv(seed=3), ReachingEnv(seed=3, backend="pybullet")
    rng = np.random.default_rng(0)
    try:
        a, b = table_env.reset(), live_env.reset()
        assert np.allclose(a[0], b[0], atol=1e-6)
        for action in rng.integers(0, 6, 150):
            ra, rb = table_env.step(action), live_env.step(action)
            assert np.allclose(ra[0], rb[0], atol=1e-5)
            assert ra[1:4] == rb[1:4] and ra[4]["state_id"] == rb[4]["state_id"]
            if ra[2] or ra[3]:
                table_env.reset(), live_env.reset()
    finally:
        live_env.close()


def test_optimal_path_reaches_goal_with_spl_one(reaching_env):
    reaching_env.reset(options={"start_state": int(reaching_env.starts[5])})
    total, steps = 0.0, 0
    while True:
        a = int(np.flatnonzero(reaching_env.good_actions(reaching_env.state))[0])
        _, r, term, trunc, info = reaching_env.step(a)
        total += r
        steps += 1
        if term or trunc:
            break
    assert info["outcome"] == OUTCOME_GOAL and info["spl"] == 1.0 and steps == info["optimal_steps"]
    assert total == pytest.approx(-0.05 * steps + 10.0)


def test_collision_ends_episode_with_penalty(reaching_env):
    cfg = reaching_env.config
    reaching_env.reset(options={"start_state": int(reaching_env.starts[0])})
    while True:  # straight along +y runs into the wall
        _, r, term, trunc, info = reaching_env.step(2)
        if term or trunc:
            break
    assert info["outcome"] == OUTCOME_COLLISION and r == pytest.approx(-5.05)
    assert cfg.index_cell(info["state_id"])[1] == 10


def test_leaving_the_workspace_is_a_collision_when_asked():
    env = ReachingEnv(ReachingConfig(boundary_collides=True))
    env.reset(options={"start_state": int(env.starts[0])})
    env.step(5)                                             # -z to the floor layer
    _, r, term, _, info = env.step(5)                       # -z again: out of the workspace
    assert term and info["outcome"] == OUTCOME_COLLISION and r == pytest.approx(-5.05)
    assert env.config.index_cell(info["state_id"])[2] == 0


def test_timeout_after_80_steps_and_blocked_moves_stay_put(reaching_env):
    env = reaching_env
    env.reset(options={"start_state": int(env.starts[0])})
    for _ in range(80):
        _, _, term, trunc, info = env.step(5)  # -z: blocked at the floor after a step
    assert not term and trunc and info["outcome"] == OUTCOME_TIMEOUT and info["step"] == 80


def test_rich_reward_grows_near_goal():
    env = ReachingEnv(ReachingConfig(reward="rich"))
    env.reset(options={"start_state": int(env.starts[0])})
    _, r_far, *_ = env.step(2)
    assert r_far == pytest.approx(-0.01 * np.linalg.norm(env.observe(env.state)[:3] - env.goal_position))


def test_starts_are_seeded(reaching_env):
    first = [ReachingEnv(seed=7).reset()[1]["state_id"] for _ in range(2)]
    assert first[0] == first[1]
    env = ReachingEnv(seed=7)
    picks = {env.reset()[1]["state_id"] for _ in range(200)}
    assert len(picks) > 40 and picks <= set(env.starts.tolist())


def test_bad_input_is_refused(reaching_env):
    reaching_env.reset()
    with pytest.raises(ValueError, match="action"):
        reaching_env.step(6)
    with pytest.raises(ValueError, match="backend"):
        ReachingEnv(backend="mujoco")
    with pytest.raises(ValueError, match="unknown reaching config"):
        ReachingConfig.from_dict({"wall_height": 1})


def test_transitions_stay_inside_grid():
    cfg = ReachingConfig()
    nxt = transitions(cfg, np.ones(cfg.n_states, bool))
    corner = cfg.cell_index((0, 0, 0))
    assert nxt[corner, 1] == corner and nxt[corner, 3] == corner and nxt[corner, 5] == corner
    assert nxt[corner, 0] == cfg.cell_index((1, 0, 0))
    assert (nxt >= 0).all() and (nxt < cfg.n_states).all()
    assert UNREACHABLE > cfg.n_states


@pytest.mark.parametrize("action, outcome", [(2, "collisions"), (5, "timeouts")])  # +y into the wall; -z to the floor
def test_evaluate_counts_how_each_start_ends(reaching_env, action, outcome):
    result = reaching_env.evaluate(lambda obs: np.full(len(obs), action))
    assert result[outcome] == result["n_starts"] == len(reaching_env.starts)
    assert result["goals"] == 0 and result["spl"] == 0.0
