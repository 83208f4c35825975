"""Recordings as a lab's acquisition software writes them, for the tests that read them."""
import pathlib

import edfio
import numpy as np


def bdf_with_triggers(raw, path, codes: dict) -> pathlib.Path:
    """What BioSemi's ActiView writes: the EEG and a Status channel whose lower 16 bits hold each
    onset's trigger code (here `codes[description]`, for 20 samples) and whose bit 20 is the
    system's (CMS in range), with no annotations."""
    sfreq = raw.info["sfreq"]
    status = np.full(raw.n_times, 2.0 ** 20)
    for a in raw.annotations:
        start = int(round(a["onset"] * sfreq))
        status[start:start + 20] += codes[a["description"]]
    data = raw.get_data() * 1e6
    limit = float(np.ceil(np.abs(data).max() * 1.1 + 1))
    signals = [edfio.BdfSignal(row, sfreq, label=name, physical_dimension="uV", physical_range=(-limit, limit))
               for name, row in zip(raw.ch_names, data)]
    signals.append(edfio.BdfSignal(status, sfreq, label="Status", physical_dimension="Boolean",
                                   physical_range=(-2 ** 23, 2 ** 23 - 1), digital_range=(-2 ** 23, 2 ** 23 - 1)))
    edfio.Bdf(signals, data_record_duration=1.0).write(path)
    return path
