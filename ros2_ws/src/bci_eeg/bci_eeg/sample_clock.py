"""Stream timing (core: no rclpy): sample indices from timestamps (SampleCounter), and a
time -> the sample taken then, from the stamps the chunks carry (SampleClock)."""
import bisect

import numpy as np

# Consecutive samples' timestamps further apart than this (beyond one sample) mean samples were
# lost; closer, a late push: LSL stamps a chunk when the driver pushes it, unless it gives times.
GAP_TOLERANCE_S = 0.25


class SampleClock:
    """A time on the stream's clock -> the sample taken then.

    A chunk's stamp is when its first sample was taken, late by however long the driver took
    to push it (LSL stamps a chunk when it is pushed, unless the driver gives the time). So the
    clock takes, among the chunks of the window_s before the time, the one that implies the
    earliest time for sample 0 (the one pushed soonest), and counts at the nominal rate from
    it. A window and not the whole session: an amplifier's real rate differs from its nominal
    one (50 ppm is 0.18 s an hour), and the stamps follow the real one."""

    def __init__(self, sfreq: float, window_s: float = 5.0, keep_s: float = float("inf")):
        self.sfreq, self.window_s = sfreq, window_s
        self.keep_s = max(keep_s, window_s)  # chunks stamped this long before the newest are let go
        self.stamps, self.zeros = [], []     # per chunk, by stamp: its stamp, the time it implies for sample 0

    def add(self, first_sample: int, stamp_s: float) -> None:
        at = bisect.bisect(self.stamps, stamp_s)  # chunks may come out of order
        self.stamps.insert(at, stamp_s)
        self.zeros.insert(at, stamp_s - first_sample / self.sfreq)
        old = bisect.bisect_left(self.stamps, self.stamps[-1] - self.keep_s)
        if old > len(self.stamps) // 2:  # let go in bulk, not one by one
            del self.stamps[:old], self.zeros[:old]

    def sample_at(self, t_s: float) -> int:
        last = bisect.bisect(self.stamps, t_s)
        if last == 0:  # before the first chunk: by the first window's
            last = bisect.bisect(self.stamps, self.stamps[0] + self.window_s)
        since = bisect.bisect_left(self.stamps, self.stamps[last - 1] - self.window_s)
        return int(round((t_s - min(self.zeros[since:last])) * self.sfreq))


class SampleCounter:
    """Sample indices for timestamped samples, block after block: continuous, but for a jump in
    the timestamps of more than GAP_TOLERANCE_S, which skips the samples that never came."""

    def __init__(self, sfreq: float):
        self.sfreq = sfreq
        self.last_stamp = None  # of the last sample placed
        self.next_sample = 0

    def place(self, stamps: np.ndarray) -> list:
        """-> (start, stop, first_sample) of each run of samples[start:stop] without a jump."""
        before = stamps[0] - 1.0 / self.sfreq if self.last_stamp is None else self.last_stamp
        steps = np.diff(stamps, prepend=before)
        cuts = set(np.flatnonzero(steps > 1.0 / self.sfreq + GAP_TOLERANCE_S).tolist())
        bounds = sorted({0, *cuts, len(stamps)})
        out = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            first = self.next_sample + (int(round(steps[a] * self.sfreq)) - 1 if a in cuts else 0)
            self.next_sample = first + b - a
            out.append((a, b, first))
        self.last_stamp = float(stamps[-1])
        return out
