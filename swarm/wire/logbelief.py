"""The one check of a log-belief, shared by the codecs and the fusion (swarm.fusion)."""

from __future__ import annotations

import numpy as np


def check_log_belief(log_b: np.ndarray, what: str = "log belief") -> np.ndarray:
    """A (N_e,) float array with no NaN or +inf and at least one finite entry (−inf, probability
    zero, allowed); returns it as a float64 array, raises ValueError naming ``what``."""
    a = np.asarray(log_b, dtype=float)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{what}: expected a non-empty (N_e,) array, got shape {a.shape}")
    if np.isnan(a).any():
        raise ValueError(f"{what}: contains NaN")
    if np.isposinf(a).any():
        raise ValueError(f"{what}: contains +inf")
    if not np.isfinite(a).any():
        raise ValueError(f"{what}: every cell is -inf (zero probability everywhere)")
    return a
