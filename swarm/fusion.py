"""Belief fusion: the product of experts over the robots' local beliefs, kept in log space."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType

import numpy as np


def _check_log_belief(log_b: np.ndarray, what: str = "log belief") -> np.ndarray:
    """A (N_e,) float array with no NaN or +inf and at least one finite entry."""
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


def _logsumexp(a: np.ndarray) -> float:
    peak = a.max()
    return float(peak + np.log(np.sum(np.exp(a - peak))))


def normalize_log(log_b: np.ndarray) -> np.ndarray:
    """Shift a log belief (N_e,) so its probabilities sum to 1; −inf cells stay −inf.

    Raises ValueError when every cell is −inf, or on NaN / +inf.
    """
    a = _check_log_belief(log_b)
    return a - _logsumexp(a)


def fuse(log_beliefs: Sequence[np.ndarray]) -> np.ndarray:
    """Product of experts (paper eq. 8), b_k(i) ∝ Π_m b_k^m(i), as a normalized sum of log beliefs.

    log_beliefs: M arrays (N_e,), each a log belief (normalized or not). They are summed one by
    one in the given order, so every robot that fuses the same beliefs in the same order gets a
    bit-identical result. Returns the normalized (N_e,) log belief.

    Raises ValueError when there is nothing to fuse, the shapes differ, or no cell keeps a
    non-zero probability in every belief (the experts have vetoed every cell).
    """
    if len(log_beliefs) == 0:
        raise ValueError("fuse: no beliefs to fuse")
    arrays = [_check_log_belief(b, f"belief {k}") for k, b in enumerate(log_beliefs)]
    total = arrays[0].copy()
    for k, b in enumerate(arrays[1:], start=1):
        if b.shape != total.shape:
            raise ValueError(f"fuse: belief {k} has shape {b.shape}, belief 0 has {total.shape}")
        total += b
    if not np.isfinite(total).any():
        raise ValueError("fuse: the beliefs share no cell of non-zero probability")
    return normalize_log(total)


def probabilities(log_b: np.ndarray) -> np.ndarray:
    """The (N_e,) probabilities of a log belief; sums to 1, exact zeros where log b = −inf."""
    return np.exp(normalize_log(log_b))


def entropy_nats(log_b: np.ndarray) -> float:
    """Shannon entropy −Σ b log b in nats; zero-probability cells contribute 0."""
    n = normalize_log(log_b)
    b = np.exp(n)
    keep = b > 0.0
    return float(max(0.0, -np.sum(b[keep] * n[keep])))


def map_index(log_b: np.ndarray) -> int:
    """Index of the maximum a-posteriori cell; ties go to the lowest index."""
    return int(np.argmax(_check_log_belief(log_b)))


FusionRule = Callable[[Sequence[np.ndarray]], np.ndarray]
"""A fusion rule: M log beliefs (N_e,) in a fixed order -> one normalized (N_e,) log belief."""

FUSION_RULES: Mapping[str, FusionRule] = MappingProxyType({"product-of-experts": fuse})
