"""Delta beliefs (docs/protocol.md §4.1): a log-belief sent as what changed since a reference
belief of the same sender that every receiver holds, within the same KL bound as logkl-zstd.

A delta is an offset c, a finest step s0 and one integer level q_i per candidate cell: the
receiver rebuilds ``l_i = (r_i + c) + q_i · step_i`` from its copy of the reference r. The step of
a cell grows with the reference's depth below its peak — doubling every 2·ln 2 nats, the e^(d/2)
of logkl-zstd, up to 1 nat — so it is a function of the reference alone, which sender and
receivers hold bit for bit; the sender picks the coarsest s0 of logkl's ladder whose rebuilt
belief is within KL_TARGET of the original. The step is a power of two times s0 (``ldexp``) and
the rebuild is one float64 addition and one multiply-add per cell, so every receiver computes the
same numbers as the sender's own fused copy.

A belief whose zero cells differ from the reference's (a veto came or went) is not sent as a
delta (``make_delta`` returns None): the sender sends it whole."""

from __future__ import annotations

import math

import numpy as np

from swarm.wire.codecs import KL_LADDER, KL_TARGET, KL_ZSTD_LEVEL, _compressor, _kl_nats, _zstd_exact
from swarm.wire.errors import ProtocolError
from swarm.wire.fields import check_float
from swarm.wire.messages import BeliefDelta

DELTA_DOUBLING_NATS = 2.0 * math.log(2.0)  # the step doubles every this many nats below the peak
DELTA_DEPTH_CAP_NATS = 64.0  # deeper reference cells take the step of this depth (then capped)
DELTA_STEP_CAP_NATS = 1.0  # no cell is off by more than half a nat
DELTA_MAX_LEVEL = 1 << 22  # |q| a decoder accepts (zigzagged: below 2^23)


def delta_steps(ref: np.ndarray, step0: float) -> np.ndarray:
    """The step (nats) of each finite cell of the reference ``ref``: s0 · 2^⌊d/(2 ln 2)⌋, d its
    depth below the reference's peak (capped at DELTA_DEPTH_CAP_NATS), at most DELTA_STEP_CAP_NATS."""
    finite = ref[np.isfinite(ref)]
    depth = np.minimum(finite.max() - finite, DELTA_DEPTH_CAP_NATS)
    exponent = np.floor(depth / DELTA_DOUBLING_NATS).astype(np.int64)
    return np.minimum(np.ldexp(step0, exponent), DELTA_STEP_CAP_NATS)


def apply_delta(ref: np.ndarray, delta: BeliefDelta) -> np.ndarray:
    """The belief a delta rebuilds from ``ref`` (the reference as every holder decoded it).

    Raises ValueError when they do not fit: another number of cells, a level on a cell the
    reference gives probability zero, or a rebuilt value that is not finite."""
    ref = np.asarray(ref, dtype=np.float64)
    levels = np.asarray(delta.levels)
    if ref.shape != levels.shape:
        raise ValueError(f"delta of {levels.size} cells against a reference of {ref.size}")
    finite = np.isfinite(ref)
    if np.any(levels[~finite] != 0):
        raise ValueError("delta gives levels to cells the reference gives probability zero")
    out = np.full(ref.size, -np.inf)
    out[finite] = (ref[finite] + delta.offset) + levels[finite].astype(np.float64) * delta_steps(ref, delta.step0)
    if not np.all(np.isfinite(out[finite])):
        raise ValueError("delta rebuilds non-finite values")
    return out


def make_delta(log_b: np.ndarray, ref: np.ndarray) -> tuple[BeliefDelta, np.ndarray] | None:
    """(the delta of ``log_b`` against ``ref``, the belief it rebuilds) with the coarsest ladder
    step whose rebuilt belief is within KL_TARGET of ``log_b``; None when the belief cannot be sent
    as a delta (its zero cells differ from the reference's, a level beyond DELTA_MAX_LEVEL, or
    no step of the ladder meets the target)."""
    log_b = np.asarray(log_b, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    finite = np.isfinite(ref)
    if log_b.shape != ref.shape or not np.array_equal(finite, np.isfinite(log_b)) or not finite.any():
        return None
    peak = int(np.argmax(np.where(finite, log_b, -np.inf)))
    offset = float(log_b[peak] - ref[peak])
    change = log_b[finite] - (ref[finite] + offset)
    if not np.all(np.isfinite(change)):
        return None

    def attempt(j: int) -> tuple[BeliefDelta, np.ndarray] | None:
        step0 = 2.0 ** (-j / 8)
        q = np.rint(change / delta_steps(ref, step0))
        if np.abs(q).max() >= DELTA_MAX_LEVEL:
            return None
        levels = np.zeros(ref.size, dtype=np.int64)
        levels[finite] = q.astype(np.int64)
        delta = BeliefDelta(offset, step0, levels)
        return delta, apply_delta(ref, delta)

    lo, hi = KL_LADDER
    best = None
    with np.errstate(under="ignore"):
        while lo <= hi:  # the smallest j (coarsest step) that meets the target
            mid = (lo + hi) // 2
            trial = attempt(mid)
            kl = math.inf if trial is None else _kl_nats(log_b, trial[1])
            if trial is not None and kl <= KL_TARGET:
                hi, best = mid - 1, (BeliefDelta(offset, trial[0].step0, trial[0].levels, kl), trial[1])
            else:
                lo = mid + 1
    return best


# ------------------------------------------------------------------------------------ the wire
def encode_delta(delta: BeliefDelta, free: np.ndarray) -> dict:
    """The wire fields of a delta (after ``ref``): ``offset``, ``step0``, ``width`` and ``data``, the
    levels over the full grid of ``free`` (ny, nx) — 0 off the candidates — each minus its left
    neighbour (0 left of the grid), zigzagged, as byte planes of ``width`` bytes, in one zstd frame (level 19)."""
    full = np.zeros(free.size, dtype=np.int64)
    full[free.reshape(-1)] = delta.levels
    e = np.diff(full.reshape(free.shape), axis=1, prepend=0).reshape(-1)  # along each row
    z = ((e << 1) ^ (e >> 63)).astype(np.uint64)
    width = 2 if int(z.max()) < 1 << 16 else 4
    planes = np.ascontiguousarray(z.astype(f"<u{width}").view(np.uint8).reshape(-1, width).T).tobytes()
    data = _compressor(KL_ZSTD_LEVEL).compress(planes)
    return {"offset": float(delta.offset), "step0": float(delta.step0), "width": width, "data": data}


def decode_delta(d: dict, free: np.ndarray, key: str, sender: object) -> BeliefDelta:
    """The delta in a belief map's ``offset``, ``step0``, ``width``, ``data`` (ProtocolError if bad)."""

    def bad(problem: str) -> ProtocolError:
        return ProtocolError(key, sender, problem)

    offset, step0 = check_float(d, "offset", key, sender), check_float(d, "step0", key, sender)
    if not 2.0 ** (-KL_LADDER[1] / 8) <= step0 <= DELTA_STEP_CAP_NATS:
        raise bad(f"delta step0 {step0} outside [2^-30, {DELTA_STEP_CAP_NATS}] nats")
    width, data = d.get("width"), d.get("data")
    if type(width) is not int or width not in (2, 4):
        raise bad(f"delta width must be 2 or 4, got {width!r}")
    if not isinstance(data, bytes):
        raise bad("delta data must be bytes")
    n = free.size
    raw = _zstd_exact(data, width * n, bad)
    z = np.frombuffer(raw, dtype=np.uint8).reshape(width, n).T.copy().view(f"<u{width}").reshape(-1).astype(np.int64)
    levels = np.cumsum(((z >> 1) ^ -(z & 1)).reshape(free.shape), axis=1).reshape(-1)
    if np.any(np.abs(levels) >= DELTA_MAX_LEVEL):
        raise bad("delta level beyond ±2^22")
    flat = free.reshape(-1)
    if np.any(levels[~flat] != 0):
        raise bad("delta gives levels to cells that are not candidates")
    return BeliefDelta(offset, step0, levels[flat])
