"""Discrete grids, shortest paths and SPL: task-independent and pure numpy."""
import numpy as np

UNREACHABLE = np.iinfo(np.int32).max


def shortest_path_lengths(next_state: np.ndarray, free: np.ndarray, goal) -> np.ndarray:
    """Steps from every state to the nearest of `goal` (one state or many), breadth first.

    next_state[s, a] is the state reached by action a from s (itself when blocked);
    transitions into non-free states (collisions) are not part of any path. Vectorised by
    levels: the states one step before the frontier are found with one array pass each.
    """
    n_states = len(next_state)
    moves = (next_state != np.arange(n_states)[:, None]) & free[next_state] & free[:, None]
    dist = np.full(n_states, UNREACHABLE, dtype=np.int32)
    frontier = np.zeros(n_states, bool)
    frontier[np.atleast_1d(goal)] = True
    level = 0
    while frontier.any():
        dist[frontier] = level
        level += 1
        frontier = (dist == UNREACHABLE) & (frontier[next_state] & moves).any(axis=1)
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


def states_on_shortest_paths(next_state: np.ndarray, optimal: np.ndarray, starts) -> np.ndarray:
    """Every state that some shortest path from one of `starts` passes through (goals included):
    the states a greedy policy has to get right, and the only ones, to score SPL 1."""
    on_path = np.zeros(len(next_state), bool)
    frontier = np.zeros(len(next_state), bool)
    frontier[np.atleast_1d(starts)] = True
    while frontier.any():
        on_path |= frontier
        reached = np.zeros_like(frontier)
        reached[next_state[frontier][optimal[frontier]]] = True
        frontier = reached & ~on_path
    return np.flatnonzero(on_path)
