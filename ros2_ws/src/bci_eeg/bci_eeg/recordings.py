"""Offline calibration recordings (core: no rclpy).

Paper: the subject watches the robot run a random policy in 20 one-minute sessions while
EEG and the ground-truth judgement of every action are recorded (~600 labelled epochs).
`simulate_session` does that with a simulated subject; recordings are BDF files (24-bit,
as BioSemi writes them) whose annotations mark every action onset as "correct" or "error".
A lab that records with LabRecorder trains on its XDF files as they are (read_xdf).
"""
import bisect
import pathlib
import warnings

import edfio
import mne
import numpy as np
import pyxdf
from bci_sim.seeding import keyed_rng
from bci_sim.tasks import make_env

from .lsl import LslStreamError, layout_of
from .events import EVENT_ID
from .preprocessing import SETTLE_S, Preprocessing
from .sample_clock import GAP_TOLERANCE_S, SampleClock, SampleCounter
from .simulated_eeg import MONTAGE, SFREQ, SimulatedAmplifier
from .subjects import Subject


MAX_FILLED_GAP_S = 10.0  # a log's longer gaps split the recording: zeros for hours would fill memory


class RecordingError(ValueError):
    """A recording that cannot be used; the message names the file and the problem."""


def simulate_session(subject: Subject, session: int, duration_s: float = 60.0, action_period_s: float = 2.0,
                     task: str = "reaching", chunk: int = 2048, sfreq: float = SFREQ) -> mne.io.RawArray:
    """One session: a random policy acts every action_period_s; the simulated subject's EEG
    with an evoked response at every onset (an ErrP where the action was bad), sampled at sfreq."""
    amp = SimulatedAmplifier(subject, session, sfreq)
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
    """Raw (volts) -> BDF of its EEG channels in microvolts with the annotations; written whole
    or not at all (a file that does not fit raises OSError naming it, and leaves nothing)."""
    path = pathlib.Path(path)
    picks = mne.pick_types(raw.info, eeg=True, exclude=())
    data = raw.get_data(picks)  # one copy of the samples, scaled in place: a session's EEG is gigabytes
    data *= 1e6
    limit = float(np.ceil(max(data.max(), -data.min()) * 1.1 + 1))
    signals = [edfio.BdfSignal(row, raw.info["sfreq"], label=raw.ch_names[i], physical_dimension="uV",
                               physical_range=(-limit, limit), prefiltering="none")
               for i, row in zip(picks, data)]
    annotations = [edfio.EdfAnnotation(float(a["onset"]), None, a["description"]) for a in raw.annotations]
    tmp = path.with_suffix(".part")
    try:
        edfio.Bdf(signals, annotations=annotations, data_record_duration=1.0).write(tmp)
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise OSError(f"could not write {path}: {err.strerror or err}") from err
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


READERS = {".bdf": mne.io.read_raw_bdf, ".edf": mne.io.read_raw_edf, ".fif": mne.io.read_raw_fif,
           ".vhdr": mne.io.read_raw_brainvision}
TRIGGER_MASK = 2 ** 16 - 1  # a BioSemi Status channel's trigger bits; bits 16-23 are its system's (CMS, battery)


def read_recording(path, unit: str = "", events: dict | None = None) -> mne.io.BaseRaw:
    """A BDF/EDF/FIF/BrainVision/XDF recording's EEG channels with their montage (a BioSemi
    file's Status channel and other non-EEG channels left out, as the decoder never sees them);
    a clear error for anything unusable. unit: the EEG unit of an XDF stream whose metadata
    gives none. events: the lab's own codes of the action onsets (events.parse_events), where the file
    does not annotate them "correct" / "error"."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    if path.suffix.lower() == ".xdf":
        raw = read_xdf(path, unit)
    else:
        reader = READERS.get(path.suffix.lower())
        if reader is None:
            raise RecordingError(f"{path}: not a BDF, EDF, FIF, BrainVision (.vhdr) or XDF file")
        if path.suffix.lower() in (".bdf", ".edf"):
            check_complete(path)
        try:
            raw = reader(path, preload=True, verbose="error")
        except Exception as err:  # MNE raises several types for a corrupt or truncated header / data
            raise RecordingError(f"{path}: cannot be read ({type(err).__name__}: {err})") from None
    if events:
        label_onsets(raw, events, path)
    if not any(a["description"] in EVENT_ID for a in raw.annotations):
        raise RecordingError(f"{path}: no action onsets annotated as {sorted(EVENT_ID)}; where the lab codes them "
                             f"otherwise, name its codes (train_eeg.py --event correct=CODE --event error=CODE)"
                             f"{event_codes_in(raw)}")
    if "eeg" not in raw.get_channel_types():
        raise RecordingError(f"{path}: no EEG channels")
    return with_montage(raw.pick("eeg"))


def annotation_samples(raw: mne.io.BaseRaw) -> np.ndarray:
    """Each annotation's onset as an index into the Raw's data, as mne.events_from_annotations
    places it (less first_samp: a cropped FIF starts after its first sample's time)."""
    return np.round(raw.annotations.onset * raw.info["sfreq"]).astype(int) - raw.first_samp


def joins(raw: mne.io.BaseRaw) -> list:
    """Where the Raw's parts join: the first sample of each part after the first, as
    mne.concatenate_raws marks it ("EDGE boundary"; a log whose EEG stopped for a while too)."""
    return sorted({int(a) for a, d in zip(annotation_samples(raw), raw.annotations.description)
                   if d == "EDGE boundary" and 0 < a < raw.n_times})


def part_end(join_samples: list, sample: int, n_times: int) -> int:
    """The end of the part that holds the sample: the next of joins() after it, else the recording's end."""
    i = bisect.bisect_right(join_samples, sample)
    return join_samples[i] if i < len(join_samples) else n_times


def label_onsets(raw: mne.io.BaseRaw, events: dict, path) -> None:
    """Annotate "correct" / "error" where the lab's codes (events.parse_events) mark an onset: trigger
    values on the stim channels (BioSemi's system bits masked off), annotations by their text."""
    triggers = {code: label for label, codes in events.items() for code in codes if isinstance(code, int)}
    texts = {code: label for label, codes in events.items() for code in codes if isinstance(code, str)}
    orig_time = raw.annotations.orig_time  # the new annotations in the same frame as the file's own
    coded = [a for a in raw.annotations if a["description"] in texts]
    marked = mne.Annotations([a["onset"] for a in coded], 0.0, [texts[a["description"]] for a in coded], orig_time)
    found = trigger_events(raw) if triggers else np.zeros((0, 3), int)
    found = found[np.isin(found[:, 2], list(triggers))]
    if len(found):
        marked += mne.annotations_from_events(found, raw.info["sfreq"], triggers, raw.first_samp, orig_time)
    if not len(marked):
        raise RecordingError(f"{path}: none of the codes {events} mark an onset in it{event_codes_in(raw)}")
    raw.set_annotations(raw.annotations + marked)


def trigger_events(raw: mne.io.BaseRaw) -> np.ndarray:
    """MNE's events (sample, previous, value) from the stim channels, BioSemi's system bits masked off."""
    stim = [raw.ch_names[i] for i in mne.pick_types(raw.info, stim=True)]
    if not stim:
        return np.zeros((0, 3), int)
    return mne.find_events(raw, stim_channel=stim, shortest_event=1, mask=TRIGGER_MASK, mask_type="and",
                           verbose="error")


def event_codes_in(raw: mne.io.BaseRaw) -> str:
    """What the recording does mark, to choose the codes from."""
    values = sorted({int(v) for v in trigger_events(raw)[:, 2]})
    texts = sorted(set(raw.annotations.description))
    return f" (its trigger values: {values[:12]}; its annotations: {texts[:12]})"


def read_xdf(path: pathlib.Path, unit: str = "") -> mne.io.BaseRaw:
    """A LabRecorder file -> Raw in volts with a "correct"/"error" annotation at each action onset.

    The EEG is the file's one stream of type EEG, its channels and units from the stream's
    metadata as in a live run (lsl.layout_of). The onsets are the markers eeg_source sends in
    lsl mode (stream "<amplifier>-markers", each "correct" or "error" by the ground truth,
    stamped with the on-screen onset), or those of the file's one other string stream whose
    markers start with those words. pyxdf puts every stream on the recorder's clock and smooths
    the amplifier's timestamps; times then map to samples as eeg_decoder maps them online."""
    try:
        # pyxdf smooths the stamps by a line fitted between breaks, at gaps over 1 s by default: across
        # a shorter silence (an amplifier off for half a second) the fit moved every onset by up to
        # a third of a second. Breaks where the live stream's gap rule sees one (sample_clock).
        streams, _ = pyxdf.load_xdf(str(path), verbose=False, jitter_break_threshold_seconds=GAP_TOLERANCE_S,
                                    jitter_break_threshold_samples=0)
    except Exception as err:  # pyxdf raises several types for what is not XDF
        raise RecordingError(f"{path}: cannot be read as XDF ({type(err).__name__}: {err})") from None
    described = [f"{_field(s, 'name')} ({_field(s, 'type')})" for s in streams]
    eeg = [s for s in streams if _field(s, "type").upper() == "EEG" and _field(s, "channel_format") != "string"
           and float(_field(s, "nominal_srate") or 0) > 0]
    if len(eeg) != 1:
        raise RecordingError(f"{path}: {len(eeg)} EEG streams with a sampling rate among {described}; "
                             "train on a file that holds one amplifier")
    eeg = eeg[0]
    name, sfreq = _field(eeg, "name"), float(_field(eeg, "nominal_srate"))
    try:
        layout = layout_of(name, int(_field(eeg, "channel_count")), _xdf_channels(eeg["info"]), unit)
    except LslStreamError as err:
        raise RecordingError(f"{path}: {err}") from None
    stamps = np.asarray(eeg["time_stamps"], float)
    if not len(stamps):
        raise RecordingError(f"{path}: stream {name!r} holds no samples")
    volts = (np.asarray(eeg["time_series"], float)[:, layout.rows] * layout.to_volts).T
    per_s = int(sfreq)  # one stamp a second for the SampleClock, as a live stream gives one a chunk
    chunks = [(first + c - a, float(stamps[c]), volts[:, c:min(c + per_s, b)])
              for a, b, first in SampleCounter(sfreq).place(stamps) for c in range(a, b, per_s)]
    onsets, bad = _judged_onsets(streams, name, path, described)
    try:
        raw, left_out = recording_from_log(chunks, layout.names, sfreq, onsets, bad)
    except RecordingError as err:
        raise RecordingError(f"{path}: {err}") from None
    if left_out:
        warnings.warn(f"{path}: {left_out} of {len(onsets)} onsets left out (outside the EEG, or their epoch "
                      "touches samples that never came)", stacklevel=2)
    return raw


def _field(stream: dict, key: str) -> str:
    return (stream["info"].get(key) or [""])[0] or ""


def _xdf_channels(info: dict) -> list:
    """(label, type, unit) of every channel in an XDF stream header's desc/channels/channel."""
    def first(node, key):
        return ((node or {}).get(key) or [None])[0]
    channels = first(first(info, "desc"), "channels") or {}
    return [tuple((first(c, k) or "").strip() for k in ("label", "type", "unit")) for c in channels.get("channel", [])]


def _judged_onsets(streams, eeg_name: str, path, described) -> tuple:
    """(onset times, bad) from the markers that judge the actions shown."""
    judged = {}
    for s in streams:
        if _field(s, "channel_format") == "string":
            marks = [(float(t), words[0] == "error") for sample, t in zip(s["time_series"], s["time_stamps"])
                     if (words := (sample[0] or "").split()[:1]) and words[0] in EVENT_ID]
            if marks:
                judged[_field(s, "name")] = marks
    ours = f"{eeg_name}-markers"
    if ours not in judged and len(judged) != 1:
        raise RecordingError(f"{path}: {'no' if not judged else len(judged)} marker streams judge the actions "
                             f"(markers starting with {sorted(EVENT_ID)}) among {described}; eeg_source sends them "
                             f"as {ours!r}")
    marks = judged.get(ours) or next(iter(judged.values()))
    return [t for t, _ in marks], [b for _, b in marks]


def with_montage(raw: mne.io.BaseRaw) -> mne.io.BaseRaw:
    """Positions for a recording without its own: biosemi64's where every channel is one of its
    names, else the 10-05 system's (other caps), matched as MNE matches them, case aside."""
    if raw.get_montage() is not None:
        return raw
    for name in (MONTAGE, "colin27_1005"):
        montage = mne.channels.make_standard_montage(name)
        if {c.lower() for c in raw.ch_names} <= {c.lower() for c in montage.ch_names}:
            return raw.set_montage(montage, match_case=False)
    return raw


def recording_from_log(chunks, ch_names, sfreq: float, onsets, bad) -> tuple:
    """A logged session -> (Raw in volts with a "correct"/"error" annotation at each action
    onset, onsets left out).

    chunks: (first_sample, stamp_s, channels x samples) as eeg/raw carried them; onsets: the
    queries' on-screen onsets on the same clock; bad: the ground truth of each action. Times
    map to samples by sample_clock.SampleClock, as eeg_decoder maps them online. Samples that
    never arrived are zeros, up to MAX_FILLED_GAP_S of them; a longer gap (the amplifier off
    for a while) is cut out, the parts joined as mne.concatenate_raws joins them (a "BAD
    boundary" and an "EDGE boundary" annotation, where filters restart). An onset whose epoch,
    or the filter's settling time around it, touches missing samples or a part's end is left
    out, as is one outside the recording (each part cut to whole seconds)."""
    chunks = sorted(chunks, key=lambda c: c[0])
    clock = SampleClock(sfreq)
    for f, stamp, _ in chunks:
        clock.add(f, stamp)
    at = np.array([clock.sample_at(t) for t in onsets], int)
    bad = np.asarray(bad, bool)
    pre = Preprocessing()
    before = pre.samples_before(sfreq) + int(SETTLE_S * sfreq)
    after = pre.samples_after(sfreq) + int(SETTLE_S * sfreq)
    info = mne.create_info(list(ch_names), sfreq, "eeg")
    parts, keep, placed, offset = [], np.zeros(len(at), bool), np.zeros(len(at), int), 0
    for first, data, arrived in _contiguous_parts(chunks, len(ch_names), int(MAX_FILLED_GAP_S * sfreq)):
        n = int(data.shape[1] // sfreq * sfreq)  # whole seconds, as write_bdf's one-second data records need
        if not n:
            continue
        local = at - first
        here = np.array([before <= a < n - after and arrived[a - before:a + after].all() for a in local], bool)
        keep |= here
        placed[here] = local[here] + offset
        parts.append(mne.io.RawArray(data[:, :n], info, verbose=False))
        offset += n
    if not parts:
        raise RecordingError(f"no whole second of EEG in it ({sum(d.shape[1] for _, _, d in chunks)} samples)")
    raw = mne.concatenate_raws(parts, verbose=False) if len(parts) > 1 else parts[0]
    raw.set_annotations(raw.annotations + mne.Annotations(placed[keep] / sfreq, 0.0,
                                                          ["error" if b else "correct" for b in bad[keep]]))
    return with_montage(raw), int((~keep).sum())


def _contiguous_parts(chunks, n_channels: int, max_gap: int):
    """Chunks sorted by first sample -> (first sample, channels x samples, arrived) of each run
    of them no more than max_gap samples apart, zeros where samples never came."""
    runs = []
    for chunk in chunks:
        first, _, d = chunk
        if not runs or first - runs[-1][1] > max_gap:
            runs.append([[], first])
        runs[-1][0].append(chunk)
        runs[-1][1] = max(runs[-1][1], first + d.shape[1])
    for run, end in runs:
        start = run[0][0]
        data, arrived = np.zeros((n_channels, end - start)), np.zeros(end - start, bool)
        for f, _, d in run:
            data[:, f - start:f - start + d.shape[1]] = d
            arrived[f - start:f - start + d.shape[1]] = True
        yield start, data, arrived
