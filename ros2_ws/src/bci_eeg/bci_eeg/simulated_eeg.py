"""A simulated EEG amplifier and subject (core: no rclpy).

64 channels on MNE's `biosemi64` montage at 2048 Hz (the paper's BioSemi), in volts.
Background: spatially smooth 1/f sources (each a Gaussian patch on the scalp) plus
posterior alpha near 10 Hz plus sensor noise. Every action onset evokes a small response;
an action the ground truth marks bad adds an error-related potential at fronto-central
sites (FCz/Cz): a negativity near 250 ms, a positivity near 350 ms and a later
negativity, with per-subject amplitude and latency and per-trial latency jitter.

Everything is drawn from generators keyed by the subject's seed, so the same subject,
chunk sizes and events give the same signal.
"""
import mne
import numpy as np
from bci_sim.seeding import keyed_rng
from scipy.signal import lfilter

from .subjects import Subject

SFREQ = 2048.0
MONTAGE = "biosemi64"
PINK_B = np.array([0.049922035, -0.095993537, 0.050612699, -0.004408786])  # 1/f ("pinking") filter
PINK_A = np.array([1.0, -2.494956002, 2.017265875, -0.522189400])


def montage_positions() -> tuple:
    """(channel names, (n, 3) positions in m) of the biosemi64 montage."""
    montage = mne.channels.make_standard_montage(MONTAGE)
    pos = montage.get_positions()["ch_pos"]
    return list(pos), np.array([pos[n] for n in pos])


def scalp_patch(positions: np.ndarray, center: np.ndarray, width_m: float) -> np.ndarray:
    return np.exp(-np.sum((positions - center) ** 2, axis=1) / (2 * width_m ** 2))


def errp_waveform(t: np.ndarray, error: bool, amplitude: float) -> np.ndarray:
    """The evoked time course (t in s after onset, latencies already shifted): error trials
    N2 (250 ms) / P3 (350 ms) / late negativity (500 ms); correct trials a small P3."""
    g = lambda mu, sd: np.exp(-0.5 * ((t - mu) / sd) ** 2)
    if error:
        return amplitude * (-0.7 * g(0.25, 0.03) + 1.0 * g(0.35, 0.05) - 0.4 * g(0.50, 0.07))
    return amplitude * 0.25 * g(0.32, 0.06)


class SimulatedAmplifier:
    """Streams a subject's EEG in chunks; `mark(onset_sample, error)` places an evoked response."""

    def __init__(self, subject: Subject = Subject(), session: int = 0, sfreq: float = SFREQ):
        """session: which recording of this subject; the head (source layout) is the subject's,
        the noise and the trial draws are the session's own."""
        self.subject, self.session, self.sfreq = subject, int(session), float(sfreq)
        self.ch_names, self.positions = montage_positions()
        rng = keyed_rng(subject.seed, "eeg_layout")
        centers = self.positions[rng.integers(len(self.positions), size=subject.n_sources)]
        self.mixing = np.stack([scalp_patch(self.positions, c, 0.05) for c in centers], axis=1)
        self.mixing /= np.sqrt((self.mixing ** 2).sum(1, keepdims=True))  # unit gain at every channel
        self.alpha_pattern = scalp_patch(self.positions, self.positions[self.ch_names.index("Oz")], 0.06)
        self.errp_pattern = scalp_patch(self.positions, self.positions[self.ch_names.index("FCz")], 0.05)
        self.alpha_phase = keyed_rng(subject.seed, "alpha_phase", session).uniform(0, 2 * np.pi)
        self.source_noise = keyed_rng(subject.seed, "eeg_sources", session)
        self.sensor_noise = keyed_rng(subject.seed, "eeg_sensors", session)
        self.pink_state = np.zeros((subject.n_sources, 3))
        calibration = lfilter(PINK_B, PINK_A, keyed_rng(subject.seed, "pink_gain").standard_normal(1 << 16))
        self.pink_gain = 1.0 / np.sqrt(np.mean(calibration[4096:] ** 2))  # the 1/f sources at unit RMS
        self.sample = 0
        self.events = []  # (onset sample, ErrP evoked, latency shift s, gain) that still reach the future
        self.marked = 0

    @property
    def n_channels(self) -> int:
        return len(self.ch_names)

    @property
    def next_index(self) -> int:
        """The stream's sample index of the next sample read (as RecordingStream's; no joins here)."""
        return self.sample

    def mark(self, onset_sample: int, error: bool) -> None:
        s = self.subject
        rng = keyed_rng(s.seed, "errp", self.session, self.marked)
        self.marked += 1
        jitter, gain = rng.normal(0, s.jitter_ms * 1e-3), np.exp(rng.normal(0, s.amplitude_sd))
        evokes = bool(error) and rng.random() < s.evoked_fraction
        self.events.append((int(onset_sample), evokes, s.latency_ms * 1e-3 + jitter, gain))

    def read(self, n: int) -> np.ndarray:
        """The next n samples, (n_channels, n), volts."""
        s = self.subject
        # drawn time-major, so that the stream does not depend on how it is cut into chunks
        white = self.source_noise.standard_normal((n, s.n_sources)).T
        pink, self.pink_state = lfilter(PINK_B, PINK_A, white, axis=1, zi=self.pink_state)
        t = (self.sample + np.arange(n)) / self.sfreq
        alpha = np.sin(2 * np.pi * 10.0 * t + self.alpha_phase) * (1 + 0.5 * np.sin(2 * np.pi * 0.1 * t))
        uv = (s.background_uv * self.pink_gain * (self.mixing @ pink)
              + s.alpha_uv * np.outer(self.alpha_pattern, alpha)
              + s.sensor_uv * self.sensor_noise.standard_normal((n, self.n_channels)).T)
        uv += np.outer(self.errp_pattern, self._evoked(self.sample, n))
        self.sample += n
        return uv * 1e-6

    def _evoked(self, start: int, n: int) -> np.ndarray:
        out = np.zeros(n)
        span = int(self.sfreq)  # every response is over within a second
        for onset, evoked, shift, gain in self.events:
            if onset + span <= start or onset >= start + n:
                continue
            t = (start + np.arange(n) - onset) / self.sfreq - shift
            out += np.where(t > -0.2, errp_waveform(t, evoked, gain * self.subject.errp_uv), 0.0)
        self.events = [e for e in self.events if e[0] + span > start + n]
        return out
