"""Per-run values of a batch: a float shared by every run, or an (N,) array, one per run."""
import numpy as np


def take(value, idx):
    """The values of the runs idx: an array indexed, a shared float kept."""
    return value[idx] if np.ndim(value) else value


def per_run(value, n):
    """value as an (n,) float array (a read-only broadcast view of a shared float)."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n,))
