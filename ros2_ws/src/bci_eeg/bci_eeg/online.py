"""Online ErrP decoding of a chunked stream (core: no rclpy).

The stream is band-passed chunk by chunk with the offline filter (StreamFilter) into a
ring buffer; a query's epoch is decoded as soon as the buffer holds its last sample, with
preprocessing.epoch_from_window, i.e. exactly what the offline calibration computed.
Samples that are missing (a gap), NaN, or inside the filter's settling time after either
are marked invalid, and an epoch that touches one is rejected. A flat or saturated channel
(an electrode off) is interpolated from its neighbours with MNE's spherical splines, up to
interpolate_bads of the model's channels, as in the calibration (preprocessing.BadChannels);
an epoch with more is rejected.
"""
from dataclasses import dataclass

import numpy as np

from .decoder import ErrPDecoder
from .electrodes import INTERPOLATE_BADS
from .preprocessing import SETTLE_S, BadChannels, StreamFilter, epoch_from_window


@dataclass(frozen=True)
class Decoded:
    query_id: int
    p_error: float
    interpolated: tuple = ()  # the flat or saturated channels interpolated in its epoch


@dataclass(frozen=True)
class Rejected:
    counter: str        # the rejection counter to raise
    why: str
    query_id: int = -1  # the query whose epoch it was, when it was one
    channels: tuple = ()  # the flat or saturated channels that refused it


class OnlineDecoder:
    def __init__(self, decoder: ErrPDecoder, buffer_s: float = 10.0, interpolate_bads: float = INTERPOLATE_BADS):
        self.decoder = decoder
        self.sfreq = decoder.sfreq
        self.n_channels = len(decoder.ch_names)
        self.size = int(buffer_s * self.sfreq)
        self.data = np.zeros((self.n_channels, self.size), np.float32)
        self.valid = np.zeros(self.size, bool)
        self.filter = StreamFilter(self.sfreq, self.n_channels, decoder.pre)
        self.next_sample = None      # index of the sample the stream should send next
        self.untrusted_until = 0     # samples before this index are invalid (filter settling)
        self.pending = {}            # query id -> onset sample
        self.bad = BadChannels(decoder.ch_names, decoder.ch_pos, interpolate_bads)
        self.before = decoder.pre.samples_before(self.sfreq)
        self.after = decoder.pre.samples_after(self.sfreq)
        # the model's first call picks torch's kernels and allocates (xDAWN: imports pyriemann), over
        # 100 ms on a slow CPU: paid here, at start, not by the first query's feedback
        noise = np.random.default_rng(0).normal(0.0, 1e-5, (1, self.n_channels, decoder.pre.n_times(self.sfreq)))
        decoder.p_error(noise.astype(np.float32))

    @property
    def settled(self) -> bool:
        """The buffer ends in trusted samples for a whole baseline: an epoch with its onset now
        could be decoded (False before the first chunk, and for SETTLE_S after a gap or NaN)."""
        return self.next_sample is not None and self.next_sample - self.before >= self.untrusted_until

    def on_chunk(self, first_sample: int, data: np.ndarray) -> list:
        """Take one chunk (channels x samples, volts) -> Rejected and Decoded results."""
        out = []
        if data.ndim != 2 or data.shape[0] != self.n_channels or data.shape[1] == 0:
            return [Rejected("bad_chunk", f"chunk of shape {data.shape}, need {self.n_channels} x n")]
        if self.next_sample is not None and first_sample < self.next_sample:
            return [Rejected("reordered", f"chunk starts at sample {first_sample}, {self.next_sample} expected: "
                                          "old or repeated, dropped")]
        if self.next_sample is not None and first_sample > self.next_sample:
            out.append(Rejected("gap", f"samples {self.next_sample}..{first_sample - 1} never arrived"))
            self._store(self.next_sample, np.zeros((self.n_channels, first_sample - self.next_sample)), False)
            self._restart_filter(first_sample)
        if self.next_sample is None:
            self.untrusted_until = first_sample + int(SETTLE_S * self.sfreq)
        finite = np.isfinite(data)
        if not finite.all():
            out.append(Rejected("bad_chunk", f"NaN or infinity in samples {first_sample}..{first_sample + data.shape[1] - 1}"))
            data = np.where(finite, data, 0.0)
            self._restart_filter(first_sample + data.shape[1])
            self._store(first_sample, data, False)
        else:
            self._store(first_sample, self.filter(data), True)
        self.next_sample = first_sample + data.shape[1]
        return out + self.decode_ready()

    def _restart_filter(self, from_sample: int) -> None:
        self.filter = StreamFilter(self.sfreq, self.n_channels, self.decoder.pre)
        self.untrusted_until = max(self.untrusted_until, from_sample + int(SETTLE_S * self.sfreq))

    def _store(self, first_sample: int, data: np.ndarray, valid: bool) -> None:
        idx = (first_sample + np.arange(data.shape[1])) % self.size
        self.data[:, idx] = data
        self.valid[idx] = valid & (first_sample + np.arange(data.shape[1]) >= self.untrusted_until)

    def on_query(self, query_id: int, onset_sample: int) -> list:
        self.pending[query_id] = onset_sample
        return self.decode_ready()

    def decode_ready(self) -> list:
        out = []
        if self.next_sample is None:
            return out
        for query_id, onset in sorted(self.pending.items()):
            if onset + self.after >= self.next_sample:
                continue  # its last sample has not arrived yet
            del self.pending[query_id]
            out.append(self._decode(query_id, onset))
        return out

    def _decode(self, query_id: int, onset: int):
        start, stop = onset - self.before, onset + self.after + 1
        if start < self.next_sample - self.size or start < 0:
            return Rejected("missed_epoch", f"query {query_id}: its epoch is older than the buffer", query_id)
        idx = np.arange(start, stop) % self.size
        if not self.valid[idx].all():
            return Rejected("rejected_epoch", f"query {query_id}: the epoch spans missing, NaN or unsettled "
                                              "samples", query_id)
        window = self.data[:, idx]
        bad = self.bad.find(window)
        why = self.bad.too_many(bad)
        if why:
            return Rejected("rejected_epoch", f"query {query_id}: flat or saturated channels {list(bad[:8])} ({why})",
                            query_id, bad)
        epoch = epoch_from_window(self.bad.repair(window, bad) if bad else window, self.sfreq, self.decoder.pre)
        return Decoded(query_id, float(self.decoder.p_error(epoch[None])[0]), bad)


class SimulatedEegJudge:
    """The whole EEG path in one process, for sweeps: a simulated subject watches each queried
    action (one every period_s of stream time), its EEG goes through OnlineDecoder exactly as
    in eeg_decoder, and the decoded label answers the query. Same judge() as NoisyOracle."""

    def __init__(self, good_actions: np.ndarray, subject, decoder: ErrPDecoder, period_s: float = 2.0,
                 chunk: int = 256, session: int = 1000):
        from .oracle import Judgement
        from .simulated_eeg import SimulatedAmplifier
        self.Judgement = Judgement
        self.good = np.asarray(good_actions, bool)
        self.amp = SimulatedAmplifier(subject, session, decoder.sfreq)  # not a calibration session
        self.picks = decoder.stream_picks(self.amp.ch_names, self.amp.sfreq)
        self.online = OnlineDecoder(decoder)
        self.period, self.chunk = int(period_s * decoder.sfreq), chunk
        self.next_onset = int(2 * SETTLE_S * decoder.sfreq)  # the first action after the filter settled
        self.sent = 0

    def judge(self, query_id: int, state_id: int, action: int):
        truth = int(self.good[state_id, action])
        onset, self.next_onset = self.next_onset, self.next_onset + self.period
        self.amp.mark(onset, not truth)
        results = self.online.on_query(query_id, onset)
        while not any(r.query_id == query_id for r in results):
            results += self.online.on_chunk(self.sent, self.amp.read(self.chunk)[self.picks])
            self.sent += self.chunk
        result = next(r for r in results if r.query_id == query_id)
        if not isinstance(result, Decoded):
            raise RuntimeError(f"query {query_id}: {result.why}")
        label = int(result.p_error < 0.5)
        return self.Judgement(label, 1.0 - result.p_error, truth)
