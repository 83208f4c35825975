"""Offline calibration recordings (core: no rclpy).

Paper: the subject watches the robot run a random policy in 20 one-minute sessions while
EEG and the ground-truth judgement of every action are recorded (~600 labelled epochs).
`simulate_session` does that with a simulated subject; recordings are BDF files (24-bit,
as BioSemi writes them) whose annotations mark every action onset as "correct" or "error".
"""
import pathlib

import edfio
import mne
import numpy as np
from bci_sim.seeding import keyed_rng
from bci_sim.tasks import make_env

from .preprocessing import EVENT_ID, SETTLE_S, Preprocessing
from .simulated_eeg import MONTAGE, SimulatedAmplifier, Subject


class RecordingError(ValueError):
    """A recording that cannot be used; the message names the file and the problem."""


def simulate_session(subject: Subject, session: int, duration_s: float = 60.0, action_period_s: float = 2.0,
                     task: str = "reaching", chunk: int = 2048) -> mne.io.RawArray:
    """One session: a random policy acts every action_period_s; the simulated subject's EEG
    with an evoked response at every onset (an ErrP where the action was bad)."""
    amp = SimulatedAmplifier(subject, session)
    env = make_env(task, seed=subject.seed * 1000 + session)
    rng = keyed_rng(subject.seed, "calibration_policy", session)
    n = int(duration_s * amp.sfreq)
    onsets, texts = [], []
    obs, info = env.reset()
    t = 1.0  # the first action one second in, after the filters have settled a little
    while t + 1.0 < duration_s:
        action = int(rng.integers(env.action_space.n))
        bad = not env.good_actions(info["state_id"])[action]
        onsets.append(t)
        texts.append("error" if bad else "correct")
        amp.mark(int(round(t * amp.sfreq)), bad)
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            obs, info = env.reset()
        t += action_period_s
    data = np.concatenate([amp.read(min(chunk, n - i)) for i in range(0, n, chunk)], axis=1)
    raw = mne.io.RawArray(data, mne.create_info(amp.ch_names, amp.sfreq, "eeg"), verbose=False)
    raw.set_montage(MONTAGE)
    raw.set_annotations(mne.Annotations(onsets, [0.0] * len(onsets), texts))
    return raw


def write_bdf(raw: mne.io.BaseRaw, path) -> pathlib.Path:
    """Raw (volts) -> BDF in microvolts with the annotations; written whole or not at all."""
    path = pathlib.Path(path)
    data = raw.get_data(picks="eeg") * 1e6
    limit = float(np.ceil(np.abs(data).max() * 1.1 + 1))
    signals = [edfio.BdfSignal(row, raw.info["sfreq"], label=name, physical_dimension="uV",
                               physical_range=(-limit, limit), prefiltering="none")
               for name, row in zip(raw.ch_names, data)]
    annotations = [edfio.EdfAnnotation(float(a["onset"]), None, a["description"]) for a in raw.annotations]
    tmp = path.with_suffix(".part")
    edfio.Bdf(signals, annotations=annotations, data_record_duration=1.0).write(tmp)
    tmp.replace(path)
    return path


def check_complete(path: pathlib.Path) -> None:
    """An EDF/BDF file must hold every data record its header declares (readers silently
    return a truncated recording otherwise)."""
    head = path.read_bytes()[:256]
    try:
        header_bytes, records, n_signals = int(head[184:192]), int(head[236:244]), int(head[252:256])
        with path.open("rb") as f:
            f.seek(256 + n_signals * 216)
            per_record = sum(int(f.read(8)) for _ in range(n_signals))
    except ValueError:
        raise RecordingError(f"{path}: cannot be read (not an EDF/BDF header)") from None
    bytes_per_sample = 3 if path.suffix.lower() == ".bdf" else 2
    expected = header_bytes + records * per_record * bytes_per_sample
    if records >= 0 and path.stat().st_size < expected:
        raise RecordingError(f"{path}: truncated ({path.stat().st_size} bytes, the header declares {records} "
                             f"records = {expected} bytes)")


def read_recording(path) -> mne.io.BaseRaw:
    """A BDF/EDF/FIF recording with its montage; a clear error for anything unusable."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    readers = {".bdf": mne.io.read_raw_bdf, ".edf": mne.io.read_raw_edf, ".fif": mne.io.read_raw_fif}
    reader = readers.get(path.suffix.lower())
    if reader is None:
        raise RecordingError(f"{path}: not a BDF, EDF or FIF file")
    if path.suffix.lower() in (".bdf", ".edf"):
        check_complete(path)
    try:
        raw = reader(path, preload=True, verbose="error")
    except Exception as err:  # MNE raises several types for a corrupt or truncated header / data
        raise RecordingError(f"{path}: cannot be read ({type(err).__name__}: {err})") from None
    if not any(a["description"] in EVENT_ID for a in raw.annotations):
        raise RecordingError(f"{path}: no action onsets annotated as {sorted(EVENT_ID)}")
    return with_montage(raw)


def with_montage(raw: mne.io.BaseRaw) -> mne.io.BaseRaw:
    """The biosemi64 positions where every channel is one of its names."""
    montage = mne.channels.make_standard_montage(MONTAGE)
    if set(raw.ch_names) <= set(montage.ch_names):
        raw.set_montage(montage)
    return raw


def recording_from_log(chunks, ch_names, sfreq: float, onsets, bad) -> tuple:
    """A logged session -> (Raw in volts with a "correct"/"error" annotation at each action
    onset, onsets left out).

    chunks: (first_sample, stamp_s, channels x samples) as eeg/raw carried them; onsets: the
    queries' on-screen onsets on the same clock; bad: the ground truth of each action. Times
    map to samples from the first chunk's stamp, as eeg_decoder maps them online. Samples that
    never arrived are zeros, and an onset whose epoch, or the filter's settling time around
    it, touches them is left out, as is one outside the recording (cut to whole seconds)."""
    chunks = sorted(chunks, key=lambda c: c[0])
    first, stamp = chunks[0][0], chunks[0][1]
    end = max(f + d.shape[1] for f, _, d in chunks) - first
    n = int(end // sfreq * sfreq)  # whole seconds, as write_bdf's one-second data records need
    data, arrived = np.zeros((len(ch_names), end)), np.zeros(end, bool)
    for f, _, d in chunks:
        data[:, f - first:f - first + d.shape[1]] = d
        arrived[f - first:f - first + d.shape[1]] = True
    data, arrived = data[:, :n], arrived[:n]
    pre = Preprocessing()
    before = pre.samples_before(sfreq) + int(SETTLE_S * sfreq)
    after = pre.samples_after(sfreq) + int(SETTLE_S * sfreq)
    at = np.round((np.asarray(onsets, float) - stamp) * sfreq).astype(int)
    keep = np.array([before <= a < n - after and arrived[a - before:a + after].all() for a in at], bool)
    raw = mne.io.RawArray(data, mne.create_info(list(ch_names), sfreq, "eeg"), verbose=False)
    raw.set_annotations(mne.Annotations(at[keep] / sfreq, 0.0, ["error" if b else "correct"
                                                               for b in np.asarray(bad, bool)[keep]]))
    return with_montage(raw), int((~keep).sum())
