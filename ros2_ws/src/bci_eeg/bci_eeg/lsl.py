"""A live amplifier over Lab Streaming Layer (core: no rclpy).

Lab amplifiers stream through LSL (their vendors' apps or the LabRecorder suite). An LSL
stream carries its channels as XDF metadata in its description (`channels/channel` with
`label`, `unit` and `type`), samples as rows, and a timestamp per sample on the LSL clock.
`LslAmplifier` turns that into what the rest of bci_eeg reads: EEG channels by name, in
volts, as (first_sample, channels x samples) blocks whose sample index is continuous where
the stream is and jumps where samples never came (the online decoder counts such a gap).
"""
from dataclasses import dataclass

import numpy as np
import pylsl
from pylsl.util import TimeoutError as LslTimeout

from .sample_clock import SampleCounter

TIMEOUT_S = 10.0  # how long to wait for a stream to be found, and then to answer
UNITS_TO_VOLTS = {"v": 1.0, "volt": 1.0, "volts": 1.0, "mv": 1e-3, "millivolt": 1e-3, "millivolts": 1e-3,
                  "uv": 1e-6, "µv": 1e-6, "μv": 1e-6, "microvolt": 1e-6, "microvolts": 1e-6,
                  "nv": 1e-9, "nanovolt": 1e-9, "nanovolts": 1e-9}


class LslStreamError(ValueError):
    """A stream that cannot feed the decoder; the message names the stream and the problem."""


@dataclass(frozen=True)
class ChannelLayout:
    names: list            # the EEG channels, in stream order
    rows: np.ndarray       # their columns in the stream's samples
    to_volts: np.ndarray   # per channel: stream unit -> volts


def _channels(info: pylsl.StreamInfo) -> list:
    """(label, type, unit) of every channel the stream's description lists."""
    out, channel = [], info.desc().child("channels").child("channel")
    while not channel.empty():
        out.append(tuple(channel.child_value(key).strip() for key in ("label", "type", "unit")))
        channel = channel.next_sibling("channel")
    return out


def channel_layout(info: pylsl.StreamInfo, unit: str = "") -> ChannelLayout:
    """The EEG channels of a live stream, by its metadata (see layout_of)."""
    return layout_of(info.name(), info.channel_count(), _channels(info), unit)


def layout_of(name: str, channel_count: int, channels: list, unit: str = "") -> ChannelLayout:
    """The EEG channels of stream `name`, from the (label, type, unit) its description gives
    each channel. Where channels carry types, those not of type EEG (triggers, EOG,
    accelerometers) are left out; `unit` overrides the metadata's."""
    if len(channels) != channel_count or not all(label for label, _, _ in channels):
        raise LslStreamError(f"LSL stream {name!r} names {sum(bool(c[0]) for c in channels)} of its "
                             f"{channel_count} channels: the decoder needs every channel's label in the "
                             "stream's desc/channels/channel/label (XDF metadata)")
    typed = any(kind for _, kind, _ in channels)
    rows = [i for i, (_, kind, _) in enumerate(channels) if not typed or kind.upper() == "EEG"]
    if not rows:
        raise LslStreamError(f"LSL stream {name!r}: no channel of type EEG among {sorted({c[1] for c in channels})}")
    names = [channels[i][0] for i in rows]
    if len(set(names)) != len(names):
        raise LslStreamError(f"LSL stream {name!r}: channel labels repeat: {sorted({n for n in names if names.count(n) > 1})}")
    scale = []
    for i in rows:
        label, _, own = channels[i]
        given = unit or own
        if not given:
            raise LslStreamError(f"LSL stream {name!r}, channel {label}: no unit in the metadata; give the unit "
                                 "(--eeg-unit microvolts)")
        if given.lower() not in UNITS_TO_VOLTS:
            raise LslStreamError(f"LSL stream {name!r}, channel {label}: unit {given!r} is not a voltage "
                                 f"({', '.join(sorted(UNITS_TO_VOLTS))}); give the unit (--eeg-unit)")
        scale.append(UNITS_TO_VOLTS[given.lower()])
    return ChannelLayout(names, np.asarray(rows), np.asarray(scale))


def stream_info(name: str, ch_names, sfreq: float, unit: str = "microvolts", source_id: str = "") -> pylsl.StreamInfo:
    """An EEG outlet's description with the XDF channel metadata that channel_layout reads."""
    info = pylsl.StreamInfo(name, "EEG", len(ch_names), sfreq, pylsl.cf_float32, source_id or name)
    channels = info.desc().append_child("channels")
    for label in ch_names:
        channel = channels.append_child("channel")
        channel.append_child_value("label", label)
        channel.append_child_value("unit", unit)
        channel.append_child_value("type", "EEG")
    return info


class MarkerOutlet:
    """The actions shown to the subject as an LSL marker stream, so that LabRecorder stores them
    in the same XDF file as the amplifier: "correct"/"error" by the ground truth, then the
    query's id, state and action, stamped with the on-screen onset on the LSL clock."""

    def __init__(self, name: str):
        self.outlet = pylsl.StreamOutlet(pylsl.StreamInfo(name, "Markers", 1, pylsl.IRREGULAR_RATE,
                                                          pylsl.cf_string, name))

    def push(self, good: bool, query_id: int, state_id: int, action: int, lsl_time: float) -> None:
        text = f"{'correct' if good else 'error'} query={query_id} state={state_id} action={action}"
        self.outlet.push_sample([text], lsl_time)


def resolve(name: str = "", stream_type: str = "EEG", timeout_s: float = TIMEOUT_S) -> pylsl.StreamInfo:
    """The stream called `name` (or, without one, the first of type `stream_type`) on the network."""
    prop, value = ("name", name) if name else ("type", stream_type)
    found = pylsl.resolve_byprop(prop, value, minimum=1, timeout=timeout_s)
    if not found:
        seen = [f"{s.name()} ({s.type()})" for s in pylsl.resolve_streams(wait_time=1.0)]
        raise LslStreamError(f"no LSL stream with {prop} {value!r} within {timeout_s:g} s; streams seen: "
                             f"{', '.join(seen) or 'none'}")
    return found[0]


def connect(name: str = "", stream_type: str = "EEG", timeout_s: float = TIMEOUT_S, unit: str = "") -> "LslAmplifier":
    """Resolve the amplifier's stream (see resolve) and open it."""
    return LslAmplifier(resolve(name, stream_type, timeout_s), timeout_s, unit)


class LslAmplifier:
    """An LSL EEG stream, read without blocking: pull() -> [(first_sample, volts, lsl_time)]."""

    def __init__(self, found: pylsl.StreamInfo, timeout_s: float = TIMEOUT_S, unit: str = ""):
        if found.nominal_srate() <= 0:
            raise LslStreamError(f"LSL stream {found.name()!r} has no nominal sampling rate (an irregular "
                                 "stream, a marker stream?): EEG epochs need a fixed rate")
        if found.channel_format() == pylsl.cf_string:
            raise LslStreamError(f"LSL stream {found.name()!r} carries strings, not samples")
        # clocksync: timestamps on this machine's LSL clock even if the amplifier's computer is another
        self.inlet = pylsl.StreamInlet(found, max_buflen=30, processing_flags=pylsl.proc_clocksync |
                                       pylsl.proc_monotonize)
        try:
            info = self.inlet.info(timeout=timeout_s)  # the full description, which resolving does not carry
            self.name, self.sfreq = info.name(), float(info.nominal_srate())
            self.layout = channel_layout(info, unit)
            self.ch_names = list(self.layout.names)
            self.inlet.open_stream(timeout=timeout_s)
        except LslTimeout:
            raise LslStreamError(f"LSL stream {found.name()!r} was found but did not answer within {timeout_s:g} s "
                                 "(its outlet went away after it was resolved?)") from None
        self.counter = SampleCounter(self.sfreq)
        self.last_arrival = pylsl.local_clock()

    @staticmethod
    def clock() -> float:
        """Now on the LSL clock, which pull()'s times are on."""
        return pylsl.local_clock()

    def silence_s(self) -> float:
        """Seconds since samples last arrived (since the stream opened, before any)."""
        return pylsl.local_clock() - self.last_arrival

    def pull(self, max_samples: int = 4096) -> list:
        data, stamps = self.inlet.pull_chunk(timeout=0.0, max_samples=max_samples, as_numpy=True)
        if len(stamps) == 0:
            return []
        self.last_arrival = pylsl.local_clock()
        volts = (np.asarray(data, np.float64)[:, self.layout.rows] * self.layout.to_volts).T
        return [(first, volts[:, a:b], float(stamps[a])) for a, b, first in self.counter.place(np.asarray(stamps))]
