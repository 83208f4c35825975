#!/usr/bin/env python3
"""Record offline calibration sessions (paper: 20 one-minute sessions watching a random policy).

    python scripts/collect_offline.py --subject S2 --sessions 20 --out data/S2

Each session is one BDF file (64 channels, 2048 Hz unless --sfreq, microvolts) whose annotations mark every
action onset "correct" or "error" by the ground truth (shortest paths). The source is a
simulated subject (bci_eeg.simulated_eeg.SUBJECTS); with a real amplifier, record the same
annotations with the lab's acquisition software and train on those files instead.
"""
import argparse
import pathlib
import sys

from workspace import HelpFormatter, add_overwrite, finite_float, output_folder, reenter, refuse_to_overwrite

reenter(__file__)


def main(argv=None) -> int:
    from bci_eeg.recordings import simulate_session, write_bdf
    from bci_eeg.preprocessing import Preprocessing
    from bci_eeg.simulated_eeg import SFREQ
    from bci_eeg.subjects import SUBJECTS
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--subject", default="S2", choices=sorted(SUBJECTS), help="the simulated subject who watches")
    p.add_argument("--sessions", type=int, default=20, help="calibration sessions, one BDF file each")
    p.add_argument("--duration", type=finite_float, default=60.0, help="seconds per session")
    p.add_argument("--period", type=finite_float, default=2.0, help="seconds between actions")
    p.add_argument("--task", default="reaching", help="the task whose random actions the subject watches")
    p.add_argument("--sfreq", type=finite_float, default=SFREQ,
                   help="sampling rate in Hz (BioSemi's 2048; 1000, 500 or 250 as other amplifiers record)")
    p.add_argument("--out", default=None, help="folder for the BDF files (default: data/<subject>)")
    add_overwrite(p)
    args = p.parse_args(argv)
    if args.sessions < 1 or args.period < 1.0 or args.duration < args.period + 2:
        p.error("need >= 1 session, >= 1 s between actions (an epoch spans 1 s), sessions longer than that")
    if args.sfreq < Preprocessing.target_sfreq:
        p.error(f"--sfreq {args.sfreq:g}: the decoder needs {Preprocessing.target_sfreq:g} Hz or more")
    out = output_folder(p, "--out", args.out or pathlib.Path("data", args.subject))
    paths = [out / f"{args.subject}_session{session:02d}.bdf" for session in range(args.sessions)]
    refuse_to_overwrite(p, args, paths)
    subject = SUBJECTS[args.subject]
    for session, path in enumerate(paths):
        raw = simulate_session(subject, session, args.duration, args.period, args.task, sfreq=args.sfreq)
        try:
            write_bdf(raw, path)
        except OSError as err:
            print(f"collect_offline.py: error: {err} (the sessions before it are written)", file=sys.stderr)
            return 1
        errors = sum(a["description"] == "error" for a in raw.annotations)
        print(f"{path}: {len(raw.annotations)} actions ({errors} bad)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
