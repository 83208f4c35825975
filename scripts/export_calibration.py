#!/usr/bin/env python3
"""Turn calibration runs into recordings for train_eeg.py: one BDF per run.

    python scripts/launch.py --calibrate --eeg-lsl BioSemi --gui --labels 30 --human-pace 2 --run-id cal00
    python scripts/export_calibration.py runs/cal00 runs/cal01 --out data/me
    python scripts/train_eeg.py data/me --out models/me.pt

Each run's MCAP holds the EEG as it arrived (eeg/raw) and every action shown to the subject
(query: its on-screen onset, state and action). The BDF gets the EEG in microvolts and, at
each onset, "correct" or "error" by the task's ground truth (shortest paths), as the
simulated sessions of collect_offline.py do. Any run with EEG will do (an online
--feedback eeg run too); actions whose onset was not seen on screen or in the arm's
published pose, or whose epoch touches samples that never arrived, are left out. Where the
EEG stopped for more than 10 s (the amplifier off between blocks), the BDF skips the gap
and marks the join as MNE does ("BAD boundary", "EDGE boundary"), its filters restarting there.
"""
import argparse
import pathlib
import sys

from workspace import HelpFormatter, add_overwrite, output_folder, reenter, refuse_to_overwrite

reenter(__file__)


def bdf_path(run: pathlib.Path, out: pathlib.Path) -> pathlib.Path:
    """Where a run's recording goes: named after its run directory."""
    return out / f"{run.name}.bdf"


def export(run: pathlib.Path, out: pathlib.Path) -> str:
    import numpy as np
    from bci_eeg.events import EVENT_ID
    from bci_eeg.recordings import RecordingError, joins, recording_from_log, write_bdf
    from bci_learning.run_summary import load_run, run_config
    from bci_sim.node_utils import seconds
    from bci_sim.tasks import run_env
    layout = None  # the first chunk's (channel names, rate): every chunk after it must have the same

    def block(chunk):  # an array as each chunk is read: its list of floats would take 32 bytes a sample
        nonlocal layout
        names = tuple(chunk.ch_names)
        if layout is None:
            layout = names, chunk.sfreq
        elif layout != (names, chunk.sfreq):
            raise ValueError(f"{run}: the EEG changed {layout_change(*layout, names, chunk.sfreq)} at sample "
                             f"{chunk.first_sample}; a BDF holds one layout")
        return chunk.first_sample, seconds(chunk.header.stamp), np.asarray(chunk.data, np.float32).reshape(
            len(names), -1)

    log = load_run(run, topics=("eeg/raw", "query"), convert={"eeg/raw": block})
    blocks = [b for _, b in log.topics.get("eeg/raw", [])]
    if not blocks:
        raise ValueError(f"{run}: no EEG in the log (a run with --calibrate or --feedback eeg has it)")
    ch_names, sfreq = list(layout[0]), float(layout[1])
    queries = [q for _, q in log.topics.get("query", []) if q.onset_source in ("screen", "joint_states", "pose")]
    unseen = len(log.topics.get("query", [])) - len(queries)
    sim = run_config(log).get("sim", {})
    if "task" not in sim:
        raise ValueError(f"{run}: no run configuration in the log, so no task to judge the actions by")
    good = run_env(sim).table.optimal
    bad = [not good[q.state_id, q.action] for q in queries]
    try:
        raw, left_out = recording_from_log(blocks, ch_names, sfreq, [seconds(q.onset) for q in queries], bad)
    except RecordingError as err:
        raise ValueError(f"{run}: {err}") from None
    judged = [a["description"] for a in raw.annotations if a["description"] in EVENT_ID]
    if not judged:
        raise ValueError(f"{run}: none of its {len(queries) + unseen} actions has a whole epoch in the EEG")
    path = write_bdf(raw, bdf_path(run, out))
    cut = len(joins(raw))
    return (f"{path}: {raw.n_times / sfreq:.1f} s{f' in {cut + 1} parts' if cut else ''}, {len(judged)} actions "
            f"({judged.count('error')} bad); left out: {left_out} (epoch not all there), {unseen} (onset not seen)")


def layout_change(names, sfreq, new_names, new_sfreq) -> str:
    if new_sfreq != sfreq:
        return f"its rate from {sfreq:g} to {new_sfreq:g} Hz"
    came, went = [n for n in new_names if n not in names], [n for n in names if n not in new_names]
    if not came and not went:
        return "the order of its channels"
    return f"its channels from {len(names)} to {len(new_names)} (new: {came or 'none'}, gone: {went or 'none'})"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("runs", nargs="+", metavar="RUN", help="run directories")
    p.add_argument("--out", required=True, help="folder for the BDF files")
    add_overwrite(p)
    args = p.parse_args(argv)
    out = output_folder(p, "--out", args.out)
    runs = [pathlib.Path(run).resolve() for run in args.runs]
    refuse_to_overwrite(p, args, [bdf_path(run, out) for run in runs])
    for run in runs:
        try:
            print(export(run, out), flush=True)
        except (ValueError, FileNotFoundError) as err:
            print(f"export_calibration.py: error: {err}", file=sys.stderr)
            return 2
        except OSError as err:  # a full disk
            print(f"export_calibration.py: error: {err}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
