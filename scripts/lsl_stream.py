#!/usr/bin/env python3
"""Stream a recording on Lab Streaming Layer in real time, as an amplifier would.

    python scripts/lsl_stream.py data/S2/S2_session00.bdf --name BCI-EEG --loop

The outlet carries the channel labels, type EEG and unit microvolts as XDF metadata, so
`launch.py --feedback eeg --eeg-lsl BCI-EEG` (or any LSL client) reads it as a live amplifier:
a way to check the LSL path of a lab set-up before the amplifier is plugged in. Where the
signal jumps (parts of a recording joined, the loop starting over) the stream goes silent for
half a second, as an amplifier switched off and on: a client sees a gap there, and eeg_decoder
restarts its band-pass.
"""
import argparse
import bisect
import math
import sys
import time

from workspace import HelpFormatter, reenter

reenter(__file__)


def main(argv=None) -> int:
    import numpy as np
    import pylsl
    from bci_eeg.lsl import stream_info
    from bci_eeg.recordings import RecordingError, joins, part_end, read_recording
    from bci_eeg.sample_clock import GAP_TOLERANCE_S
    pause_s = 2 * GAP_TOLERANCE_S  # a jump in the stamps this long is a gap to any client of ours
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("recording", help="BDF/EDF/FIF file")
    p.add_argument("--name", default="BCI-EEG", help="LSL stream name")
    p.add_argument("--chunk", type=int, default=32, help="samples per push")
    p.add_argument("--loop", action="store_true", help="start over at the end (default: stop)")
    args = p.parse_args(argv)
    if args.chunk < 1:
        p.error(f"--chunk {args.chunk}: must be >= 1")  # 0 would push nothing, forever
    try:
        raw = read_recording(args.recording)
    except RecordingError as err:
        print(f"lsl_stream.py: error: {err}", file=sys.stderr)
        return 2
    data = (raw.get_data(picks="eeg") * 1e6).astype(np.float32).T  # samples x channels, microvolts
    sfreq, n, parts = raw.info["sfreq"], len(data), joins(raw)
    outlet = pylsl.StreamOutlet(stream_info(args.name, raw.ch_names, sfreq), chunk_size=args.chunk)
    print(f"streaming {args.name!r}: {data.shape[1]} channels at {sfreq:g} Hz, {n / sfreq:.1f} s"
          f"{f' in {len(parts) + 1} parts' if parts else ''}{' in a loop' if args.loop else ''}", flush=True)

    def taken_s(k: int) -> float:
        """When the k-th sample sent (counted over the loops) is taken, from the start."""
        lap, i = divmod(k, n)
        return (k + pause_s * sfreq * (lap * (len(parts) + 1) + bisect.bisect_right(parts, i))) / sfreq

    def next_jump(k: int) -> int:
        lap, i = divmod(k, n)
        return lap * n + part_end(parts, i, n)

    start, sent = pylsl.local_clock(), 0
    total = math.inf if args.loop else n  # samples to send
    try:
        while sent < total:
            end = min(sent + args.chunk, next_jump(sent), total)  # a chunk never spans a jump
            if start + taken_s(end - 1) <= pylsl.local_clock():
                # stamped when taken, as an amplifier with its own clock does: a late push is not late data
                outlet.push_chunk(data[np.arange(sent, end) % n], timestamp=start + taken_s(end - 1))
                sent = end
            else:
                time.sleep(args.chunk / sfreq / 2)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
