#!/usr/bin/env python3
"""Stream a recording on Lab Streaming Layer in real time, as an amplifier would.

    python scripts/lsl_stream.py data/S2/S2_session00.bdf --name BCI-EEG --loop

The outlet carries the channel labels, type EEG and unit microvolts as XDF metadata, so
`launch.py --feedback eeg --eeg-lsl BCI-EEG` (or any LSL client) reads it as a live amplifier:
a way to check the LSL path of a lab set-up before the amplifier is plugged in.
"""
import argparse
import math
import sys
import time

from workspace import reenter

reenter(__file__)


def main(argv=None) -> int:
    import numpy as np
    import pylsl
    from bci_eeg.lsl import stream_info
    from bci_eeg.recordings import RecordingError, read_recording
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", help="BDF/EDF/FIF file")
    p.add_argument("--name", default="BCI-EEG", help="LSL stream name")
    p.add_argument("--chunk", type=int, default=32, help="samples per push")
    p.add_argument("--loop", action="store_true", help="start over at the end (default: stop)")
    args = p.parse_args(argv)
    try:
        raw = read_recording(args.recording)
    except RecordingError as err:
        print(f"lsl_stream: {err}", file=sys.stderr)
        return 2
    data = (raw.get_data(picks="eeg") * 1e6).astype(np.float32).T  # samples x channels, microvolts
    sfreq = raw.info["sfreq"]
    outlet = pylsl.StreamOutlet(stream_info(args.name, raw.ch_names, sfreq), chunk_size=args.chunk)
    print(f"streaming {args.name!r}: {data.shape[1]} channels at {sfreq:g} Hz, {len(data) / sfreq:.1f} s"
          f"{' in a loop' if args.loop else ''}", flush=True)
    start, sent = pylsl.local_clock(), 0
    total = math.inf if args.loop else len(data)  # samples to send
    try:
        while sent < total:
            due = min(int((pylsl.local_clock() - start) * sfreq), total)
            while due - sent >= args.chunk or sent < due == total:  # whole chunks, then the file's tail
                end = min(sent + args.chunk, total)
                # stamped when taken, as an amplifier with its own clock does: a late push is not late data
                outlet.push_chunk(data[np.arange(sent, end) % len(data)], timestamp=start + (end - 1) / sfreq)
                sent = end
            time.sleep(args.chunk / sfreq / 2)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
