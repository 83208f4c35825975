import numpy as np
from bci_sim.grid import UNREACHABLE, optimal_actions, shortest_path_lengths, spl, states_on_shortest_paths


def line_world():
    """States 0-1-2-3 on a line; 4 is a wall next to 1; actions: 0 right, 1 left, 2 into the wall."""
    nxt = np.array([[1, 0, 0], [2, 0, 4], [3, 1, 2], [3, 2, 3], [4, 4, 4]])
    free = np.array([True, True, True, True, False])
    return nxt, free


def test_bfs_counts_steps_and_skips_walls():
    nxt, free = line_world()
    dist = shortest_path_lengths(nxt, free, goal=3)
    assert dist.tolist()[:4] == [3, 2, 1, 0]
    assert dist[4] == UNREACHABLE


def test_optimal_actions_move_towards_goal_only():
    nxt, free = line_world()
    dist = shortest_path_lengths(nxt, free, goal=3)
    opt = optimal_actions(nxt, free, dist)
    assert opt[:3].tolist() == [[True, False, False]] * 3
    assert not opt[3].any()  # at the goal nothing is optimal
    assert not opt[4].any()


def test_states_on_shortest_paths_follow_every_optimal_action_from_the_starts():
    # a 2 x 3 grid, goal at the top right (5); actions right, up, left
    #   3 4 5
    #   0 1 2
    nxt = np.array([[1, 3, 0], [2, 4, 0], [2, 5, 1], [4, 3, 3], [5, 4, 3], [5, 5, 4]])
    free = np.ones(6, bool)
    opt = optimal_actions(nxt, free, shortest_path_lengths(nxt, free, goal=5))
    assert states_on_shortest_paths(nxt, opt, starts=[0]).tolist() == [0, 1, 2, 3, 4, 5]
    assert states_on_shortest_paths(nxt, opt, starts=[4]).tolist() == [4, 5]
    assert states_on_shortest_paths(nxt, opt, starts=[1, 3]).tolist() == [1, 2, 3, 4, 5]


def test_spl():
    assert spl(True, 33, 33) == 1.0
    assert spl(True, 33, 66) == 0.5
    assert spl(False, 33, 33) == 0.0
    assert spl(True, 33, 10) == 1.0  # never above 1
