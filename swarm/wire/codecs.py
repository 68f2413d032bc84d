"""The belief codecs (docs/protocol.md §4): a flat log-belief (−inf allowed) to the ``enc``,
``lmin``, ``lmax``, ``data`` (and, for logkl-zstd, ``step0``, ``width``) fields of a belief
message, and back.

logkl-zstd's step search and the zstd compressors are kept per thread (``_KL_MEMO``,
``_ZSTD``): a robot quantizes its belief to fuse the peers' version of it, then the wire
encodes the same values, and a level-19 context is costly to set up."""

from __future__ import annotations

import hashlib
import math
import threading
from collections.abc import Callable

import numpy as np
import zstandard

from swarm.wire.errors import ProtocolError
from swarm.wire.fields import check_float
from swarm.wire.logbelief import check_log_belief

BELIEF_CODECS = ("logkl-zstd", "logu16-zstd", "logu8-clip", "raw-f32")
DEFAULT_BELIEF_CODEC = "logkl-zstd"
LOGU8_CLIP_NATS = 14.0  # logu8-clip keeps log b within this many nats of its maximum
ZSTD_LEVEL = 3
# logkl-zstd: the quantization step grows with the distance d below the peak as
# step0·e^(d/KL_COMPAND_NATS) (the high-resolution optimum for a KL budget is e^(d/2)), up to
# KL_STEP_CAP_NATS; the encoder picks the coarsest step0 = 2^(−j/8) whose decoded belief is within
# KL_TARGET of the original, so every message's KL is below 1e-6 by construction.
KL_COMPAND_NATS = 2.0
KL_STEP_CAP_NATS = 1.0
KL_TARGET = 8e-7
KL_LADDER = (8, 240)  # j in step0 = 2^(−j/8): step0 from 0.5 down to 2^-30 nats
KL_ZSTD_LEVEL = 19
KL_MAX_DEPTH_NATS = float(1 << 20)  # cells further below the peak are sent at this depth (not zero)
KL_MAX_VALUE = 1 << 22  # the largest grid value v = level + 1 a decoder accepts
KL_MEMO_SIZE = 16  # quantized beliefs kept per thread (a team's shares of one step, and more)


# ----------------------------------------------------------------------------- logkl's quantizer
def _kl_nats(p_log: np.ndarray, q_log: np.ndarray) -> float:
    """KL(p‖q) of two log-beliefs over the same cells (−inf where zero), after normalising."""
    finite = np.isfinite(p_log)
    a = p_log[finite] - p_log[finite].max()
    b = q_log[finite] - q_log[finite].max()
    pa = np.exp(a)
    za, zb = pa.sum(), np.exp(b).sum()
    return float(np.dot(pa, a - b) / za + math.log(zb) - math.log(za))


def _kl_breaks(step0: float) -> tuple[float, float]:
    """Where logkl's step reaches its cap: the distance d_s below the peak and the level u_s there."""
    k, cap = KL_COMPAND_NATS, KL_STEP_CAP_NATS
    return k * math.log(cap / step0), k / step0 - k / cap


def _kl_levels(depth: np.ndarray, step0: float) -> np.ndarray:
    """logkl's level (an integer ≥ 0) of each distance below the peak (nats, ≥ 0)."""
    k, cap = KL_COMPAND_NATS, KL_STEP_CAP_NATS
    d_s, u_s = _kl_breaks(step0)
    with np.errstate(over="ignore", under="ignore"):
        u = np.where(depth <= d_s, (k / step0) * -np.expm1(-np.minimum(depth, d_s) / k), u_s + (depth - d_s) / cap)
    return np.rint(u)


def _kl_depths(levels: np.ndarray, step0: float) -> np.ndarray:
    """The inverse of ``_kl_levels`` on the levels (float64, exactly as receivers evaluate it)."""
    k, cap = KL_COMPAND_NATS, KL_STEP_CAP_NATS
    d_s, u_s = _kl_breaks(step0)
    return np.where(levels <= u_s, -k * np.log1p(-np.minimum(levels, u_s) * step0 / k), d_s + (levels - u_s) * cap)


_KL_MEMO = threading.local()


def _kl_quantize(log_b: np.ndarray, finite: np.ndarray, lmax: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(step0, levels of the finite cells, their decoded log values): the coarsest ladder step
    whose decoded belief is within KL_TARGET of ``log_b``.

    A function of the finite values alone, so the last KL_MEMO_SIZE results are kept per thread,
    keyed by a hash of their bytes: a robot quantizes its belief to fuse the peers' version of it,
    then the wire encodes the same values on the full grid — the step search (~0.8 ms at 1000
    cells, ~7 ms at 16 000) runs once per share (in the batch runtime too, which steps every
    robot before it encodes their messages). The arrays returned are read-only.

    Raises ValueError for a belief whose finite range overflows float64 (no decoder accepts it)."""
    exact = log_b[finite]
    lmin = float(exact.min())
    if not math.isfinite(lmax - lmin):
        raise ValueError(f"log-belief range [{lmin}, {lmax}] is too wide to quantize")
    key = (hashlib.blake2b(exact.tobytes(), digest_size=16).digest(), lmax)
    memo = getattr(_KL_MEMO, "results", None)
    if memo is None:
        memo = _KL_MEMO.results = {}
    if key in memo:
        return memo[key]
    result = _kl_search(exact, lmax)
    for a in result[1:]:
        a.flags.writeable = False
    if len(memo) >= KL_MEMO_SIZE:
        del memo[next(iter(memo))]  # the oldest
    memo[key] = result
    return result


def _kl_search(exact: np.ndarray, lmax: float) -> tuple[float, np.ndarray, np.ndarray]:
    depth = np.minimum(lmax - exact, KL_MAX_DEPTH_NATS)

    def attempt(j: int):
        step0 = 2.0 ** (-j / 8)
        q = _kl_levels(depth, step0)
        return step0, q, lmax - _kl_depths(q, step0)

    lo, hi = KL_LADDER
    with np.errstate(under="ignore"):  # tiny probabilities underflow to 0 in the KL: harmless
        best = attempt(hi)
        while lo < hi:  # the smallest j (coarsest step) that meets the target
            mid = (lo + hi) // 2
            trial = attempt(mid)
            if _kl_nats(exact, trial[2]) <= KL_TARGET:
                hi, best = mid, trial
            else:
                lo = mid + 1
        if best[1].max() >= KL_MAX_VALUE:  # (the finest step if even that misses the target)
            best = attempt(_kl_finest_fitting(float(depth.max())))
    return best


def _kl_finest_fitting(deepest: float) -> int:
    """The largest j of the ladder whose level of ``deepest`` (so every level: they grow with the
    depth) keeps v = level + 1 within KL_MAX_VALUE. Only a search that needs a step finer than
    ~2^-20 nats on a belief deeper than ~2^20 nats comes here (the team's never do); j = 8 always
    fits (a 2^20-nat depth is level ~2^20 there)."""
    lo, hi = KL_LADDER
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if _kl_levels(np.array([deepest]), 2.0 ** (-mid / 8))[0] < KL_MAX_VALUE:
            lo = mid
        else:
            hi = mid - 1
    return lo


# ------------------------------------------------------------------------------------- zstd
_ZSTD = threading.local()


def _compressor(level: int) -> zstandard.ZstdCompressor:
    """One compressor per thread and level: a new level-19 context costs ~4 ms to set up, a reused
    one ~0.5 ms per belief (a ZstdCompressor must not be shared between threads)."""
    cache = getattr(_ZSTD, "by_level", None)
    if cache is None:
        cache = _ZSTD.by_level = {}
    if level not in cache:
        cache[level] = zstandard.ZstdCompressor(level=level)
    return cache[level]


def _zstd_exact(data: bytes, size: int, bad: Callable[[str], ProtocolError]) -> bytes:
    """The first zstd frame of ``data``, which must decompress to exactly ``size`` bytes (bytes
    after that frame are not read)."""
    try:
        # decompress() allocates and fills whatever size the frame header declares, whatever
        # max_output_size says: check the declared size first (-1: not declared, bounded below)
        declared = zstandard.frame_content_size(data)
        if declared not in (-1, size):
            raise bad(f"belief data declares {declared} decompressed bytes, expected {size}")
        raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    except zstandard.ZstdError as exc:
        raise bad(f"belief data is not valid zstd of {size} bytes ({exc})") from None
    if len(raw) != size:
        raise bad(f"belief decompresses to {len(raw)} bytes, expected {size}")
    return raw


def _planar_residuals(v: np.ndarray) -> np.ndarray:
    """Zigzag residuals of the planar predictor left + up − up-left (zero outside the grid)."""
    e = np.diff(np.diff(v, axis=0, prepend=0), axis=1, prepend=0).reshape(-1)
    return ((e << 1) ^ (e >> 63)).astype(np.uint64)


def _planar_values(z: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    z = z.astype(np.int64)
    e = (z >> 1) ^ -(z & 1)
    return np.cumsum(np.cumsum(e.reshape(shape), axis=0), axis=1).reshape(-1)


# ---------------------------------------------------------------------------------- encoders
def _encode_raw(log_b: np.ndarray, finite: np.ndarray, lmin: float, lmax: float, shape) -> dict:
    data = log_b.astype("<f4")
    if np.isposinf(data).any() or not np.isfinite(data).any() or not math.isfinite(lmax - lmin):
        raise ValueError(f"log-belief range [{lmin}, {lmax}] does not fit in float32")
    return {"enc": "raw-f32", "lmin": lmin, "lmax": lmax, "data": data.tobytes()}


def _encode_logkl(log_b: np.ndarray, finite: np.ndarray, lmin: float, lmax: float, shape) -> dict:
    shape = (1, log_b.size) if shape is None else tuple(int(v) for v in shape)
    if shape[0] * shape[1] != log_b.size:
        raise ValueError(f"shape {shape} does not hold {log_b.size} cells")
    step0, q, _ = _kl_quantize(log_b, finite, lmax)
    v = np.zeros(log_b.size, dtype=np.int64)
    v[finite] = q.astype(np.int64) + 1  # 0: probability exactly zero
    z = _planar_residuals(v.reshape(shape))
    width = 2 if int(z.max()) < 1 << 16 else 4
    planes = np.ascontiguousarray(z.astype(f"<u{width}").view(np.uint8).reshape(-1, width).T).tobytes()
    data = _compressor(KL_ZSTD_LEVEL).compress(planes)
    return {"enc": "logkl-zstd", "lmin": lmin, "lmax": lmax, "step0": step0, "width": width, "data": data}


def _encode_levels(codec: str, log_b: np.ndarray, finite: np.ndarray, lmin: float, lmax: float) -> dict:
    if codec == "logu8-clip":
        lmin = max(lmin, lmax - LOGU8_CLIP_NATS)
    levels, dtype, _ = _LEVELS[codec]
    span = lmax - lmin
    if not math.isfinite(span):
        raise ValueError(f"log-belief range [{lmin}, {lmax}] is too wide to quantize")
    q = np.zeros(log_b.size, dtype=np.float64)
    if span > 0:
        q[finite] = np.rint((np.clip(log_b[finite], lmin, lmax) - lmin) / span * levels)
    q[~finite] = levels + 1  # the sentinel: probability exactly zero
    data = _compressor(ZSTD_LEVEL).compress(q.astype(dtype).tobytes())
    return {"enc": codec, "lmin": lmin, "lmax": lmax, "data": data}


_LEVELS = {"logu16-zstd": (65534, "<u2", 2), "logu8-clip": (254, "<u1", 1)}  # (top level, dtype, bytes)
_ENCODERS = {
    "raw-f32": _encode_raw,
    "logkl-zstd": _encode_logkl,
    "logu16-zstd": lambda log_b, finite, lmin, lmax, shape: _encode_levels("logu16-zstd", log_b, finite, lmin, lmax),
    "logu8-clip": lambda log_b, finite, lmin, lmax, shape: _encode_levels("logu8-clip", log_b, finite, lmin, lmax),
}


def encode_log_belief(
    log_b: np.ndarray, codec: str = DEFAULT_BELIEF_CODEC, shape: tuple[int, int] | None = None
) -> dict:
    """The ``enc``/``lmin``/``lmax``/``data`` fields (and ``step0``/``width`` for logkl-zstd) for
    a flat log-belief (−inf allowed) over a grid of ``shape`` (default: one row).

    Raises ValueError for an unknown codec, a log-belief with NaN, +inf or no finite entry, and
    one the codec cannot send so that ``decode_log_belief`` accepts it (a finite range beyond
    float64, values beyond float32 for raw-f32)."""
    log_b = np.asarray(log_b, dtype=np.float64).reshape(-1)
    if codec not in BELIEF_CODECS:
        raise ValueError(f"unknown belief codec {codec!r}; known: {', '.join(BELIEF_CODECS)}")
    log_b = check_log_belief(log_b)
    finite = np.isfinite(log_b)
    lmax = float(log_b[finite].max())
    lmin = float(log_b[finite].min())
    return _ENCODERS[codec](log_b, finite, lmin, lmax, shape)


# ---------------------------------------------------------------------------------- decoders
def _decode_raw(
    fields: dict, codec: str, lmin: float, lmax: float, data: bytes, n_cells: int, shape, bad, key: str, sender: object
) -> np.ndarray:
    if len(data) != 4 * n_cells:
        raise bad(f"raw-f32 belief has {len(data)} bytes, expected {4 * n_cells}")
    with np.errstate(invalid="ignore"):  # a signalling NaN warns on the cast; rejected below
        out = np.frombuffer(data, dtype="<f4").astype(np.float64)
    if np.any(np.isnan(out)) or np.any(out == np.inf):
        raise bad("raw-f32 belief holds NaN or +inf")
    return out


def _decode_logkl(
    fields: dict, codec: str, lmin: float, lmax: float, data: bytes, n_cells: int, shape, bad, key: str, sender: object
) -> np.ndarray:
    if shape is None:  # a belief message carries its grid's shape (checked by Wire)
        carried = fields.get("shape")
        shape = (1, n_cells)
        if isinstance(carried, (list, tuple)) and len(carried) == 2 and all(type(v) is int for v in carried):
            shape = tuple(carried)
    shape = tuple(int(v) for v in shape)
    if shape[0] * shape[1] != n_cells or min(shape) < 1:
        raise bad(f"belief shape {list(shape)} does not hold {n_cells} cells")
    step0 = check_float(fields, "step0", key, sender)
    if not 2.0 ** (-KL_LADDER[1] / 8) <= step0 <= KL_STEP_CAP_NATS:
        raise bad(f"logkl step0 {step0} outside [2^-30, {KL_STEP_CAP_NATS}] nats")
    width = fields.get("width")
    if type(width) is not int or width not in (2, 4):
        raise bad(f"logkl width must be 2 or 4, got {width!r}")
    raw = _zstd_exact(data, width * n_cells, bad)
    z = np.frombuffer(raw, dtype=np.uint8).reshape(width, n_cells).T.copy().view(f"<u{width}").reshape(-1)
    v = _planar_values(z, shape)
    if np.any(v < 0) or np.any(v > KL_MAX_VALUE):
        raise bad("logkl level out of range (negative or above 2^22)")
    out = np.full(n_cells, -np.inf)
    finite = v > 0
    out[finite] = lmax - _kl_depths((v[finite] - 1).astype(np.float64), step0)
    if not np.all(np.isfinite(out[finite])):
        raise bad("logkl levels decode to non-finite values")
    return out


def _decode_levels(
    fields: dict, codec: str, lmin: float, lmax: float, data: bytes, n_cells: int, shape, bad, key: str, sender: object
) -> np.ndarray:
    levels, dtype, width = _LEVELS[codec]
    q = np.frombuffer(_zstd_exact(data, width * n_cells, bad), dtype=dtype)
    if np.any(q > levels + 1):
        raise bad(f"belief level above {levels + 1}")
    out = lmin + q.astype(np.float64) * ((lmax - lmin) / levels)
    out[q == levels + 1] = -np.inf
    return out


_DECODERS = {
    "raw-f32": _decode_raw,
    "logkl-zstd": _decode_logkl,
    "logu16-zstd": _decode_levels,
    "logu8-clip": _decode_levels,
}


def decode_log_belief(
    fields: dict, n_cells: int, key: str = "?", sender: object = "?", shape: tuple[int, int] | None = None
) -> np.ndarray:
    """Inverse of ``encode_log_belief`` for a grid of ``n_cells`` cells of ``shape`` (default: the
    ``shape`` field if ``fields`` carries one, else one row); validates everything."""

    def bad(problem):
        return ProtocolError(key, sender, problem)

    codec = fields.get("enc")
    if codec not in BELIEF_CODECS:
        raise bad(f"unknown belief encoding {codec!r}")
    lmin, lmax = check_float(fields, "lmin", key, sender), check_float(fields, "lmax", key, sender)
    if not lmin <= lmax or not math.isfinite(lmax - lmin):
        raise bad(f"belief range [{lmin}, {lmax}] is empty or too wide")
    data = fields.get("data")
    if not isinstance(data, bytes):
        raise bad("belief data must be bytes")
    out = _DECODERS[codec](fields, codec, lmin, lmax, data, n_cells, shape, bad, key, sender)
    if not np.isfinite(out).any():
        raise bad("belief has no finite entry (it gives probability zero to every cell)")
    return out


def roundtrip_log_belief(log_b: np.ndarray, codec: str = DEFAULT_BELIEF_CODEC) -> np.ndarray:
    """The log-belief exactly as peers decode it. A robot fuses this version of its own belief,
    so every robot fuses the same numbers and computes the same allocation. (Quantization is per
    cell — logkl's step depends only on the finite values — so a flat vector of the candidates
    decodes to the same numbers as the full grid.)"""
    log_b = np.asarray(log_b, dtype=np.float64).reshape(-1)
    if codec == "logkl-zstd":
        log_b = check_log_belief(log_b)
        finite = np.isfinite(log_b)
        out = np.full(log_b.size, -np.inf)
        out[finite] = _kl_quantize(log_b, finite, float(log_b[finite].max()))[2]
        return out
    return decode_log_belief(encode_log_belief(log_b, codec), log_b.size)
