"""What counts as an electrode off, and how many of them an epoch may have interpolated.

Plain numbers, apart from preprocessing.BadChannels that applies them, so that the launcher
can take the default without importing MNE."""

FLAT_V = 0.05e-6        # a channel whose window varies less than this is disconnected
SATURATED_V = 500e-6    # ... or more than this, saturated / railing
INTERPOLATE_BADS = 0.1  # at most this fraction of the channels is interpolated: a few off
                        # electrodes among many; more would leave the model looking at a smooth guess
