"""The Lab Streaming Layer inlet (bci_eeg.lsl) against real LSL outlets on this machine."""
import pathlib
import subprocess
import sys
import time
import uuid

import mne

import numpy as np
import pylsl
import pytest
from bci_eeg.lsl import LslAmplifier, LslStreamError, channel_layout, connect, resolve, stream_info
from bci_eeg.recordings import simulate_session, write_bdf
from bci_eeg.sample_clock import GAP_TOLERANCE_S, SampleCounter
from bci_eeg.subjects import SUBJECTS


def described(channels, sfreq=256.0, name="test"):
    """A StreamInfo whose metadata lists (label, type, unit) per channel, as an amplifier's app writes it."""
    info = pylsl.StreamInfo(name, "EEG", len(channels), sfreq, pylsl.cf_float32, name)
    node = info.desc().append_child("channels")
    for label, kind, unit in channels:
        channel = node.append_child("channel")
        for key, value in (("label", label), ("type", kind), ("unit", unit)):
            if value:
                channel.append_child_value(key, value)
    return info


def test_channel_layout_keeps_the_eeg_channels_in_volts():
    layout = channel_layout(described([("Fz", "EEG", "microvolts"), ("TRIG", "TRIGGER", ""),
                                       ("Cz", "EEG", "mV"), ("Pz", "EEG", "V")]))
    assert layout.names == ["Fz", "Cz", "Pz"] and layout.rows.tolist() == [0, 2, 3]
    np.testing.assert_allclose(layout.to_volts, [1e-6, 1e-3, 1.0])
    untyped = channel_layout(described([("Fz", "", ""), ("Cz", "", "")]), unit="uV")
    assert untyped.names == ["Fz", "Cz"] and untyped.to_volts.tolist() == [1e-6, 1e-6]


@pytest.mark.parametrize("channels, unit, why", [
    ([("Fz", "EEG", "uV"), ("", "EEG", "uV")], "", "names 1 of its 2 channels"),
    ([("Fz", "EEG", "uV"), ("Fz", "EEG", "uV")], "", "labels repeat: ['Fz']"),
    ([("Fz", "EEG", "")], "", "no unit in the metadata"),
    ([("Fz", "EEG", "counts")], "", "unit 'counts' is not a voltage"),
    ([("Fz", "EEG", "uV")], "furlongs", "unit 'furlongs' is not a voltage"),
    ([("X", "ACC", "g")], "", "no channel of type EEG"),
])
def test_channel_layout_refuses_what_the_decoder_cannot_use(channels, unit, why):
    with pytest.raises(LslStreamError, match="'test'") as err:
        channel_layout(described(channels), unit)
    assert why in str(err.value)


def test_a_stream_that_is_not_there_is_named_with_those_that_are():
    with pytest.raises(LslStreamError, match="no LSL stream with name 'nobody-.*' within 0.5 s"):
        connect(f"nobody-{uuid.uuid4().hex[:8]}", timeout_s=0.5)


def test_a_stream_that_goes_away_between_resolving_and_opening_is_named():
    """An amplifier switched off while eeg_source starts: a clear refusal, not pylsl's bare time-out."""
    name = f"amp-{uuid.uuid4().hex[:8]}"
    outlet = pylsl.StreamOutlet(stream_info(name, ["Fz", "Cz"], 256.0))
    found = resolve(name, timeout_s=10.0)
    del outlet
    with pytest.raises(LslStreamError, match=f"LSL stream '{name}' was found but did not answer within 1 s"):
        LslAmplifier(found, timeout_s=1.0)


def test_live_samples_arrive_in_volts_with_their_sample_index_and_a_gap_shows():
    """Pushed with their own timestamps: 64 samples, 64 more right after, then 64 after half a
    second without any. The amplifier numbers them 0..127, then from 128 + 0.5 s worth on."""
    sfreq, name = 256.0, f"amp-{uuid.uuid4().hex[:8]}"
    outlet = pylsl.StreamOutlet(stream_info(name, ["Fz", "Cz", "Pz"], sfreq))
    amp = connect(name, timeout_s=10.0)
    assert amp.ch_names == ["Fz", "Cz", "Pz"] and amp.sfreq == sfreq
    rng = np.random.default_rng(0)
    data = rng.normal(0, 20, (192, 3)).astype(np.float32)  # microvolts
    t0 = pylsl.local_clock()
    stamps = t0 + np.concatenate([np.arange(128), 128 + 0.5 * sfreq + np.arange(64)]) / sfreq
    for block in range(3):
        rows = slice(64 * block, 64 * (block + 1))
        outlet.push_chunk(data[rows], stamps[rows].tolist())
        time.sleep(0.05)
    got, deadline = [], time.time() + 10
    while sum(b[1].shape[1] for b in got) < 192 and time.time() < deadline:
        got += amp.pull()
        time.sleep(0.02)
    firsts = [first for first, _, _ in got]
    volts = np.concatenate([v for _, v, _ in got], axis=1)
    np.testing.assert_allclose(volts, data.T * 1e-6, rtol=1e-6)
    ends = [first + v.shape[1] for first, v, _ in got]
    assert firsts[0] == 0 and all(f == e for f, e in zip(firsts[1:], ends[:-1]) if f < 128)
    assert [f for f in firsts if f >= 128][0] == 128 + int(0.5 * sfreq)  # the lost half second, in samples
    assert abs(got[0][2] - t0) < 1e-3  # LSL time of sample 0


def test_late_pushes_and_a_slow_amplifier_are_not_gaps_but_lost_samples_are():
    """Ten minutes of 32-sample chunks from an amplifier 100 ppm slow, stamped when pushed:
    1-20 ms after their last sample, one 200 ms late (and those due meanwhile pushed behind
    it), and one second lost at minute 5. Pulled four chunks at a time, the samples are
    numbered without a break but for that second, where about 2048 are skipped."""
    sfreq, chunk, real = 2048.0, 32, 2048.0 * (1 - 100e-6)
    taken = np.arange(2048 * 600) / real
    ends = taken[chunk - 1::chunk]
    pushed = np.maximum.accumulate(ends + np.random.default_rng(0).uniform(0.001, 0.02, len(ends)) +
                                   0.2 * (np.arange(len(ends)) == 1000))
    stamps = (pushed[:, None] - (chunk - 1 - np.arange(chunk)) / sfreq).ravel()
    kept = np.ones(len(stamps), bool)
    kept[2048 * 300:2048 * 301] = False
    counter, firsts = SampleCounter(sfreq), []
    block = 4 * chunk
    for a in range(0, len(stamps), block):
        part = stamps[a:a + block][kept[a:a + block]]
        firsts += [first + np.arange(b - s) for s, b, first in counter.place(part)] if len(part) else []
    steps = np.diff(np.concatenate(firsts))
    jumps = np.flatnonzero(steps != 1)
    assert jumps.tolist() == [2048 * 300 - 1]
    assert abs(steps[jumps[0]] - 1 - 2048) <= 0.02 * sfreq  # as long as the stamps say, within the pushes' jitter


def test_a_recording_streamed_as_an_amplifier_falls_silent_where_its_parts_join_and_where_it_loops(tmp_path):
    """scripts/lsl_stream.py on two 3-s sessions joined as MNE joins them, in a loop: the
    samples come as the file holds them, numbered on, but for half a second's worth skipped
    at the join and again where the loop starts over (a client sees a gap and restarts its filter)."""
    two = [simulate_session(SUBJECTS["S2"], k, duration_s=3) for k in (0, 1)]
    sfreq, join = two[0].info["sfreq"], two[0].n_times
    path = write_bdf(mne.concatenate_raws(two, verbose=False), tmp_path / "joined.bdf")
    signal = mne.io.read_raw_bdf(path, verbose="error").get_data(picks="eeg")
    n = signal.shape[1]
    name = f"file-{uuid.uuid4().hex[:8]}"
    script = pathlib.Path(__file__).resolve().parent.parent / "scripts" / "lsl_stream.py"
    proc = subprocess.Popen([sys.executable, str(script), str(path), "--name", name, "--loop"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        amp = connect(name, timeout_s=30.0)
        got, deadline = [], time.time() + 40
        while sum(v.shape[1] for _, v, _ in got) < n + 64 and time.time() < deadline:  # a whole loop
            got += amp.pull()
            time.sleep(0.02)
    finally:
        proc.terminate()
        out = proc.communicate(timeout=20)[0]
    assert "in 2 parts in a loop" in out, out
    volts = np.concatenate([v for _, v, _ in got], axis=1)
    k0 = int(np.abs(signal - volts[:, :1]).sum(axis=0).argmin())  # the file's sample the client got first
    file_sample = (k0 + np.arange(volts.shape[1])) % n
    np.testing.assert_allclose(volts, signal[:, file_sample], atol=1e-9)  # float32 microvolts: within a nanovolt
    index = np.concatenate([first + np.arange(v.shape[1]) for first, v, _ in got])
    steps = np.diff(index)
    jumps = np.flatnonzero(steps != 1)
    assert jumps.tolist() == np.flatnonzero(np.isin(file_sample[1:], [join, 0])).tolist()  # the join, the loop's start
    assert len(jumps) >= 2 and (np.abs(steps[jumps] - 1 - 2 * GAP_TOLERANCE_S * sfreq) <= 2).all()
