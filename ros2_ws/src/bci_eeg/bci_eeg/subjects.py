"""The simulated subjects (simulated_eeg.py draws their EEG). Apart from it, with no MNE or
SciPy import: the launcher checks a --subject against SUBJECTS before any node starts."""
from dataclasses import dataclass


@dataclass(frozen=True)
class Subject:
    name: str = "sim"
    seed: int = 0
    errp_uv: float = 6.0            # peak of the error positivity at FCz, microvolts
    evoked_fraction: float = 0.8    # share of bad actions that evoke an ErrP at all (attention lapses)
    amplitude_sd: float = 0.5       # trial-to-trial amplitude variability (s.d. of its log)
    latency_ms: float = 0.0         # the subject's shift of every ErrP component
    jitter_ms: float = 30.0         # per-trial latency jitter (s.d.)
    background_uv: float = 15.0     # RMS of the 1/f background at a channel
    alpha_uv: float = 5.0           # posterior alpha amplitude
    sensor_uv: float = 3.0          # white sensor noise
    n_sources: int = 64             # smooth background sources (as many as channels: no spatial filter
                                    # cancels them all)


# Presets from easy to hopeless; their decoders' accuracies are measured by `experiment.py subjects`
# (docs/RESULTS.md) against the paper's 0.51-0.73.
SUBJECTS = {s.name: s for s in (
    Subject("S1", seed=101, errp_uv=12.0, jitter_ms=20.0),
    Subject("S2", seed=102, errp_uv=9.0, jitter_ms=25.0),
    Subject("S3", seed=103, errp_uv=7.0, jitter_ms=30.0, latency_ms=20.0),
    Subject("S4", seed=104, errp_uv=5.0, jitter_ms=35.0),
    Subject("S5", seed=105, errp_uv=3.0, jitter_ms=40.0),
    Subject("S6", seed=106, errp_uv=1.5, jitter_ms=50.0, latency_ms=-20.0),
)}
