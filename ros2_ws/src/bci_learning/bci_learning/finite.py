"""The first check of each hyperparameter dataclass's validate(): a NaN or an infinity passes
every range check (nan <= 0 is False), and a run given one stalls rather than stops."""
from dataclasses import fields
import math


def require_finite(config) -> None:
    values = {f.name: getattr(config, f.name) for f in fields(config)}
    bad = [f"{name} {value}" for name, value in values.items() if isinstance(value, float) and not math.isfinite(value)]
    if bad:
        raise ValueError(f"{', '.join(bad)}: must be finite")
