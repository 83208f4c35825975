"""Random draws keyed by (run seed, stream, episode, step).

Every random choice in the system comes from a generator built from its key, never from
a generator shared across callbacks, so the ROS graph and the one-process driver make
the same choices whatever the order in which messages arrive.
"""
import zlib

import numpy as np


def stream_id(name: str) -> int:
    """A stable 32-bit id for a stream name (Python's hash() is salted per process)."""
    return zlib.crc32(name.encode())


def keyed_rng(seed: int, stream: str, *key: int) -> np.random.Generator:
    """Generator for one decision; the same (seed, stream, key) always draws the same."""
    return np.random.default_rng([int(seed), stream_id(stream), *(int(k) for k in key)])
