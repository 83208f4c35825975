"""ErrP preprocessing, one definition for the offline and the online path (core: no rclpy).

Paper: band-pass 1-30 Hz, baseline -0.2..0 s, epochs 0..0.8 s after the action onset.
The band-pass is a causal (forward) Butterworth IIR, so that a decoder filtering the live
stream chunk by chunk computes exactly what `Raw.filter` computes over a recording; the
epoch keeps the baseline interval for the correction, then only 0..0.8 s, taken at 128 Hz
(the rate EEGNet expects; alias-free after the 30 Hz low-pass). At a multiple of 128 Hz
(BioSemi's 2048) that is every k-th sample, as `decim` would; at other rates (1000, 500,
250 Hz amplifiers) each 128 Hz sample is interpolated linearly between the two around it,
which after the low-pass is within a few percent of the signal and, above all, the same
offline and online (a resampling filter over the whole recording could not be).

Each epoch's window of filtered samples then goes through the same steps offline and
online: flat or saturated channels (an electrode off) are interpolated from the others
(BadChannels), the reference is applied, the baseline subtracted, the 128 Hz samples taken.

Offline: Raw -> filter_raw -> epochs_from_raw (mne.Epochs) -> epochs_to_arrays -> arrays.
Online:  StreamFilter over the chunks -> the window of one onset -> epoch_from_window.
"""
from dataclasses import asdict, dataclass

import mne
import numpy as np
from scipy.signal import sosfilt

from .electrodes import FLAT_V, INTERPOLATE_BADS, SATURATED_V
from .events import EVENT_ID

SETTLE_S = 1.0  # the band-pass's settling time: samples this soon after a start, gap or NaN are not trusted
REFERENCES = ("none", "average")


@dataclass(frozen=True)
class Preprocessing:
    l_freq: float = 1.0
    h_freq: float = 30.0
    order: int = 4
    baseline_s: float = 0.2        # baseline interval -0.2..0 s
    epoch_s: float = 0.8           # epoch 0..0.8 s
    target_sfreq: float = 128.0
    reference: str = "none"        # "average": re-referenced to the mean of the channels (as a reference-free
                                   # BioSemi recording usually is); "none": as recorded (the paper)

    def __post_init__(self):
        if self.reference not in REFERENCES:
            raise ValueError(f"reference {self.reference!r}: one of {', '.join(REFERENCES)}")

    def iir_params(self) -> dict:
        return {"order": self.order, "ftype": "butter", "output": "sos"}

    def sample_positions(self, sfreq: float) -> np.ndarray:
        """Where the epoch's samples at target_sfreq fall, in samples of the stream after the onset."""
        if sfreq < self.target_sfreq:
            raise ValueError(f"sampling rate {sfreq:g} Hz: the decoder needs {self.target_sfreq:g} Hz or more")
        step = sfreq / self.target_sfreq
        if abs(step - round(step)) < 1e-9:  # a multiple: exact sample indices, no interpolation
            step = round(step)
        return np.arange(self.n_times(sfreq)) * step

    def n_times(self, sfreq: float) -> int:
        """Samples per epoch at target_sfreq."""
        return int(np.floor(self.epoch_s * self.target_sfreq + 1e-9)) + 1

    def samples_before(self, sfreq: float) -> int:
        return int(round(self.baseline_s * sfreq))

    def samples_after(self, sfreq: float) -> int:
        return int(round(self.epoch_s * sfreq))

    def to_dict(self) -> dict:
        return asdict(self)


def design_sos(sfreq: float, pre: Preprocessing) -> np.ndarray:
    """The band-pass in second-order sections, designed by MNE exactly as Raw.filter designs it."""
    return mne.filter.create_filter(None, sfreq, pre.l_freq, pre.h_freq, method="iir",
                                    iir_params=pre.iir_params(), phase="forward", verbose=False)["sos"]


def filter_raw(raw: mne.io.BaseRaw, pre: Preprocessing) -> mne.io.BaseRaw:
    """The band-pass; the reference comes epoch by epoch (epoch_from_window), after a bad channel's
    interpolation: both are linear, so over a clean recording it equals MNE's set_eeg_reference."""
    return raw.copy().load_data().filter(pre.l_freq, pre.h_freq, picks="eeg", method="iir",
                                         iir_params=pre.iir_params(), phase="forward", verbose=False)


def epochs_from_raw(raw_filtered: mne.io.BaseRaw, pre: Preprocessing) -> mne.Epochs:
    """Epochs -0.2..0.8 s around every annotated action onset, EEG only: the windows that
    epochs_to_arrays turns into the decoder's epochs as epoch_from_window does online."""
    events, _ = mne.events_from_annotations(raw_filtered, event_id=EVENT_ID, verbose=False)
    if not len(events):
        raise ValueError(f"no action onsets annotated as {sorted(EVENT_ID)}")
    sfreq = raw_filtered.info["sfreq"]
    return mne.Epochs(raw_filtered, events, event_id={k: v for k, v in EVENT_ID.items() if v in events[:, 2]},
                      tmin=-pre.samples_before(sfreq) / sfreq, tmax=pre.samples_after(sfreq) / sfreq,
                      baseline=None, picks="eeg", preload=True, reject_by_annotation=False, verbose=False)


def epochs_to_arrays(epochs: mne.Epochs, pre: Preprocessing, bad: "BadChannels | None" = None) -> tuple:
    """(X: (n, channels, times) volts at the target rate from 0 s on, y: 1 = error), each epoch as
    epoch_from_window makes it online; with `bad`, its flat or saturated channels interpolated,
    and an epoch with too many of them left out (counted in bad.refused), as online."""
    sfreq = epochs.info["sfreq"]
    X, keep = [], []
    for window in epochs.get_data(copy=False):
        channels = bad.find(window) if bad is not None else ()
        if bad is not None and bad.too_many(channels):
            bad.refused += 1
            keep.append(False)
            continue
        X.append(epoch_from_window(bad.repair(window, channels) if channels else window, sfreq, pre))
        keep.append(True)
    y = (epochs.events[:, 2] == EVENT_ID["error"]).astype(np.int64)[np.array(keep, bool)]
    return np.stack(X) if X else np.zeros((0, len(epochs.ch_names), pre.n_times(sfreq)), np.float32), y


def at_target_rate(data: np.ndarray, onset: int, positions: np.ndarray) -> np.ndarray:
    """data[..., onset + positions], linearly interpolated where a position falls between samples."""
    at = onset + positions
    first = np.floor(at).astype(int)
    frac = at - first
    second = np.minimum(first + 1, data.shape[-1] - 1)
    return data[..., first] * (1.0 - frac) + data[..., second] * frac


def epoch_from_window(window: np.ndarray, sfreq: float, pre: Preprocessing) -> np.ndarray:
    """One epoch from filtered samples onset-0.2 s .. onset+0.8 s (channels x samples), as
    epochs_from_raw + epochs_to_arrays would give it."""
    before, after = pre.samples_before(sfreq), pre.samples_after(sfreq)
    if window.shape[-1] != before + after + 1:
        raise ValueError(f"window of {window.shape[-1]} samples, need {before + after + 1}")
    if pre.reference == "average":
        window = window - window.mean(axis=0, keepdims=True)
    baseline = window[:, :before + 1].mean(axis=1, keepdims=True)
    return (at_target_rate(window, before, pre.sample_positions(sfreq)) - baseline).astype(np.float32)


class BadChannels:
    """Flat or saturated channels in an epoch's window (an electrode off), replaced by MNE's
    spherical-spline interpolation from the others, up to max_fraction of the channels and only
    where the channels have positions; the same for the calibration's epochs and the online ones."""

    def __init__(self, ch_names, positions, max_fraction: float = INTERPOLATE_BADS, marked=()):
        if not 0.0 <= max_fraction <= 1.0:
            raise ValueError(f"interpolate_bads {max_fraction:g}: a fraction of the channels, in [0, 1]")
        self.ch_names, self.positions, self.marked = list(ch_names), positions, set(marked)
        self.most = int(max_fraction * len(self.ch_names)) if positions is not None else 0
        self.matrices = {}   # the bad channels -> their interpolation_matrix, made the first time
        self.interpolated, self.refused = {}, 0  # epochs with each set of channels interpolated; epochs refused

    def find(self, window: np.ndarray) -> tuple:
        """The names of the window's (channels x samples) flat or saturated channels, and of those
        marked bad (a recording's info["bads"]), in channel order."""
        spread = window.max(1) - window.min(1)
        bad = (spread < FLAT_V) | (np.abs(window) > SATURATED_V).any(1)
        return tuple(name for name, b in zip(self.ch_names, bad) if b or name in self.marked)

    def too_many(self, bad: tuple) -> str:
        """Why these cannot be interpolated ("" when they can)."""
        if len(bad) <= self.most:
            return ""
        if self.positions is None:
            return "the model has no channel positions to interpolate them from"
        return f"{len(bad)} of {len(self.ch_names)}; interpolate_bads lets it interpolate {self.most}"

    def repair(self, window: np.ndarray, bad: tuple) -> np.ndarray:
        if bad not in self.matrices:
            self.matrices[bad] = interpolation_matrix(self.ch_names, self.positions, bad)
        self.interpolated[bad] = self.interpolated.get(bad, 0) + 1
        return (self.matrices[bad] @ window).astype(window.dtype)


def channel_positions(info: mne.Info):
    """The channels' positions, (n, 3) in m in the head frame, from the montage; None unless every
    channel has one (a recording without a montage, or with channels it does not place)."""
    pos = np.array([ch["loc"][:3] for ch in info["chs"]])
    return pos if np.isfinite(pos).all() and (np.abs(pos).sum(1) > 0).all() else None


def interpolation_matrix(ch_names, positions: np.ndarray, bads) -> np.ndarray:
    """(n, n): channels -> the same channels with the bad ones replaced by MNE's spherical-spline
    interpolation from the rest. Raw.interpolate_bads is linear in the data, so applying it to
    the identity gives its matrix once for every epoch with these bads."""
    info = mne.create_info(list(ch_names), 1.0, "eeg")
    info.set_montage(mne.channels.make_dig_montage(dict(zip(ch_names, positions)), coord_frame="head"))
    identity = mne.io.RawArray(np.eye(len(ch_names)), info, verbose=False)
    identity.info["bads"] = list(bads)
    return identity.interpolate_bads(reset_bads=True, verbose=False).get_data()


class StreamFilter:
    """The band-pass applied chunk by chunk; its state carries over, so the output equals
    filtering the whole stream at once."""

    def __init__(self, sfreq: float, n_channels: int, pre: Preprocessing):
        self.sos = design_sos(sfreq, pre)
        self.state = np.zeros((self.sos.shape[0], n_channels, 2))

    def __call__(self, chunk: np.ndarray) -> np.ndarray:
        out, self.state = sosfilt(self.sos, chunk, axis=-1, zi=self.state)
        return out
