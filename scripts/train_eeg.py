#!/usr/bin/env python3
"""Train the ErrP decoder offline from calibration recordings (Algorithm 1, first step).

    python scripts/train_eeg.py data/S2 --out models/S2.pt

Reads every BDF/EDF/FIF/BrainVision file given (or in the folders given) with MNE, and every
XDF file LabRecorder wrote beside eeg_source's query markers (an --eeg-lsl run), filters
1-30 Hz, epochs 0..0.8 s after each action onset with baseline -0.2..0 s, takes them at
128 Hz (any rate of 128 Hz or more), interpolates flat or saturated channels as the online
decoder does, reports 5-fold cross-validated accuracy, balanced accuracy and ROC AUC of
EEGNet and of the xDAWN + tangent space + logistic regression baseline on the same splits,
then trains the chosen classifier (--classifier, EEGNet by default) on all epochs and saves it with its
preprocessing and channel list (--json: the report).

The onsets are the recordings' "correct" / "error" annotations (what collect_offline.py and
export_calibration.py write); a lab's own acquisition marks them with its codes instead:

    python scripts/train_eeg.py lab/*.bdf --event correct=1 --event error=2 --out models/P01.pt
    python scripts/train_eeg.py lab/*.vhdr --event "correct=Stimulus/S  1" --event "error=Stimulus/S  2" ...

(digits: trigger values on the stim channel, BioSemi's system bits masked off; else an
annotation's text; a recording without them names the codes it has).
"""
import argparse
import json
import pathlib
import sys

from workspace import HelpFormatter, add_overwrite, given, output_folder, reenter, refuse_to_overwrite

reenter(__file__)


SUFFIXES = (".bdf", ".edf", ".fif", ".vhdr", ".xdf")


def recordings(paths) -> list:
    files = []
    for p in map(pathlib.Path, paths):
        files += sorted(f for f in p.iterdir() if f.suffix.lower() in SUFFIXES) if p.is_dir() else [p]
    return files


def main(argv=None) -> int:
    from bci_eeg.decoder import CLASSIFIERS, better_classifier, calibrate, check_calibration
    from bci_eeg.eegnet import EEGNetConfig
    from bci_eeg.preprocessing import REFERENCES, Preprocessing
    from bci_eeg.events import parse_events
    from bci_eeg.recordings import RecordingError, read_recording
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("inputs", nargs="+", help="recordings, or folders of them")
    p.add_argument("--out", required=True, help="model file to write (.pt)")
    p.add_argument("--classifier", default="eegnet", choices=CLASSIFIERS, help="the model the decoder runs")
    p.add_argument("--folds", type=int, default=5, help="cross-validation folds (0: none)")
    p.add_argument("--epochs", type=int, default=EEGNetConfig.epochs, help="EEGNet training epochs at most")
    p.add_argument("--seed", type=int, default=0, help="seed of the folds and of the model's initial weights")
    p.add_argument("--channels", default="", metavar="NAME[,NAME...]",
                   help="train on these channels only (by name); the decoder then takes them from a stream "
                        "that has more, in any order")
    p.add_argument("--eeg-unit", default="", help="the EEG unit of XDF streams whose metadata gives none (microvolts)")
    p.add_argument("--reference", default="none", choices=REFERENCES,
                   help="re-reference the EEG to the channels' average (a BioSemi recording is reference-free; "
                        "default: as recorded, as the paper); the decoder does the same online")
    p.add_argument("--event", action="append", default=[], metavar="LABEL=CODE",
                   help="correct=CODE or error=CODE, repeated: the lab's codes of the action onsets, a trigger "
                        "value on the stim channel or an annotation's text (default: the files' 'correct' and "
                        "'error' annotations)")
    p.add_argument("--json", action="store_true", help="print the figures (epochs, channels, cross-validation) as JSON")
    add_overwrite(p)
    args = p.parse_args(argv)
    if pathlib.Path(args.out).is_dir():
        p.error(f"--out {args.out}: a folder; give the model file's name ({pathlib.Path(args.out) / 'model.pt'})")
    output_folder(p, "--out", pathlib.Path(args.out).parent)  # before the training, not after it
    if args.classifier == "xdawn" and "epochs" in given(p, args):
        p.error("--epochs: not used with --classifier xdawn (it has no training epochs)")
    try:  # before the recordings are read
        check_calibration(args.classifier, EEGNetConfig(epochs=args.epochs), args.folds)
    except ValueError as err:
        p.error(f"--{err}")
    try:
        events = parse_events(args.event) if args.event else None
    except ValueError as err:
        p.error(str(err))
    files = recordings(args.inputs)
    if not files:
        print("train_eeg.py: error: no BDF/EDF/FIF/BrainVision/XDF recordings in " + ", ".join(args.inputs),
              file=sys.stderr)
        return 2
    if args.eeg_unit and not any(f.suffix.lower() == ".xdf" for f in files):
        p.error("--eeg-unit: not used: it names the unit of XDF streams, and none of the recordings is XDF")
    refuse_to_overwrite(p, args, [args.out])  # after the other usage errors, before the recordings are read
    try:
        raws = [read_recording(f, args.eeg_unit, events) for f in files]
    except RecordingError as err:
        print(f"train_eeg.py: error: {err}; no model written", file=sys.stderr)
        return 2
    if args.channels:
        channels = args.channels.split(",")
        for f, raw in zip(files, raws):
            missing = [c for c in channels if c not in raw.ch_names]
            if missing:
                print(f"train_eeg.py: error: {f} has no channel {', '.join(missing)}; no model written", file=sys.stderr)
                return 2
            raw.pick(channels)
    try:
        decoder = calibrate(raws, args.classifier, EEGNetConfig(epochs=args.epochs), args.folds, args.seed,
                            Preprocessing(reference=args.reference))
    except ValueError as err:
        print(f"train_eeg.py: error: {err}; no model written", file=sys.stderr)
        return 2
    decoder.metrics["recordings"] = [str(f) for f in files]
    try:
        path = decoder.save(args.out)
    except OSError as err:
        print(f"train_eeg.py: error: {err}; no model written", file=sys.stderr)
        return 1
    m = decoder.metrics
    if args.json:
        print(json.dumps(m, indent=2))
    else:
        print(f"{m['epochs']} epochs ({m['errors']} after bad actions) from {len(files)} "
              f"recording{'s' * (len(files) != 1)}")
        bad = m["bad_channels"]
        if bad.get("interpolated") or bad.get("refused_epochs"):
            print(f"  flat or saturated channels interpolated (epochs): {bad['interpolated']}; epochs left out with "
                  f"too many: {bad['refused_epochs']}")
        for name, s in m.get("cv", {}).items():
            print(f"  {name:12s} accuracy {s['accuracy']:.3f}  balanced {s['balanced_accuracy']:.3f}  "
                  f"AUC {s['roc_auc']:.3f}  ({s['train_s_per_fold']:.1f} s per fold)")
        if "cv" in m:
            best = better_classifier(m["cv"])
            print(f"  better on these splits: {best}" + (
                "" if best == args.classifier else f" (this model is {args.classifier}: --classifier {best} trains that one)"))
        print(f"{args.classifier} trained on all epochs in {m['train_s']:.1f} s -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
