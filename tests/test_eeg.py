"""The EEG path's cores: simulated subject, preprocessing against MNE run directly, BDF
recordings, decoders (accuracy on held-out simulated epochs, save/load), online decoding."""
import argparse
import pathlib
import subprocess
import sys
from dataclasses import replace

import mne
import numpy as np
import pytest
import torch
from bci_eeg.decoder import (DecoderMismatch, ErrPDecoder, XdawnClassifier, better_classifier, calibrate,
                             epochs_from_recordings, scores)
from bci_eeg.eegnet import EEGNetConfig
from bci_eeg.events import EVENT_ID, parse_events
from bci_eeg.online import Decoded, OnlineDecoder, Rejected
from bci_eeg.preprocessing import (SETTLE_S, Preprocessing, StreamFilter, epoch_from_window, epochs_from_raw, epochs_to_arrays,
                                   filter_raw)
from bci_eeg.recordings import RecordingError, read_recording, recording_from_log, simulate_session, write_bdf
from bci_eeg.sample_clock import SampleClock
from bci_eeg.simulated_eeg import SFREQ, SimulatedAmplifier
from bci_eeg.subjects import SUBJECTS
from lab_files import bdf_with_triggers

ROOT = pathlib.Path(__file__).resolve().parent.parent

PRE = Preprocessing()


CLEAR = SUBJECTS["S1"].__class__("clear", seed=11, errp_uv=40.0)  # a subject whose ErrPs any decoder should find


@pytest.fixture(scope="module")
def sessions():
    """Eight one-minute calibration sessions of a subject with clear ErrPs."""
    return [simulate_session(CLEAR, s) for s in range(8)]


def test_simulated_amplifier_streams_volts_on_the_biosemi64_montage():
    amp = SimulatedAmplifier(SUBJECTS["S2"])
    assert amp.n_channels == 64 and amp.ch_names[:2] == ["Fp1", "AF7"] and "FCz" in amp.ch_names
    x = amp.read(int(SFREQ) * 4)
    assert x.shape == (64, 8192) and 5e-6 < x.std() < 50e-6  # tens of microvolts, in volts
    again = SimulatedAmplifier(SUBJECTS["S2"])
    assert np.array_equal(np.concatenate([again.read(32) for _ in range(256)], 1), x)  # chunking changes nothing


def test_errp_is_fronto_central_and_only_after_bad_actions():
    quiet = SUBJECTS["S1"].__class__("q", seed=1, errp_uv=10, background_uv=0, alpha_uv=0, sensor_uv=0,
                                     evoked_fraction=1, amplitude_sd=0, jitter_ms=0)
    amp = SimulatedAmplifier(quiet)
    amp.mark(2048, error=True)
    amp.mark(6144, error=False)
    x = amp.read(8192) * 1e6
    fcz, oz = amp.ch_names.index("FCz"), amp.ch_names.index("Oz")
    err, ok = x[:, 2048:3686], x[:, 6144:7782]
    assert abs(err[fcz]).max() > 9 and abs(err[fcz]).max() > 5 * abs(err[oz]).max()
    assert np.argmax(err[fcz]) / SFREQ == pytest.approx(0.35, abs=0.02)      # the positivity
    assert np.argmin(err[fcz, :int(0.3 * SFREQ)]) / SFREQ == pytest.approx(0.25, abs=0.02)  # the negativity
    assert abs(ok[fcz]).max() < 0.4 * abs(err[fcz]).max()


def test_offline_and_online_preprocessing_equal_mne_run_directly(sessions):
    raw = sessions[0]
    # MNE directly: IIR band-pass on the Raw, Epochs with baseline, then decimation to 128 Hz
    direct = raw.copy().filter(1.0, 30.0, method="iir", iir_params=dict(order=4, ftype="butter", output="sos"),
                               phase="forward", verbose=False)
    events, _ = mne.events_from_annotations(direct, event_id={"correct": 1, "error": 2}, verbose=False)
    reference = mne.Epochs(direct, events, tmin=-0.2, tmax=0.8, baseline=(None, 0), preload=True,
                           verbose=False).get_data()[:, :, 410::16]
    X, y = epochs_to_arrays(epochs_from_raw(direct, PRE), PRE)
    assert X.shape == (len(events), 64, 103) and list(y) == list(events[:, 2] == 2)
    np.testing.assert_allclose(X, reference, rtol=1e-5, atol=1e-12)
    # online: the stream filtered chunk by chunk, each epoch cut from its window
    filt = StreamFilter(SFREQ, 64, PRE)
    data = raw.get_data()
    stream = np.concatenate([filt(data[:, i:i + 32]) for i in range(0, data.shape[1], 32)], axis=1)
    for k, onset in enumerate(events[:, 0]):
        online = epoch_from_window(stream[:, onset - 410:onset + 1639], SFREQ, PRE)
        np.testing.assert_allclose(online, reference[k], rtol=1e-4, atol=1e-10)


def test_bdf_round_trip_keeps_signal_and_annotations(tmp_path, sessions):
    raw = sessions[1]
    path = write_bdf(raw, tmp_path / "s.bdf")
    back = read_recording(path)
    assert back.ch_names == raw.ch_names and back.info["sfreq"] == SFREQ
    assert [a["description"] for a in back.annotations] == [a["description"] for a in raw.annotations]
    np.testing.assert_allclose([a["onset"] for a in back.annotations], [a["onset"] for a in raw.annotations], atol=1e-3)
    assert np.abs(back.get_data() - raw.get_data()).max() < 0.05e-6  # 24-bit resolution
    assert back.get_montage() is not None


def test_a_logged_session_becomes_a_recording_with_its_onsets():
    """Chunks as eeg/raw carries them (out of order, one missing) and four onsets: the samples
    land at their index, the missing ones are zeros, the onsets near the gap or the ends are left out."""
    sfreq, names = 256.0, ["Fz", "Cz"]
    signal = np.random.default_rng(0).normal(0, 10e-6, (2, 256 * 12))
    chunks = [(1000 + a, 50.0 + a / sfreq, signal[:, a:a + 128]) for a in range(0, signal.shape[1], 128)]
    missing = chunks.pop(15)   # samples 1920..2047 of the recording never arrived
    chunks = chunks[::-1]
    onsets = 50.0 + np.array([3.0, 7.5, 9.3, 11.5])  # fine, on the gap, fine, too near the end
    raw, left_out = recording_from_log(chunks, names, sfreq, onsets, [True, False, False, True])
    assert left_out == 2 and raw.n_times == 12 * 256 and raw.ch_names == names
    assert [a["description"] for a in raw.annotations] == ["error", "correct"]
    np.testing.assert_allclose([a["onset"] for a in raw.annotations], [3.0, 9.3], atol=0.5 / sfreq)
    data = raw.get_data()
    gap = slice(missing[0] - 1000, missing[0] - 1000 + 128)
    assert (data[:, gap] == 0).all()
    np.testing.assert_array_equal(np.delete(data, np.r_[gap], axis=1), np.delete(signal, np.r_[gap], axis=1))


def test_a_log_with_the_amplifier_off_for_hours_becomes_two_parts_not_hours_of_zeros(tmp_path):
    """Six seconds, three hours of nothing, six seconds: the Raw holds the twelve seconds that
    came, joined as MNE joins recordings (its filter restarts there), each onset on its own
    sample; one in the gap and one whose epoch runs into the join are left out; the BDF keeps it."""
    sfreq, names = 256.0, ["Fz", "Cz"]
    signal = np.random.default_rng(1).normal(0, 10e-6, (2, 256 * 12))
    skip = int(3 * 3600 * sfreq)
    chunks = [(a + (skip if a >= 6 * 256 else 0), 50.0 + (a + (skip if a >= 6 * 256 else 0)) / sfreq,
               signal[:, a:a + 128]) for a in range(0, signal.shape[1], 128)]
    onsets = 50.0 + np.array([2.5, 5.5, 3600.0, skip / sfreq + 9.0])  # fine, into the join, in the gap, fine
    raw, left_out = recording_from_log(chunks, names, sfreq, onsets, [True, False, True, False])
    assert left_out == 2 and raw.n_times == 12 * 256
    np.testing.assert_array_equal(raw.get_data(), signal)
    judged = [(round(a["onset"] * sfreq), a["description"]) for a in raw.annotations if a["description"] in EVENT_ID]
    assert judged == [(round(2.5 * sfreq), "error"), (round(9.0 * sfreq), "correct")]
    assert [(a["onset"], a["description"]) for a in raw.annotations if "boundary" in a["description"]] == \
        [(6.0, "BAD boundary"), (6.0, "EDGE boundary")]
    second = mne.io.RawArray(signal[:, 6 * 256:], raw.info, verbose=False)
    np.testing.assert_allclose(filter_raw(raw, PRE).get_data()[:, 6 * 256:], filter_raw(second, PRE).get_data())
    back = read_recording(write_bdf(raw, tmp_path / "s.bdf"))
    assert sorted(a["description"] for a in back.annotations) == sorted(raw.annotations.description)


@pytest.mark.parametrize("ppm", [100, -100])
def test_times_map_to_samples_by_the_chunks_stamps_so_an_amplifier_off_its_nominal_rate_does_not_drift(ppm):
    """An hour of 64-sample chunks from an amplifier 100 ppm fast (or slow), stamped when they
    were sampled: an onset maps to the sample taken then within 1.5 samples (0.7 ms) at the end
    of the hour, where counting from the first chunk at the nominal rate is off by 737 (0.36 s)."""
    nominal, real = 2048.0, 2048.0 * (1 + ppm * 1e-6)
    clock = SampleClock(nominal)
    firsts = np.arange(115_000) * 64  # just under an hour
    order = np.arange(len(firsts)).reshape(-1, 2)[:, ::-1].ravel()  # every other pair swapped on the way
    for i in order:
        clock.add(int(firsts[i]), 10.0 + firsts[i] / real)
    onsets = 10.0 + np.array([0.3, 1800.01, 3590.5])
    truth = (onsets - 10.0) * real
    assert np.abs([clock.sample_at(t) for t in onsets] - truth).max() <= 1.5
    assert round(abs(3600 * nominal - 3600 * real)) == 737
    assert abs(clock.sample_at(9.0) + 2048) <= 1.5  # before the first chunk: counted back from the first ones


def test_chunks_pushed_late_do_not_move_the_onsets():
    """Stamped when the driver pushed them (as LSL does unless the driver gives times): most
    chunks 0-20 ms after their last sample, every 50th 150-400 ms after, and those due meanwhile
    pushed at once behind it. Each onset still maps to its sample within 1.5; by the latest
    chunk's stamp alone (a window of 0 s) it lands up to 20 ms early."""
    sfreq, chunk = 2048.0, 32
    rng = np.random.default_rng(0)
    firsts = np.arange(0, 2048 * 120, chunk)
    due = (firsts + chunk - 1) / sfreq
    delay = rng.uniform(0.0, 0.02, len(firsts))
    delay[::50] = rng.uniform(0.15, 0.4, len(delay[::50]))
    pushed = np.maximum.accumulate(due + delay)
    onsets = np.sort(rng.uniform(1.0, 119.0, 200))

    def errors(clock):
        out, arrived = [], 0
        for t in onsets:  # each onset mapped when it happens, with the chunks pushed by then
            while arrived < len(firsts) and pushed[arrived] <= t:
                clock.add(int(firsts[arrived]), pushed[arrived] - (chunk - 1) / sfreq)
                arrived += 1
            out.append(clock.sample_at(t) - t * sfreq)
        return np.abs(out)
    assert errors(SampleClock(sfreq)).max() <= 1.5
    assert errors(SampleClock(sfreq, window_s=0.0)).max() > 0.015 * sfreq


def test_the_sample_clock_of_a_live_stream_keeps_only_recent_chunks():
    clock = SampleClock(100.0, window_s=5.0, keep_s=10.0)
    for second in range(60):
        clock.add(100 * second, float(second))
    assert len(clock.stamps) <= 21 and clock.stamps[-1] == 59.0
    assert clock.sample_at(59.5) == 5950


def test_a_recording_with_a_status_channel_is_read_as_its_eeg_channels(tmp_path, sessions):
    """A BioSemi file carries its trigger channel (Status, stim): training and replay see the EEG
    only, so the model's channel names are the rows it was trained on."""
    from bci_eeg.eeg_source_node import RecordingStream
    raw = sessions[0].copy()
    status = mne.create_info(["Status"], raw.info["sfreq"], ["stim"])
    raw.add_channels([mne.io.RawArray(np.zeros((1, raw.n_times)), status, verbose="error")], force_update_info=True)
    raw.save(tmp_path / "session_raw.fif", verbose="error")
    back = read_recording(tmp_path / "session_raw.fif")
    assert back.ch_names == sessions[0].ch_names and back.get_montage() is not None
    X, _, names, _ = epochs_from_recordings([back])
    assert X.shape[1] == len(names) == 64
    stream = RecordingStream(tmp_path / "session_raw.fif")  # what eeg_source replays
    assert stream.data.shape[0] == len(stream.ch_names) == 64
    status_first = raw.copy().reorder_channels(["Status", *sessions[0].ch_names])
    bdf = read_recording(write_bdf(status_first, tmp_path / "session.bdf"))  # each EEG row under its own name
    assert bdf.ch_names == sessions[0].ch_names
    np.testing.assert_allclose(bdf.get_data(picks=["Cz"]), sessions[0].get_data(picks=["Cz"]), atol=0.1e-6)


def test_recordings_and_models_that_do_not_fit_on_the_disk_leave_nothing_but_one_line(tmp_path, sessions):
    from small_disk import small_disk
    (tmp_path / "data").mkdir()
    for s in range(2):
        write_bdf(sessions[s], tmp_path / "data" / f"s{s}.bdf")
    with small_disk(tmp_path / "disk", 8 * 2 ** 20) as disk:
        disk.leave(16 * 1024)
        with pytest.raises(OSError, match=r"could not write .*s\.bdf: No space left on device"):
            write_bdf(sessions[0], disk.path / "s.bdf")
        with pytest.raises(OSError, match=r"could not write .*d\.pt"):
            calibrate(sessions[:2], kind="xdawn", folds=0).save(disk.path / "d.pt")
        p = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_eeg.py"), str(tmp_path / "data"),
                            "--classifier", "xdawn", "--folds", "0", "--out", str(disk.path / "m.pt")],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 1 and "could not write" in p.stderr and "no model written" in p.stderr, p.stderr
        assert "Traceback" not in p.stderr
        assert [f.name for f in disk.path.iterdir()] == ["filler"]


def test_a_model_file_that_cannot_be_written_is_refused_before_the_training(tmp_path, sessions):
    """Before, found only once the model was trained, cross-validation and all (minutes with EEGNet)."""
    from small_disk import small_disk
    write_bdf(sessions[0], tmp_path / "s0.bdf")
    train = [sys.executable, str(ROOT / "scripts" / "train_eeg.py"), str(tmp_path / "s0.bdf"), "--out"]
    with small_disk(tmp_path / "disk", read_only=True) as disk:
        p = subprocess.run([*train, str(disk.path / "m.pt")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and f"--out: cannot write {disk.path}" in p.stderr and not p.stdout, p.stderr
    p = subprocess.run([*train, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and f"a folder; give the model file's name ({tmp_path / 'model.pt'})" in p.stderr


def test_a_labs_own_event_codes_mark_the_onsets_in_biosemi_and_brainvision_files(tmp_path, sessions):
    """Recordings as a lab's acquisition writes them, without "correct" / "error" annotations: a
    BioSemi BDF with trigger values on Status (its system bits masked off), a BrainVision file
    with markers. Named with --event, they give the same onsets and epochs as the annotated
    session; a recording without the codes is refused naming the ones it has."""
    raw = sessions[0]
    bdf = bdf_with_triggers(raw, tmp_path / "P01.bdf", {"correct": 1, "error": 2})
    with pytest.raises(RecordingError, match=r"no action onsets annotated.*its trigger values: \[1, 2\]"):
        read_recording(bdf)
    back = read_recording(bdf, events=parse_events(["correct=1", "error=2"]))
    assert list(back.annotations.description) == list(raw.annotations.description)
    np.testing.assert_allclose(back.annotations.onset, raw.annotations.onset)
    X, y, _, _ = epochs_from_recordings([back])
    X_annotated, y_annotated, _, _ = epochs_from_recordings([raw])
    assert list(y) == list(y_annotated)
    np.testing.assert_allclose(X, X_annotated, atol=0.05e-6)  # BDF's 24-bit steps

    marked = raw.copy().set_annotations(mne.Annotations(raw.annotations.onset, 0.0, [
        "Stimulus/S  1" if d == "correct" else "Stimulus/S  2" for d in raw.annotations.description]))
    mne.export.export_raw(tmp_path / "P01.vhdr", marked, fmt="brainvision", verbose="error")
    vhdr = read_recording(tmp_path / "P01.vhdr", events=parse_events(["correct=Stimulus/S  1", "error=Stimulus/S  2"]))
    labelled = [(o, d) for o, d in zip(vhdr.annotations.onset, vhdr.annotations.description) if d in ("correct", "error")]
    assert [d for _, d in labelled] == list(raw.annotations.description) and vhdr.get_montage() is not None
    np.testing.assert_allclose([o for o, _ in labelled], raw.annotations.onset)

    with pytest.raises(RecordingError, match=r"none of the codes .*\(its trigger values: \[1, 2\]"):
        read_recording(bdf, events=parse_events(["correct=11", "error=12"]))
    for bad, why in ((["correct=1"], "need codes for both"), (["good=1", "error=2"], "give correct=CODE"),
                     (["correct=1", "error=1"], "both correct and error")):
        with pytest.raises(ValueError, match=why):
            parse_events(bad)

    def train(*args):
        return subprocess.run([sys.executable, str(ROOT / "scripts" / "train_eeg.py"), *map(str, args),
                               "--classifier", "xdawn", "--folds", "0", "--out", str(tmp_path / "P01.pt")],
                              capture_output=True, text=True, timeout=300)
    p = train(bdf, tmp_path / "P01.vhdr", "--event", "correct=1", "--event", "error=2", "--event", "correct=Stimulus/S  1",
              "--event", "error=Stimulus/S  2")
    assert p.returncode == 0, p.stderr
    assert ErrPDecoder.load(tmp_path / "P01.pt").metrics["epochs"] == 2 * len(raw.annotations)
    p = train(bdf, "--event", "correct=1")
    assert p.returncode == 2 and "need codes for both correct and error" in p.stderr
    for unused, why in ((["--epochs", "20"], "--epochs: not used with --classifier xdawn"),
                        (["--eeg-unit", "uV"], "--eeg-unit: not used: it names the unit of XDF streams")):
        p = train(bdf, *unused)  # an option that would change nothing is refused, not ignored
        assert p.returncode == 2 and why in p.stderr, p.stderr


def test_recordings_of_two_setups_are_refused_naming_the_files_and_how_they_differ(tmp_path):
    def recording(name, ch_names, sfreq):
        raw = mne.io.RawArray(np.zeros((len(ch_names), int(10 * sfreq))), mne.create_info(ch_names, sfreq, "eeg"),
                              verbose="error")
        raw.set_annotations(mne.Annotations([2.0, 4.0], 0.0, ["correct", "error"]))
        raw.save(tmp_path / name, verbose="error")
        return read_recording(tmp_path / name)
    first = recording("a_raw.fif", ["Fz", "Cz", "Pz"], 256.0)
    cases = {("b_raw.fif", ("Fz", "Cz", "Pz"), 512.0): "a_raw.fif has 3 channels at 256 Hz, b_raw.fif 3 at 512 Hz",
             ("c_raw.fif", ("Fz", "Cz", "Oz"), 256.0): "c_raw.fif has Oz, which a_raw.fif has not",
             ("d_raw.fif", ("Pz", "Cz", "Fz"), 256.0): "d_raw.fif has a_raw.fif's channels in another order"}
    for (name, ch_names, sfreq), why in cases.items():  # the third recording differs: found before any is epoched
        with pytest.raises(DecoderMismatch, match=f"^recordings differ in channels or sampling rate: {why};"):
            epochs_from_recordings([first, first, recording(name, list(ch_names), sfreq)])


def test_a_cap_other_than_biosemi64_gets_the_10_05_positions_that_interpolation_needs(tmp_path):
    """Channel names of a 10-20 cap that biosemi64 lacks (TP9, TP10), in capitals as some
    amplifiers write them: placed by MNE's 10-05 montage (colin27_1005), so a model keeps positions."""
    from bci_eeg.preprocessing import channel_positions
    names = ["FP1", "FZ", "CZ", "PZ", "TP9", "TP10"]
    raw = mne.io.RawArray(np.random.default_rng(0).normal(0, 1e-5, (6, 2560)), mne.create_info(names, 256.0, "eeg"),
                          verbose="error")
    raw.set_annotations(mne.Annotations([2.0, 4.0], 0.0, ["correct", "error"]))
    raw.save(tmp_path / "cap_raw.fif", verbose="error")
    back = read_recording(tmp_path / "cap_raw.fif")
    assert back.ch_names == names and channel_positions(back.info) is not None


def test_corrupt_recordings_are_refused_and_no_model_is_written(tmp_path, sessions):
    path = write_bdf(sessions[2], tmp_path / "s.bdf")
    data = path.read_bytes()
    (tmp_path / "cut.bdf").write_bytes(data[:len(data) // 3])
    with pytest.raises(RecordingError, match="cut.bdf"):
        read_recording(tmp_path / "cut.bdf")
    (tmp_path / "noise.bdf").write_bytes(b"not a bdf at all" * 100)
    with pytest.raises(RecordingError, match="cannot be read"):
        read_recording(tmp_path / "noise.bdf")
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_eeg.py"), str(tmp_path / "cut.bdf"),
                        "--out", str(tmp_path / "m.pt")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "cut.bdf" in p.stderr and not (tmp_path / "m.pt").exists()


def test_decoders_beat_chance_on_held_out_sessions(sessions):
    X, y, _, _ = epochs_from_recordings(sessions[:5])
    Xt, yt, _, _ = epochs_from_recordings(sessions[5:])
    xdawn = scores(yt, XdawnClassifier.fit(X, y).p_error(Xt))
    assert xdawn["balanced_accuracy"] > 0.65 and xdawn["roc_auc"] > 0.65  # chance: 0.5 (87 held-out epochs)
    # the xDAWN pipeline as arrays predicts what the sklearn pipeline predicts
    from bci_eeg.decoder import xdawn_baseline
    sk = xdawn_baseline().fit(X.astype(np.float64), y).predict_proba(Xt.astype(np.float64))[:, 1]
    np.testing.assert_allclose(XdawnClassifier.fit(X, y).p_error(Xt), sk, atol=1e-6)


def test_the_better_classifier_is_named_as_calibrate_takes_it_eegnet_on_a_tie():
    def cv(eegnet, xdawn):
        return {"eegnet": {"balanced_accuracy": eegnet}, "xdawn_ts_lr": {"balanced_accuracy": xdawn}}
    assert better_classifier(cv(0.6, 0.7)) == "xdawn" and better_classifier(cv(0.7, 0.6)) == "eegnet"
    assert better_classifier(cv(0.7, 0.7)) == "eegnet"


def test_eegnet_learns_an_errp_from_enough_epochs():
    X, y, _, _ = epochs_from_recordings([simulate_session(CLEAR, s) for s in range(10)])  # ~290 epochs
    from bci_eeg.eegnet import predict_error_probability, train_eegnet
    model = train_eegnet(X[:232], y[:232], EEGNetConfig(epochs=30, min_epochs=30, batch_size=16), seed=0)
    assert scores(y[232:], predict_error_probability(model, X[232:]))["balanced_accuracy"] > 0.6  # chance: 0.5


def test_a_decoder_trained_on_some_channels_takes_them_by_name_from_a_stream_with_more(sessions):
    central = ["FC1", "FCz", "FC2", "C1", "Cz", "C2", "CP1", "CPz", "CP2"]
    decoder = calibrate([raw.copy().pick(central) for raw in sessions[:2]], kind="xdawn", folds=0)
    assert decoder.ch_names == central
    X, _, _, _ = epochs_from_recordings([sessions[2].copy().pick(central)])
    stream = sessions[2].copy().pick(sessions[2].ch_names[::-1])  # every channel, in another order
    picks = decoder.stream_picks(stream.ch_names, SFREQ)
    assert [stream.ch_names[i] for i in picks] == central
    X_stream, _, _, _ = epochs_from_recordings([stream])
    np.testing.assert_allclose(decoder.p_error(X_stream[:, picks]), decoder.p_error(X))
    with pytest.raises(DecoderMismatch, match=r"missing: \['CPz'\]"):
        decoder.stream_picks([c for c in stream.ch_names if c != "CPz"], SFREQ)


def test_saved_decoder_loads_with_its_metadata_and_refuses_other_streams(tmp_path, sessions):
    decoder = calibrate(sessions[:2], kind="xdawn", folds=0)
    back = ErrPDecoder.load(decoder.save(tmp_path / "d.pt"))
    assert back.kind == "xdawn" and back.ch_names == decoder.ch_names and back.sfreq == SFREQ
    X, _, _, _ = epochs_from_recordings(sessions[2:3])
    np.testing.assert_allclose(back.p_error(X), decoder.p_error(X))
    with pytest.raises(DecoderMismatch, match="32 channels.*trained on 64"):
        back.stream_picks(decoder.ch_names[:32], SFREQ)
    with pytest.raises(DecoderMismatch, match="1000 Hz.*2048 Hz"):
        back.stream_picks(decoder.ch_names, 1000.0)
    with pytest.raises(DecoderMismatch, match=r"named twice: \['Cz'\]"):
        back.stream_picks([*decoder.ch_names, "Cz"], SFREQ)
    blob = torch.load(tmp_path / "d.pt", weights_only=True)
    del blob["state_dict"]["prototypes"]
    torch.save(blob, tmp_path / "cut.pt")
    with pytest.raises(ValueError, match=r"cut.pt: weights of another layout .*\['prototypes'\] missing"):
        ErrPDecoder.load(tmp_path / "cut.pt")
    torch.save({**blob, "kind": "eegnet"}, tmp_path / "eegnet.pt")  # xDAWN's arrays where EEGNet's should be
    with pytest.raises(ValueError, match=r"eegnet.pt: weights of another layout .*key"):
        ErrPDecoder.load(tmp_path / "eegnet.pt")
    del blob["eegnet"]
    torch.save(blob, tmp_path / "old.pt")
    with pytest.raises(ValueError, match="old.pt: a decoder checkpoint without 'eegnet'"):
        ErrPDecoder.load(tmp_path / "old.pt")
    (tmp_path / "junk.pt").write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match="not a decoder checkpoint"):
        ErrPDecoder.load(tmp_path / "junk.pt")
    torch.save({"model": argparse.Namespace(run="code")}, tmp_path / "pickled.pt")  # an object, not tensors
    with pytest.raises(ValueError, match="weights_only=True refused it") as refused:
        ErrPDecoder.load(tmp_path / "pickled.pt")
    assert "False" not in str(refused.value)  # not torch's advice to load it unsafely
    assert not list(tmp_path.glob("*.part"))


def stream_through(decoder, raw, chunk=32, **options) -> dict:
    """A recording streamed into an OnlineDecoder in chunks, a query at each annotated onset ->
    {query id: Decoded or Rejected}."""
    events, _ = mne.events_from_annotations(raw, event_id={"correct": 1, "error": 2}, verbose=False)
    online = OnlineDecoder(decoder, buffer_s=70, **options)
    out = [r for k, onset in enumerate(events[:, 0]) for r in online.on_query(k, int(onset))]
    data = raw.get_data().astype(np.float32)
    for i in range(0, data.shape[1], chunk):
        out += online.on_chunk(i, data[:, i:i + chunk])
    return {r.query_id: r for r in out if r.query_id >= 0}


def decoded_p_error(results: dict) -> dict:
    return {q: r.p_error for q, r in sorted(results.items()) if isinstance(r, Decoded)}


def test_online_decoder_equals_offline_and_rejects_broken_streams(sessions):
    decoder = calibrate(sessions[:3], kind="xdawn", folds=0)
    raw = sessions[3]
    events, _ = mne.events_from_annotations(raw, event_id={"correct": 1, "error": 2}, verbose=False)
    X, _, _, _ = epochs_from_recordings([raw])
    offline = decoder.p_error(X)
    decoded = decoded_p_error(stream_through(decoder, raw))
    data = raw.get_data().astype(np.float32)
    first = [k for k, onset in enumerate(events[:, 0]) if onset < 2 * SFREQ]  # inside the filter's settling time
    assert sorted(decoded) == [k for k in range(len(events)) if k not in first]
    np.testing.assert_allclose([decoded[k] for k in sorted(decoded)], offline[sorted(decoded)], atol=1e-4)

    broken = OnlineDecoder(decoder, buffer_s=70)
    onsets = {0: 20480, 1: 40960, 2: 61440}   # 10 s, 20 s, 30 s
    out = [r for q, s in onsets.items() for r in broken.on_query(q, s)]
    for i in range(0, 80000, 32):
        chunk = data[:, i:i + 32].copy()
        if 40000 <= i < 40064:
            continue                      # a gap just before query 1's epoch
        if 61440 <= i < 61472:
            chunk[5, 3] = np.nan          # NaN inside query 2's epoch
        out += broken.on_chunk(i, chunk)
    out += broken.on_chunk(1024, data[:, 1024:1056])   # an old chunk again
    counters = [r.counter for r in out if isinstance(r, Rejected)]
    assert counters.count("gap") == 1 and counters.count("bad_chunk") == 1 and counters.count("reordered") == 1
    assert {r.query_id for r in out if isinstance(r, Decoded)} == {0}
    assert {r.query_id for r in out if isinstance(r, Rejected) and r.counter == "rejected_epoch"} == {1, 2}


def test_a_replayed_recording_restarts_the_decoders_filter_where_its_parts_join(tmp_path, sessions):
    """Two sessions joined as MNE joins them (saved as FIF, first sample not 0), replayed as
    eeg_source replays a file: each part's epochs decode as that session decodes alone, and those
    within the filter's settling time after the join are refused, as after the stream's start."""
    from bci_eeg.eeg_source_node import RecordingStream
    decoder = calibrate(sessions[:3], kind="xdawn", folds=0)
    parts = [sessions[3], sessions[4]]
    joined = mne.concatenate_raws([r.copy() for r in parts], verbose=False).crop(tmin=0.5)
    joined.save(tmp_path / "joined_raw.fif", verbose="error")
    stream = RecordingStream(tmp_path / "joined_raw.fif")
    n0 = parts[0].n_times - int(0.5 * SFREQ)  # the first part's samples after the crop
    assert stream.joins == [n0] and stream.index(n0 - 1) == n0 - 1 and stream.index(n0) == n0 + stream.JOIN_GAP
    for target in (n0, n0 + stream.JOIN_GAP, n0 + 5000):  # a resumed replay's start: the join's skipped index too
        resumed = RecordingStream(tmp_path / "joined_raw.fif")
        resumed.seek(target)
        assert resumed.next_index == max(target, n0 + stream.JOIN_GAP) and resumed.markers
        assert [m for m in stream.markers if m[0] >= target] == resumed.markers
    onsets = [(sample, d) for sample, d, _ in stream.markers if d in EVENT_ID]
    online = OnlineDecoder(decoder, buffer_s=140)
    out = [r for k, (sample, _) in enumerate(onsets) for r in online.on_query(k, sample)]
    while (first := stream.next_index, data := stream.read(32))[1].shape[1]:
        out += online.on_chunk(first, data.astype(np.float32))
    results = {r.query_id: r for r in out if r.query_id >= 0}
    assert [r.counter for r in out if isinstance(r, Rejected) and r.query_id < 0] == ["gap"]

    offline = []  # each part's epochs as MNE makes them from that part alone, onsets from the part's start
    for part, crop in zip(parts, (0.5, 0.0)):
        alone = part.copy().crop(tmin=crop)
        events, _ = mne.events_from_annotations(alone, event_id=EVENT_ID, verbose=False)
        X, _, _, _ = epochs_from_recordings([alone])
        offline += list(zip(events[:, 0] - alone.first_samp, decoder.p_error(X)))
    assert len(offline) == len(onsets)
    settling = int(SETTLE_S * SFREQ) + PRE.samples_before(SFREQ)
    early = {k for k, (onset, _) in enumerate(offline) if onset < settling}
    assert any(sample > n0 for k, (sample, _) in enumerate(onsets) if k in early)  # some right after the join
    decoded = decoded_p_error(results)
    assert sorted(decoded) == sorted(set(range(len(onsets))) - early)
    assert {results[k].counter for k in early} == {"rejected_epoch"}
    np.testing.assert_allclose([decoded[k] for k in sorted(decoded)], [offline[k][1] for k in sorted(decoded)],
                               atol=1e-4)


def test_an_electrode_off_is_interpolated_from_its_neighbours_up_to_a_tenth_of_the_channels(tmp_path, sessions):
    """Cz flat for a whole session: its epochs decode from Cz interpolated by MNE's spherical
    splines nearly as from the real Cz, closer than from a flat Cz; with more channels off than
    interpolate_bads allows, or a model without positions, or interpolation off, they are refused."""
    decoder = calibrate(sessions[:3], kind="xdawn", folds=0)
    assert decoder.ch_pos.shape == (64, 3)  # from the recordings' biosemi64 montage, kept in the model file
    np.testing.assert_allclose(ErrPDecoder.load(decoder.save(tmp_path / "d.pt")).ch_pos, decoder.ch_pos)
    raw = sessions[3]

    def decode(recording, model=decoder, **options):
        return stream_through(model, recording, chunk=256, **options)

    def off(*names):
        return raw.copy().apply_function(lambda x: x * 0.0, picks=list(names))

    intact = decode(raw)
    queries = sorted(q for q, r in intact.items() if isinstance(r, Decoded))  # not those in the filter's settling
    assert len(queries) >= len(intact) - 2 and not any(intact[q].interpolated for q in queries)
    interpolated = decode(off("Cz"))
    assert all(interpolated[q].interpolated == ("Cz",) for q in queries)
    p_intact = np.array([intact[q].p_error for q in queries])
    p_interpolated = np.array([interpolated[q].p_error for q in queries])
    X, _, _, _ = epochs_from_recordings([raw])
    X[:, decoder.ch_names.index("Cz")] = 0.0  # what the model would see had the flat Cz been let through
    p_flat = decoder.p_error(X)[queries]
    corr = np.corrcoef(p_intact, p_interpolated)[0, 1]
    off_interpolated, off_flat = np.abs(p_interpolated - p_intact).mean(), np.abs(p_flat - p_intact).mean()
    print(f"P(error) with Cz interpolated against the real Cz: correlation {corr:.3f}, mean difference "
          f"{off_interpolated:.3f} (Cz left flat: {off_flat:.3f}), {len(queries)} epochs")
    assert corr > 0.95 and off_interpolated < 0.5 * off_flat
    assert np.mean((p_interpolated < 0.5) == (p_intact < 0.5)) >= 0.9

    seven = ("Cz", "FCz", "C1", "C2", "CPz", "FC1", "FC2")  # more than a tenth of 64
    refused = decode(off(*seven))
    assert all(isinstance(refused[q], Rejected) and set(refused[q].channels) == set(seven) for q in queries)
    assert "7 of 64; interpolate_bads lets it interpolate 6" in refused[queries[0]].why
    assert all(isinstance(decode(off(*seven[:6]))[q], Decoded) for q in queries)
    assert all(isinstance(r, Rejected) for r in decode(off("Cz"), interpolate_bads=0.0).values())
    no_montage = decode(off("Cz"), replace(decoder, ch_pos=None))
    assert "the model has no channel positions" in no_montage[queries[0]].why
    with pytest.raises(ValueError, match="interpolate_bads 1.5"):
        OnlineDecoder(decoder, interpolate_bads=1.5)


@pytest.mark.parametrize("sfreq", [1000.0, 250.0])
def test_amplifiers_at_rates_that_are_not_a_multiple_of_128_hz_are_decoded_online_as_offline(sfreq, sessions):
    """A 1000 or 250 Hz amplifier: its epochs are taken at 128 Hz by linear interpolation, the same
    offline and online; they match the 2048 Hz recording's of the same signal, and a decoder
    trained on them finds the ErrPs."""
    assert PRE.n_times(sfreq) == PRE.n_times(SFREQ) == 103
    with pytest.raises(ValueError, match="100 Hz: the decoder needs 128 Hz or more"):
        PRE.sample_positions(100.0)
    resampled = sessions[0].copy().resample(sfreq, verbose=False)  # the same signal, as the other amplifier records it
    X_2048, _, _, _ = epochs_from_recordings([sessions[0]])
    X, _, _, rate = epochs_from_recordings([resampled])
    assert rate == sfreq and X.shape == X_2048.shape
    print(f"{sfreq:g} Hz: epochs off the 2048 Hz recording's by {np.linalg.norm(X - X_2048) / np.linalg.norm(X_2048):.1%}")
    assert min(np.corrcoef(a.ravel(), b.ravel())[0, 1] for a, b in zip(X, X_2048)) > 0.99

    recordings = [simulate_session(CLEAR, s, sfreq=sfreq) for s in range(4)]
    decoder = calibrate(recordings[:3], kind="xdawn", folds=0)
    X_test, y_test, _, _ = epochs_from_recordings(recordings[3:])
    offline = decoder.p_error(X_test)
    assert scores(y_test, offline)["roc_auc"] > 0.75  # chance: 0.5
    decoded = decoded_p_error(stream_through(decoder, recordings[3]))
    assert len(decoded) >= len(offline) - 2  # but those in the filter's settling time
    np.testing.assert_allclose([decoded[k] for k in sorted(decoded)], offline[sorted(decoded)], atol=1e-4)


def test_the_average_reference_is_mnes_offline_and_the_same_online_also_with_a_channel_interpolated(tmp_path,
                                                                                                    sessions):
    """--reference average: the epochs equal MNE's set_eeg_reference("average") on the filtered
    Raw; online, each window is re-referenced after a flat channel is interpolated (a flat Cz
    would otherwise pull the average), and decodes as offline; the model file keeps the choice."""
    average = Preprocessing(reference="average")
    with pytest.raises(ValueError, match="reference 'mastoids': one of none, average"):
        Preprocessing(reference="mastoids")
    raw = sessions[3]
    direct = raw.copy().filter(1.0, 30.0, method="iir", iir_params=dict(order=4, ftype="butter", output="sos"),
                               phase="forward", verbose=False).set_eeg_reference("average", verbose=False)
    events, _ = mne.events_from_annotations(direct, event_id={"correct": 1, "error": 2}, verbose=False)
    reference = mne.Epochs(direct, events, tmin=-0.2, tmax=0.8, baseline=(None, 0), preload=True,
                           verbose=False).get_data()[:, :, 410::16]
    X, _, _, _ = epochs_from_recordings([raw], average)
    np.testing.assert_allclose(X, reference, rtol=1e-5, atol=1e-12)
    assert np.abs(X.mean(axis=1)).max() < 1e-9  # every sample's channels average to zero

    decoder = ErrPDecoder.load(calibrate(sessions[:3], kind="xdawn", folds=0, pre=average).save(tmp_path / "avg.pt"))
    assert decoder.pre.reference == "average"
    offline = decoder.p_error(X)
    for recording in (raw, raw.copy().apply_function(lambda x: x * 0.0, picks=["Cz"])):
        decoded = decoded_p_error(stream_through(decoder, recording))
        assert len(decoded) >= len(events) - 2
        got, want = list(decoded.values()), offline[list(decoded)]
        if recording is raw:
            np.testing.assert_allclose(got, want, atol=1e-4)
        else:
            assert np.corrcoef(got, want)[0, 1] > 0.95


def test_a_calibration_with_an_electrode_off_interpolates_it_as_online_and_trains(tmp_path, sessions):
    """Calibration sessions with Cz flat throughout (and Pz marked bad in one file's info) train
    a decoder (xDAWN's singular covariance was a LinAlgError before): their epochs have those
    channels interpolated, counted in the model's metrics, and a stream with Cz flat decodes
    online exactly as offline; epochs with more channels off than can be interpolated are left out."""
    def cz_off(raw):
        return raw.copy().apply_function(lambda x: x * 0.0, picks=["Cz"])
    marked = cz_off(sessions[1])
    marked.info["bads"] = ["Pz"]
    for i, raw in enumerate((cz_off(sessions[0]), marked, cz_off(sessions[2]))):
        raw.save(tmp_path / f"s{i}_raw.fif", verbose="error")
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_eeg.py"), str(tmp_path), "--classifier", "xdawn",
                        "--folds", "2", "--out", str(tmp_path / "d.pt")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "flat or saturated channels interpolated (epochs): {'Cz': 87, 'Pz': 29}" in p.stdout, p.stdout
    decoder = ErrPDecoder.load(tmp_path / "d.pt")
    assert decoder.metrics["bad_channels"] == {"refused_epochs": 0, "interpolated": {"Cz": 87, "Pz": 29}}

    raw = cz_off(sessions[3])
    X, _, _, _ = epochs_from_recordings([raw])
    offline = decoder.p_error(X)
    decoded = decoded_p_error(stream_through(decoder, raw))
    assert len(decoded) >= len(offline) - 2
    np.testing.assert_allclose(list(decoded.values()), offline[list(decoded)], atol=1e-4)

    seven = raw.copy().apply_function(lambda x: x * 0.0, picks=["FC1", "C1", "CPz", "FC2", "FCz", "C2"])
    report = {}
    X, y, _, _ = epochs_from_recordings([seven], report=report)
    assert len(X) == len(y) == 0 and report["refused_epochs"] == len(offline)
    (tmp_path / "seven").mkdir()
    seven.save(tmp_path / "seven" / "s_raw.fif", verbose="error")
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_eeg.py"), str(tmp_path / "seven"),
                        "--out", str(tmp_path / "none.pt")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and f"0 correct and 0 error epochs (and {len(offline)} left out" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "none.pt").exists()


def test_the_online_decoder_is_settled_once_a_query_now_would_find_its_epoch(sessions):
    """eeg_decoder reports WARN until `settled` (the launcher starts a run only then): a query
    with its onset at that moment is decoded, one a chunk earlier is not; a gap unsettles it."""
    decoder = calibrate(sessions[:3], kind="xdawn", folds=0)
    data = sessions[3].get_data().astype(np.float32)
    wait = SETTLE_S * SFREQ + PRE.samples_before(SFREQ)  # samples from the first chunk, or from a gap

    def stream(online, start, stop):
        """Chunks of 32 from `start` to `stop`: (results, the sample count at which `settled` first held)."""
        results, first_settled = [], None
        for i in range(start, stop, 32):
            results += online.on_chunk(i, data[:, i:i + 32])
            if online.settled and first_settled is None:
                first_settled = i + 32
        return results, first_settled

    online = OnlineDecoder(decoder)
    assert not online.settled
    ready = stream(online, 0, 3 * 2048)[1]
    assert ready == int(np.ceil(wait / 32)) * 32
    fresh = OnlineDecoder(decoder)
    results = fresh.on_query(0, ready - 1) + fresh.on_query(1, ready - 33) + stream(fresh, 0, 4 * 2048)[0]
    assert [type(r) for r in results if r.query_id == 0] == [Decoded]
    assert [r.counter for r in results if r.query_id == 1] == ["rejected_epoch"]

    resumed = 3 * 2048 + 32  # one chunk missing after 3 s
    assert online.settled and not stream(online, resumed, resumed + 32)[1]
    assert stream(online, resumed + 32, 6 * 2048)[1] == resumed + int(np.ceil(wait / 32)) * 32
