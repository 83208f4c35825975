"""LabRecorder files (XDF): the amplifier's stream and eeg_source's query markers read as a
calibration recording (recordings.read_xdf), the same epochs as the session they hold."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pylsl
import pytest
from bci_eeg.decoder import epochs_from_recordings
from bci_eeg.lsl import MarkerOutlet
from bci_eeg.recordings import RecordingError, read_recording, simulate_session
from bci_eeg.subjects import SUBJECTS
from xdf_file import write_xdf

SCRIPTS = pathlib.Path(__file__).resolve().parent.parent / "scripts"
NOMINAL, REAL = 2048.0, 2048.0 * (1 + 100e-6)  # an amplifier 100 ppm fast
T0 = 500.0


@pytest.fixture(scope="module")
def session():
    return simulate_session(SUBJECTS["S1"], 0, duration_s=20)


def eeg_stream(raw, name="amp", unit="microvolts"):
    """The session as its amplifier streams it: 64 EEG channels in µV and a trigger channel."""
    info = pylsl.StreamInfo(name, "EEG", len(raw.ch_names) + 1, NOMINAL, pylsl.cf_float32, name)
    channels = info.desc().append_child("channels")
    for label, kind in [(c, "EEG") for c in raw.ch_names] + [("TRIG", "TRIGGER")]:
        channel = channels.append_child("channel")
        channel.append_child_value("label", label)
        channel.append_child_value("type", kind)
        if unit:
            channel.append_child_value("unit", unit)
    values = np.vstack([raw.get_data() * 1e6, np.zeros(raw.n_times)]).T.astype(np.float32)
    return info.as_xml(), T0 + np.arange(raw.n_times) / REAL, values


def marker_stream(raw, name="amp-markers"):
    """eeg_source's markers: each onset's judgement, stamped when the action was shown."""
    samples = [int(round(a["onset"] * NOMINAL)) for a in raw.annotations]
    texts = [[f"{a['description']} query={i} state=0 action=0"] for i, a in enumerate(raw.annotations)]
    return MarkerOutlet(name).outlet.get_info().as_xml(), T0 + np.array(samples) / REAL, texts


def other_markers():
    info = pylsl.StreamInfo("experiment", "Markers", 1, pylsl.IRREGULAR_RATE, pylsl.cf_string, "experiment")
    return info.as_xml(), np.array([T0, T0 + 19.0]), [["start"], ["stop"]]


def test_a_labrecorder_file_reads_as_the_session_it_holds(tmp_path, session):
    """Onsets on the sample they were shown at, although the amplifier runs off its nominal
    rate (4 samples over these 20 s by the nominal count); the EEG in volts without the
    trigger channel; the epochs train_eeg.py trains on the same as the session's."""
    path = write_xdf(tmp_path / "sub-01_ses-01.xdf", [eeg_stream(session), other_markers(), marker_stream(session)])
    with pytest.warns(UserWarning, match="1 of 9 onsets left out"):  # the first: too near the start
        back = read_recording(path)
    assert back.ch_names == session.ch_names and back.info["sfreq"] == NOMINAL and back.get_montage() is not None
    shown = {round(a["onset"] * NOMINAL): a["description"] for a in session.annotations}
    got = {round(a["onset"] * NOMINAL): a["description"] for a in back.annotations}
    assert len(got) == 8 and all(shown.get(s) == d for s, d in got.items())
    assert back.n_times == session.n_times
    assert np.abs(back.get_data() - session.get_data()).max() < 1e-10
    same = session.copy().set_annotations(back.annotations)
    X, y, _, _ = epochs_from_recordings([back])
    X_ref, y_ref, _, _ = epochs_from_recordings([same])
    np.testing.assert_array_equal(y, y_ref)
    np.testing.assert_allclose(X, X_ref, atol=1e-9)


def test_a_file_whose_amplifier_stopped_for_an_hour_reads_as_the_two_parts_it_holds(tmp_path, session):
    """The second half of the session stamped an hour later (markers too): 20 s of EEG, not an
    hour of zeros, joined at 10 s as MNE joins recordings; the onsets next to the join (9 s,
    11 s) and at the start are left out, the others on their samples."""
    info, stamps, values = eeg_stream(session)
    later = np.arange(len(stamps)) >= len(stamps) // 2
    markers_info, marker_stamps, texts = marker_stream(session)
    joined_at = stamps[later][0]
    path = write_xdf(tmp_path / "s.xdf", [(info, stamps + 3600.0 * later, values),
                                         (markers_info, marker_stamps + 3600.0 * (marker_stamps >= joined_at), texts)])
    with pytest.warns(UserWarning, match="3 of 9 onsets left out"):
        back = read_recording(path)
    assert back.n_times == session.n_times
    np.testing.assert_allclose(back.get_data(), session.get_data(), atol=1e-10)
    assert [(a["onset"], a["description"]) for a in back.annotations] == sorted(
        [(a["onset"], a["description"]) for a in session.annotations if a["onset"] not in (1.0, 9.0, 11.0)]
        + [(10.0, "BAD boundary"), (10.0, "EDGE boundary")])


def test_a_file_whose_amplifier_went_silent_for_half_a_second_keeps_its_onsets_on_their_samples(tmp_path, session):
    """The second half stamped 0.5 s later (as lsl_stream.py pauses where --loop starts over):
    1024 samples that never came, zeros in the recording; every onset kept on the sample its
    EEG is at (pyxdf's smoothing across the pause had moved them by up to 0.36 s); those whose
    epochs touch the pause (9 s, 11 s) or the start are left out."""
    info, stamps, values = eeg_stream(session)
    later = np.arange(len(stamps)) >= len(stamps) // 2
    markers_info, marker_stamps, texts = marker_stream(session)
    path = write_xdf(tmp_path / "s.xdf", [(info, stamps + 0.5 * later, values),
                                         (markers_info, marker_stamps + 0.5 * (marker_stamps >= stamps[later][0]), texts)])
    with pytest.warns(UserWarning, match="3 of 9 onsets left out"):
        back = read_recording(path)
    half, gap = len(stamps) // 2, int(0.5 * NOMINAL)
    data, shown = back.get_data(), session.get_data()
    np.testing.assert_allclose(data[:, :half], shown[:, :half], atol=1e-10)
    assert not data[:, half:half + gap].any()
    np.testing.assert_allclose(data[:, half + gap:], shown[:, half:back.n_times - gap], atol=1e-10)
    assert [(a["onset"], a["description"]) for a in back.annotations] == [
        (a["onset"] + 0.5 * (a["onset"] > 10), a["description"]) for a in session.annotations
        if a["onset"] not in (1.0, 9.0, 11.0)]


def test_an_eeg_stream_without_units_reads_with_the_unit_given(tmp_path, session):
    path = write_xdf(tmp_path / "s.xdf", [eeg_stream(session, unit=""), marker_stream(session)])
    with pytest.raises(RecordingError, match="channel Fp1: no unit in the metadata"):
        read_recording(path)
    with pytest.warns(UserWarning):
        assert len(read_recording(path, unit="microvolts").annotations) == 8


@pytest.mark.parametrize("streams, why", [
    (lambda s: [marker_stream(s)], "0 EEG streams with a sampling rate among"),
    (lambda s: [eeg_stream(s), eeg_stream(s, "amp2"), marker_stream(s)], "2 EEG streams"),
    (lambda s: [eeg_stream(s), other_markers()], "no marker streams judge the actions"),
    (lambda s: [eeg_stream(s), marker_stream(s, "a"), marker_stream(s, "b")], "2 marker streams judge the actions"),
    (lambda s: [eeg_stream(s.copy().crop(0, 0.5)), marker_stream(s)], r"s.xdf: no whole second of EEG in it \(1025 samples\)"),
])
def test_files_that_do_not_hold_one_amplifier_and_its_judgements_are_refused(tmp_path, session, streams, why):
    path = write_xdf(tmp_path / "s.xdf", streams(session))
    with pytest.raises(RecordingError, match=why):
        read_recording(path)


def test_a_file_that_is_not_xdf_is_refused(tmp_path):
    (tmp_path / "s.xdf").write_bytes(b"BIOSEMI" * 100)
    with pytest.raises(RecordingError, match="cannot be read as XDF"):
        read_recording(tmp_path / "s.xdf")


def test_train_eeg_trains_on_a_folder_of_labrecorder_files(tmp_path):
    for s in (0, 1):
        raw = simulate_session(SUBJECTS["S1"], s, duration_s=30)
        write_xdf(tmp_path / f"ses-{s}.xdf", [eeg_stream(raw), marker_stream(raw)])
    p = subprocess.run([sys.executable, str(SCRIPTS / "train_eeg.py"), str(tmp_path), "--classifier", "xdawn", "--folds", "2",
                        "--out", str(tmp_path / "m.pt"), "--json"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    assert report["epochs"] == 2 * 13 and len(report["recordings"]) == 2 and (tmp_path / "m.pt").is_file()
