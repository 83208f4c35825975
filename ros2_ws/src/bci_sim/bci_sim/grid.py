"""Discrete grids, shortest paths and SPL: task-independent and pure numpy."""
from collections import deque

import numpy as np

UNREACHABLE = np.iinfo(np.int32).max


def shortest_path_lengths(next_state: np.ndarray, free: np.ndarray, goal: int) -> np.ndarray:
    """Steps from every state to `goal` by breadth-first search on the reversed graph.

    next_state[s, a] is the state reached by action a from s (itself when blocked);
    transitions into non-free states (collisions) are not part of any path.
    """
    n_states, n_actions = next_state.shape
    predecessors = [[] for _ in range(n_states)]
    for s in np.flatnonzero(free):
        for a in range(n_actions):
            t = next_state[s, a]
            if t != s and free[t]:
                predecessors[t].append(s)
    dist = np.full(n_states, UNREACHABLE, dtype=np.int32)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        t = queue.popleft()
        for s in predecessors[t]:
            if dist[s] == UNREACHABLE:
                dist[s] = dist[t] + 1
                queue.append(s)
    return dist


def optimal_actions(next_state: np.ndarray, free: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Boolean (states, actions): action a starts a shortest path from s."""
    nxt_dist = dist[next_state]
    moving = next_state != np.arange(len(next_state))[:, None]
    reachable = dist[:, None] != UNREACHABLE
    return moving & free[next_state] & reachable & (nxt_dist == dist[:, None] - 1)


def spl(success: bool, optimal_steps: int, steps: int) -> float:
    """Success weighted by (normalised inverse) Path Length, Anderson et al. 2018."""
    if not success:
        return 0.0
    return optimal_steps / max(steps, optimal_steps)
