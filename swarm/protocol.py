"""The wire contract (DESIGN §4): every Zenoh key, every message, and the belief codecs.

Messages are plain frozen dataclasses that the core produces and consumes; ``Wire`` turns them
into versioned msgpack bytes and back. Both runtimes go through ``Wire``: the Zenoh swarm on the
network, the batch runtime in memory, so a peer's belief is quantized the same way in both.

Decoding trusts nothing: version, message type against the key, sender against the key, every
field's type and range, array shapes and sizes, finiteness and the decompressed size are checked,
and any failure is a ``ProtocolError`` naming the key and the sender. ``docs/protocol.md`` gives
the byte-level format.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from dataclasses import dataclass, field

import msgpack
import numpy as np
import zstandard

SCHEMA_VERSION = 1
WORLD_SENDER = -1          # the world (simulator or the robots' drivers)
TOOL_SENDER = -2           # tools: link-loss injector, recorder, launcher

BELIEF_CODECS = ("logkl-zstd", "logu16-zstd", "logu8-clip", "raw-f32")
DEFAULT_BELIEF_CODEC = "logkl-zstd"
LOGU8_CLIP_NATS = 14.0     # logu8-clip keeps log b within this many nats of its maximum
ZSTD_LEVEL = 3
# logkl-zstd: the quantization step grows with the distance d below the peak as
# step0·e^(d/KL_COMPAND_NATS) (the high-resolution optimum for a KL budget is e^(d/2)), up to
# KL_STEP_CAP_NATS; the encoder picks the coarsest step0 = 2^(−j/8) whose decoded belief is within
# KL_TARGET of the original, so every message's KL is below 1e-6 by construction.
KL_COMPAND_NATS = 2.0
KL_STEP_CAP_NATS = 1.0
KL_TARGET = 8e-7
KL_LADDER = (8, 240)       # j in step0 = 2^(−j/8): step0 from 0.5 down to 2^-30 nats
KL_ZSTD_LEVEL = 19
KL_MAX_DEPTH_NATS = float(1 << 20)   # cells further below the peak are sent at this depth (not zero)
MAX_PAYLOAD_BYTES = 16 << 20
MAX_CELLS = 1 << 20        # belief grid cells (DESIGN: up to ~24k in practice)
MAX_SAMPLES = 1 << 20      # readings or world samples in one message
MAX_ROBOTS = 4096
STATUSES = ("searching", "declared")
CLOCK_MODES = ("lockstep", "realtime")


class ProtocolError(ValueError):
    """A message that cannot be decoded; names the key and the sender it came from."""

    def __init__(self, key: str, sender: object, problem: str):
        self.key = key
        self.sender = sender
        self.problem = problem
        super().__init__(f"{key} (sender {sender}): {problem}")


# ---------------------------------------------------------------------------------------- keys
def _robot_number(token: str) -> int | None:
    """A robot id written the one canonical way (ASCII decimal, no sign, no leading zero, at most
    6 digits), else None: "²" or "٣" pass ``str.isdigit`` and "007" would alias robot 7."""
    if token.isascii() and token.isdigit() and len(token) <= 6 and (token == "0" or token[0] != "0"):
        return int(token)
    return None


@dataclass(frozen=True)
class Keys:
    """The key expressions of DESIGN §4, under an optional run prefix (``<prefix>/gsl/...``) so
    that several runs can share one network."""

    prefix: str = ""

    def __post_init__(self):
        if any(c in self.prefix for c in "*$?#") or self.prefix.startswith("/") or self.prefix.endswith("/"):
            raise ValueError(f"run prefix {self.prefix!r} must be a plain key path (no wildcards, no leading "
                             "or trailing '/')")

    def _k(self, *parts: object) -> str:
        head = [self.prefix] if self.prefix else []
        return "/".join([*head, "gsl", *map(str, parts)])

    # one key per robot
    def belief(self, rid: int | str) -> str:
        return self._k("belief", rid)

    def meas(self, rid: int | str) -> str:
        return self._k("meas", rid)

    def state(self, rid: int | str) -> str:
        return self._k("state", rid)

    def cmd(self, rid: int | str) -> str:
        return self._k("robot", rid, "cmd")

    def sense(self, rid: int | str) -> str:
        return self._k("world", "sense", rid)

    def alive(self, rid: int | str) -> str:
        return self._k("alive", rid)

    def report(self, rid: int | str) -> str:
        return self._k("report", rid)

    # shared keys
    @property
    def clock(self) -> str:
        return self._k("world", "clock")

    @property
    def world_result(self) -> str:
        return self._k("world", "result")

    @property
    def linkloss(self) -> str:
        return self._k("ctl", "linkloss")

    @property
    def everything(self) -> str:
        return self._k("**")

    def robot_id(self, key: str) -> int | None:
        """The robot id a per-robot key names (``gsl/belief/3`` → 3), or None."""
        parts = str(key).split("/")
        if self.prefix:
            n = len(self.prefix.split("/"))
            if parts[:n] != self.prefix.split("/"):
                return None
            parts = parts[n:]
        if len(parts) < 3 or parts[0] != "gsl":
            return None
        if parts[1] in ("belief", "meas", "state", "alive", "report") and len(parts) == 3:
            token = parts[2]
        elif parts[1] == "robot" and len(parts) == 4 and parts[3] == "cmd":
            token = parts[2]
        elif parts[1:3] == ["world", "sense"] and len(parts) == 4:
            token = parts[3]
        else:
            return None
        return _robot_number(token)

    def kind(self, key: str) -> str | None:
        """Which message type a key carries: 'belief', 'meas', 'state', 'cmd', 'sense',
        'report', 'clock', 'result', 'linkloss', or None for a key outside the protocol."""
        parts = str(key).split("/")
        if self.prefix:
            head = self.prefix.split("/")
            if parts[:len(head)] != head:
                return None
            parts = parts[len(head):]
        tail = "/".join(parts)
        if tail == "gsl/world/clock":
            return "clock"
        if tail == "gsl/world/result":
            return "result"
        if tail == "gsl/ctl/linkloss":
            return "linkloss"
        if self.robot_id(key) is None:
            return None
        if parts[1] == "robot":
            return "cmd"
        if parts[1] == "world":
            return "sense"
        return parts[1]


# ------------------------------------------------------------------------------------ messages
@dataclass(frozen=True, eq=False)
class BeliefMessage:
    """A robot's local belief after iteration ``iteration`` (log probabilities over the N_e
    candidates, −inf allowed), with the pose it had when it shared it."""

    sender: int
    seq: int
    t_sim: float
    iteration: int
    pose: np.ndarray
    log_belief: np.ndarray


@dataclass(frozen=True, eq=False)
class MeasurementsMessage:
    """Raw sensor readings with their positions (Measurement Aggregation baseline only).

    positions_m: (K, 2); values: (K,) in the sensor's own units (V, or ppm when calibrated).
    """

    sender: int
    seq: int
    t_sim: float
    iteration: int
    positions_m: np.ndarray
    values: np.ndarray


@dataclass(frozen=True, eq=False)
class StateMessage:
    """A robot's pose, current goal (NaN when it has none), iteration and status
    ("searching" / "declared"), published a few times a second for traffic and monitoring."""

    sender: int
    seq: int
    t_sim: float
    iteration: int
    pose: np.ndarray
    goal_xy: np.ndarray
    status: str


@dataclass(frozen=True, eq=False)
class CommandMessage:
    """A robot's motion command for world tick ``tick`` (linear m/s, angular rad/s), its status,
    and the sequence numbers of the robot-to-robot messages it published during that tick (the
    world forwards them in the next clock so receivers know what to wait for in lockstep).
    ``tick = -1`` is the robot's hello: it is subscribed and has seen its peers."""

    sender: int
    seq: int
    t_sim: float
    tick: int
    command: np.ndarray
    status: str
    sent: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class ClockMessage:
    """World tick ``tick`` has begun at ``t_sim``. ``expect`` maps each robot to the sequence
    numbers it published during the previous tick; ``done`` ends the mission."""

    sender: int
    seq: int
    t_sim: float
    tick: int
    mode: str = "lockstep"
    expect: dict[int, tuple[int, ...]] = field(default_factory=dict)
    done: bool = False
    alive: tuple[int, ...] = ()      # the robots the world knows to be alive (liveliness)
    # lockstep: each live robot's sensor reading for this tick, pushed with the clock so robots
    # need not query for it (optional; a robot not listed queries gsl/world/sense/<id>)
    readings: dict[int, "SenseReply"] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class SenseRequest:
    """A robot asks the world for its pose and samples at tick ``tick``."""

    sender: int
    seq: int
    t_sim: float
    tick: int


@dataclass(frozen=True, eq=False)
class SenseReply:
    """The world's answer: the robot's pose at ``t_sim`` and the true concentration at every
    world step since its previous query (sample_t_s (K,), positions_m (K, 2),
    concentration_ppm (K,))."""

    sender: int
    seq: int
    t_sim: float
    tick: int
    robot_id: int
    pose: np.ndarray
    sample_t_s: np.ndarray
    positions_m: np.ndarray
    concentration_ppm: np.ndarray


@dataclass(frozen=True, eq=False)
class ReportMessage:
    """A robot's account at the end of a mission: its estimate (the declared cell, or its fused
    belief's MAP when it never declared), iterations, readings and traffic counters."""

    sender: int
    seq: int
    t_sim: float
    iteration: int
    declared: bool
    estimate_xy: np.ndarray
    final_entropy: float
    measurements: int
    bytes_sent: int
    messages_dropped: int
    messages_malformed: int
    messages_late: int = 0
    latency_ms: tuple[float, ...] = ()     # belief receive − sender stamp: (p50, p99, max), swarm only


@dataclass(frozen=True, eq=False)
class WorldResult:
    """The world's account of a finished mission: ticks run, true source, path length and
    collision steps per robot, and every robot's pose after each tick (T + 1, M, 3)."""

    sender: int
    seq: int
    t_sim: float
    ticks: int
    source_xy: np.ndarray
    path_m: np.ndarray
    collisions: np.ndarray
    trajectories: np.ndarray


@dataclass(frozen=True)
class Partition:
    """Robots cut off from the rest of the team during [start_s, end_s) of simulated time."""

    robots: tuple[int, ...]
    start_s: float
    end_s: float

    def __post_init__(self):
        if not self.robots or any(r < 0 for r in self.robots):
            raise ValueError(f"partition needs robot ids >= 0, got {self.robots}")
        if not (math.isfinite(self.start_s) and math.isfinite(self.end_s) and 0 <= self.start_s < self.end_s):
            raise ValueError(f"partition window must satisfy 0 <= start < end, got [{self.start_s}, {self.end_s})")


@dataclass(frozen=True)
class LinkBurst:
    """Gilbert–Elliott bursts: good→bad with p_enter, bad→good with p_leave per message; the bad
    state loses with loss_bad."""

    p_enter: float
    p_leave: float
    loss_bad: float = 1.0

    def __post_init__(self):
        for name in ("p_enter", "p_leave", "loss_bad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"burst {name} must be in [0, 1], got {v!r}")


@dataclass(frozen=True)
class LinkLossSpec:
    """What every receiver drops (swarm.linkloss explains the model)."""

    default: float = 0.0
    links: dict[str, float] = field(default_factory=dict)
    partitions: tuple[Partition, ...] = ()
    burst: LinkBurst | None = None

    def __post_init__(self):
        if not (isinstance(self.default, (int, float)) and 0.0 <= self.default <= 1.0):
            raise ValueError(f"default loss must be in [0, 1], got {self.default!r}")
        for k, v in self.links.items():
            src, _, dst = k.partition("->")
            if not ((src == "*" or src.isdigit()) and (dst == "*" or dst.isdigit())):
                raise ValueError(f"link {k!r} must be i->j, *->j or i->*")
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"link {k} loss must be in [0, 1], got {v!r}")

    @property
    def lossless(self) -> bool:
        return self.default == 0 and not any(self.links.values()) and not self.partitions and self.burst is None


@dataclass(frozen=True, eq=False)
class LinkLossMessage:
    """The link-loss tool's specification, published on (and served from) gsl/ctl/linkloss."""

    sender: int
    seq: int
    t_sim: float
    spec: LinkLossSpec


Message = BeliefMessage | MeasurementsMessage | StateMessage
"""What robots send each other (routed by both runtimes)."""

_TYPE_OF = {BeliefMessage: "belief", MeasurementsMessage: "meas", StateMessage: "state", CommandMessage: "cmd",
            ClockMessage: "clock", SenseRequest: "sense_req", SenseReply: "sense", ReportMessage: "report",
            WorldResult: "result", LinkLossMessage: "linkloss"}
_KIND_OF_TYPE = {"belief": "belief", "meas": "meas", "state": "state", "cmd": "cmd", "clock": "clock",
                 "sense_req": "sense", "sense": "sense", "report": "report", "result": "result",
                 "linkloss": "linkloss"}


# -------------------------------------------------------------------------------- belief codecs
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
KL_MEMO_SIZE = 16       # quantized beliefs kept per thread (a team's shares of one step, and more)


def _kl_quantize(log_b: np.ndarray, finite: np.ndarray, lmax: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(step0, levels of the finite cells, their decoded log values): the coarsest ladder step
    whose decoded belief is within KL_TARGET of ``log_b``.

    A function of the finite values alone, so the last KL_MEMO_SIZE results are kept per thread,
    keyed by a hash of their bytes: a robot quantizes its belief to fuse the peers' version of it,
    then the wire encodes the same values on the full grid — the step search (~0.8 ms at 1000
    cells, ~7 ms at 16 000) runs once per share (in the batch runtime too, which steps every
    robot before it encodes their messages). The arrays returned are read-only."""
    exact = log_b[finite]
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
        del memo[next(iter(memo))]      # the oldest
    memo[key] = result
    return result


def _kl_search(exact: np.ndarray, lmax: float) -> tuple[float, np.ndarray, np.ndarray]:
    depth = np.minimum(lmax - exact, KL_MAX_DEPTH_NATS)

    def attempt(j: int):
        step0 = 2.0 ** (-j / 8)
        q = _kl_levels(depth, step0)
        return step0, q, lmax - _kl_depths(q, step0)

    lo, hi = KL_LADDER
    with np.errstate(under="ignore"):   # tiny probabilities underflowing to 0 in the KL is harmless
        best = attempt(hi)
        while lo < hi:                  # the smallest j (coarsest step) that meets the target
            mid = (lo + hi) // 2
            trial = attempt(mid)
            if _kl_nats(exact, trial[2]) <= KL_TARGET:
                hi, best = mid, trial
            else:
                lo = mid + 1
    return best                     # (the finest step if even that misses the target)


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


def _planar_residuals(v: np.ndarray) -> np.ndarray:
    """Zigzag residuals of the planar predictor left + up − up-left (zero outside the grid)."""
    e = np.diff(np.diff(v, axis=0, prepend=0), axis=1, prepend=0).reshape(-1)
    return ((e << 1) ^ (e >> 63)).astype(np.uint64)


def _planar_values(z: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    z = z.astype(np.int64)
    e = (z >> 1) ^ -(z & 1)
    return np.cumsum(np.cumsum(e.reshape(shape), axis=0), axis=1).reshape(-1)


def _check_log_belief(log_b: np.ndarray) -> np.ndarray:
    finite = np.isfinite(log_b)
    if np.any(np.isnan(log_b)) or np.any(log_b == np.inf) or not finite.any():
        raise ValueError("a log-belief must be finite or -inf, with at least one finite entry")
    return finite


def encode_log_belief(log_b: np.ndarray, codec: str = DEFAULT_BELIEF_CODEC,
                      shape: tuple[int, int] | None = None) -> dict:
    """The ``enc``/``lmin``/``lmax``/``data`` fields (and ``step0``/``width`` for logkl-zstd) for
    a flat log-belief (−inf allowed) over a grid of ``shape`` (default: one row)."""
    log_b = np.asarray(log_b, dtype=np.float64).reshape(-1)
    if codec not in BELIEF_CODECS:
        raise ValueError(f"unknown belief codec {codec!r}; known: {', '.join(BELIEF_CODECS)}")
    finite = _check_log_belief(log_b)
    lmax = float(log_b[finite].max())
    lmin = float(log_b[finite].min())
    if codec == "raw-f32":
        return {"enc": codec, "lmin": lmin, "lmax": lmax, "data": log_b.astype("<f4").tobytes()}
    if codec == "logkl-zstd":
        shape = (1, log_b.size) if shape is None else tuple(int(v) for v in shape)
        if shape[0] * shape[1] != log_b.size:
            raise ValueError(f"shape {shape} does not hold {log_b.size} cells")
        step0, q, _ = _kl_quantize(log_b, finite, lmax)
        v = np.zeros(log_b.size, dtype=np.int64)
        v[finite] = q.astype(np.int64) + 1        # 0: probability exactly zero
        z = _planar_residuals(v.reshape(shape))
        width = 2 if int(z.max()) < 1 << 16 else 4
        planes = np.ascontiguousarray(z.astype(f"<u{width}").view(np.uint8).reshape(-1, width).T).tobytes()
        data = _compressor(KL_ZSTD_LEVEL).compress(planes)
        return {"enc": codec, "lmin": lmin, "lmax": lmax, "step0": step0, "width": width, "data": data}
    if codec == "logu8-clip":
        lmin = max(lmin, lmax - LOGU8_CLIP_NATS)
        levels, dtype = 254, "<u1"
    else:
        levels, dtype = 65534, "<u2"
    span = lmax - lmin
    if not math.isfinite(span):
        raise ValueError(f"log-belief range [{lmin}, {lmax}] is too wide to quantize")
    q = np.zeros(log_b.size, dtype=np.float64)
    if span > 0:
        q[finite] = np.rint((np.clip(log_b[finite], lmin, lmax) - lmin) / span * levels)
    q[~finite] = levels + 1                     # the sentinel: probability exactly zero
    data = _compressor(ZSTD_LEVEL).compress(q.astype(dtype).tobytes())
    return {"enc": codec, "lmin": lmin, "lmax": lmax, "data": data}


def _zstd_exact(data: bytes, size: int, bad) -> bytes:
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


def decode_log_belief(fields: dict, n_cells: int, key: str = "?", sender: object = "?",
                      shape: tuple[int, int] | None = None) -> np.ndarray:
    """Inverse of ``encode_log_belief`` for a grid of ``n_cells`` cells of ``shape`` (default: the
    ``shape`` field if ``fields`` carries one, else one row); validates everything."""
    def bad(problem):
        return ProtocolError(key, sender, problem)

    codec = fields.get("enc")
    if codec not in BELIEF_CODECS:
        raise bad(f"unknown belief encoding {codec!r}")
    lmin, lmax = _float(fields, "lmin", key, sender), _float(fields, "lmax", key, sender)
    if not lmin <= lmax or not math.isfinite(lmax - lmin):
        raise bad(f"belief range [{lmin}, {lmax}] is empty or too wide")
    data = fields.get("data")
    if not isinstance(data, bytes):
        raise bad("belief data must be bytes")
    if codec == "raw-f32":
        if len(data) != 4 * n_cells:
            raise bad(f"raw-f32 belief has {len(data)} bytes, expected {4 * n_cells}")
        with np.errstate(invalid="ignore"):     # a signalling NaN warns on the cast; rejected below
            out = np.frombuffer(data, dtype="<f4").astype(np.float64)
        if np.any(np.isnan(out)) or np.any(out == np.inf):
            raise bad("raw-f32 belief holds NaN or +inf")
    elif codec == "logkl-zstd":
        if shape is None:           # a belief message carries its grid's shape (checked by Wire)
            carried = fields.get("shape")
            shape = (1, n_cells)
            if isinstance(carried, (list, tuple)) and len(carried) == 2 and all(type(v) is int for v in carried):
                shape = tuple(carried)
        shape = tuple(int(v) for v in shape)
        if shape[0] * shape[1] != n_cells or min(shape) < 1:
            raise bad(f"belief shape {list(shape)} does not hold {n_cells} cells")
        step0 = _float(fields, "step0", key, sender)
        if not 2.0 ** (-KL_LADDER[1] / 8) <= step0 <= KL_STEP_CAP_NATS:
            raise bad(f"logkl step0 {step0} outside [2^-30, {KL_STEP_CAP_NATS}] nats")
        width = fields.get("width")
        if type(width) is not int or width not in (2, 4):
            raise bad(f"logkl width must be 2 or 4, got {width!r}")
        raw = _zstd_exact(data, width * n_cells, bad)
        z = np.frombuffer(raw, dtype=np.uint8).reshape(width, n_cells).T.copy().view(f"<u{width}").reshape(-1)
        v = _planar_values(z, shape)
        if np.any(v < 0) or np.any(v > 1 << 22):
            raise bad("logkl level out of range (negative or above 2^22)")
        out = np.full(n_cells, -np.inf)
        finite = v > 0
        out[finite] = lmax - _kl_depths((v[finite] - 1).astype(np.float64), step0)
        if not np.all(np.isfinite(out[finite])):
            raise bad("logkl levels decode to non-finite values")
    else:
        levels, dtype, width = (254, "<u1", 1) if codec == "logu8-clip" else (65534, "<u2", 2)
        q = np.frombuffer(_zstd_exact(data, width * n_cells, bad), dtype=dtype)
        if np.any(q > levels + 1):
            raise bad(f"belief level above {levels + 1}")
        out = lmin + q.astype(np.float64) * ((lmax - lmin) / levels)
        out[q == levels + 1] = -np.inf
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
        finite = _check_log_belief(log_b)
        out = np.full(log_b.size, -np.inf)
        out[finite] = _kl_quantize(log_b, finite, float(log_b[finite].max()))[2]
        return out
    return decode_log_belief(encode_log_belief(log_b, codec), log_b.size)


# ------------------------------------------------------------------------------- field checks
def _float(d: dict, name: str, key: str, sender: object, lo: float = -math.inf) -> float:
    v = d.get(name)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ProtocolError(key, sender, f"field {name!r} must be a number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v) or v < lo:
        raise ProtocolError(key, sender, f"field {name!r} = {v} is not finite or below {lo}")
    return v


def _int(d: dict, name: str, key: str, sender: object, lo: int = 0, hi: int = 2 ** 63 - 1) -> int:
    v = d.get(name)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolError(key, sender, f"field {name!r} must be an integer, got {type(v).__name__}")
    if not lo <= v <= hi:
        raise ProtocolError(key, sender, f"field {name!r} = {v} is outside [{lo}, {hi}]")
    return v


def _vec(d: dict, name: str, n: int, key: str, sender: object, allow_nan: bool = False) -> np.ndarray:
    v = d.get(name)
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ProtocolError(key, sender, f"field {name!r} must be a list of {n} numbers")
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
        raise ProtocolError(key, sender, f"field {name!r} must hold numbers only")
    a = np.array(v, dtype=np.float64)
    ok = np.isfinite(a) | (np.isnan(a) if allow_nan else False)
    if not ok.all():
        raise ProtocolError(key, sender, f"field {name!r} holds a non-finite value")
    return a


def _array(d: dict, name: str, shape: tuple[int, ...], key: str, sender: object) -> np.ndarray:
    """A little-endian float64 array sent as bytes, of a known shape, finite."""
    v = d.get(name)
    size = int(np.prod(shape))
    if not isinstance(v, bytes) or len(v) != 8 * size:
        raise ProtocolError(key, sender, f"field {name!r} must be {8 * size} bytes of float64 {shape}")
    a = np.frombuffer(v, dtype="<f8").astype(np.float64).reshape(shape)
    if not np.isfinite(a).all():
        raise ProtocolError(key, sender, f"field {name!r} holds a non-finite value")
    return a


def _reading_fields(r: "SenseReply") -> dict:
    return {"pose": [float(v) for v in r.pose[:3]], "n": int(r.sample_t_s.size), "t": _f64(r.sample_t_s),
            "positions": _f64(r.positions_m), "conc": _f64(r.concentration_ppm)}


def _reading(d: dict, sender: int, seq: int, t_sim: float, tick: int, robot: int, key: str,
             where: str = "") -> "SenseReply":
    """A sensor reading's fields (a ``sense`` reply, or one entry of a clock's ``readings``)."""
    try:
        n = _int(d, "n", key, sender, hi=MAX_SAMPLES)
        return SenseReply(sender, seq, t_sim, tick, robot, _vec(d, "pose", 3, key, sender),
                          _array(d, "t", (n,), key, sender), _array(d, "positions", (n, 2), key, sender),
                          _array(d, "conc", (n,), key, sender))
    except ProtocolError as exc:
        if not where:
            raise
        raise ProtocolError(key, sender, f"{where}{exc.problem}") from None


def _latency(d: dict, key: str, sender: object) -> tuple[float, ...]:
    v = d.get("latency_ms")
    if not isinstance(v, list) or len(v) not in (0, 3):
        raise ProtocolError(key, sender, "field 'latency_ms' must be [] or [p50, p99, max]")
    return tuple(float(x) for x in _vec(d, "latency_ms", len(v), key, sender))


def _linkloss_spec(d: dict, key: str, sender: object) -> LinkLossSpec:
    links, parts, burst = d.get("links"), d.get("partitions"), d.get("burst")
    if not isinstance(links, dict) or len(links) > MAX_ROBOTS or not all(isinstance(k, str) for k in links):
        raise ProtocolError(key, sender, "field 'links' must be a map of 'i->j' to probabilities")
    if not isinstance(parts, list) or len(parts) > 1024:
        raise ProtocolError(key, sender, "field 'partitions' must be a list of [robots, start_s, end_s]")
    try:
        partitions = []
        for p in parts:
            if not (isinstance(p, list) and len(p) == 3 and isinstance(p[0], list)):
                raise ValueError(f"partition {p!r} must be [robots, start_s, end_s]")
            robots = _seqs(p[0], "partitions.robots", key, sender)
            partitions.append(Partition(robots, _float({"s": p[1]}, "s", key, sender),
                                        _float({"e": p[2]}, "e", key, sender)))
        if burst is not None:
            burst = LinkBurst(*_vec({"burst": burst}, "burst", 3, key, sender))
        link_p = {k: _float(links, k, key, sender) for k in links}
        return LinkLossSpec(_float(d, "default", key, sender), link_p, tuple(partitions), burst)
    except ValueError as exc:
        if isinstance(exc, ProtocolError):
            raise
        raise ProtocolError(key, sender, f"invalid link-loss specification: {exc}") from None


def _f64(a) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def _seqs(v, name: str, key: str, sender: object) -> tuple[int, ...]:
    if not isinstance(v, (list, tuple)) or len(v) > 4096:
        raise ProtocolError(key, sender, f"field {name!r} must be a list of at most 4096 sequence numbers")
    if any(isinstance(x, bool) or not isinstance(x, int) or x < 0 for x in v):
        raise ProtocolError(key, sender, f"field {name!r} must hold non-negative integers")
    return tuple(v)


# ----------------------------------------------------------------------------------------- wire
class Wire:
    """Encoder and validating decoder of every message, for one belief grid.

    ``free`` (ny, nx) bool marks the candidate cells (the robot's BeliefGrid.free); a belief is
    sent over the whole grid in row-major order with −inf (zero probability) on the other cells,
    so a third party can draw it without the map. ``free=None`` makes a Wire that handles every
    message but beliefs (the world's)."""

    def __init__(self, free: np.ndarray | None = None, cell_size_m: float = 0.0,
                 belief_codec: str = DEFAULT_BELIEF_CODEC, keys: Keys = Keys(), clock=time.time_ns):
        if belief_codec not in BELIEF_CODECS:
            raise ValueError(f"unknown belief codec {belief_codec!r}; known: {', '.join(BELIEF_CODECS)}")
        self.free = None if free is None else np.asarray(free, dtype=bool)
        self.cell_size_m = float(cell_size_m)
        self.belief_codec = belief_codec
        self.keys = keys
        self._clock = clock
        self.last_stamp_ns = 0      # the sender stamp of the last message decoded (for latency)

    # ------------------------------------------------------------------------------- encoding
    def key_for(self, msg) -> str:
        """The key a message is published on (or queried with)."""
        kind = _KIND_OF_TYPE[_TYPE_OF[type(msg)]]
        if kind in ("belief", "meas", "state", "cmd", "report"):
            return getattr(self.keys, kind)(msg.sender)
        if kind == "sense":
            rid = msg.robot_id if isinstance(msg, SenseReply) else msg.sender
            return self.keys.sense(rid)
        if kind == "linkloss":
            return self.keys.linkloss
        return self.keys.clock if kind == "clock" else self.keys.world_result

    def encode(self, msg, stamp_ns: int | None = None) -> bytes:
        """msgpack bytes of one message; ``stamp_ns`` defaults to the wall clock now."""
        d = {"v": SCHEMA_VERSION, "type": _TYPE_OF[type(msg)], "sender": int(msg.sender), "seq": int(msg.seq),
             "stamp_ns": int(self._clock() if stamp_ns is None else stamp_ns), "t_sim": float(msg.t_sim)}
        if isinstance(msg, BeliefMessage):
            if self.free is None:
                raise ValueError("this Wire has no belief grid")
            full = np.full(self.free.size, -np.inf)
            full[self.free.reshape(-1)] = msg.log_belief
            d.update(iteration=int(msg.iteration), pose=[float(v) for v in msg.pose[:3]],
                     shape=list(self.free.shape), cell_m=self.cell_size_m,
                     **encode_log_belief(full, self.belief_codec, self.free.shape))
        elif isinstance(msg, MeasurementsMessage):
            d.update(iteration=int(msg.iteration), n=int(msg.values.size), positions=_f64(msg.positions_m),
                     values=_f64(msg.values))
        elif isinstance(msg, StateMessage):
            d.update(iteration=int(msg.iteration), pose=[float(v) for v in msg.pose[:3]],
                     goal=[float(v) for v in msg.goal_xy[:2]], status=msg.status)
        elif isinstance(msg, CommandMessage):
            d.update(tick=int(msg.tick), cmd=[float(v) for v in msg.command[:2]], status=msg.status,
                     sent=[int(s) for s in msg.sent])
        elif isinstance(msg, ClockMessage):
            d.update(tick=int(msg.tick), mode=msg.mode, done=bool(msg.done), alive=[int(r) for r in msg.alive],
                     expect={str(int(r)): [int(s) for s in seqs] for r, seqs in msg.expect.items()})
            if msg.readings:
                d["readings"] = {str(int(r)): _reading_fields(rd) for r, rd in msg.readings.items()}
        elif isinstance(msg, SenseRequest):
            d.update(tick=int(msg.tick))
        elif isinstance(msg, SenseReply):
            d.update(tick=int(msg.tick), robot=int(msg.robot_id), **_reading_fields(msg))
        elif isinstance(msg, ReportMessage):
            d.update(iteration=int(msg.iteration), declared=bool(msg.declared),
                     estimate=[float(v) for v in msg.estimate_xy[:2]], entropy=float(msg.final_entropy),
                     measurements=int(msg.measurements), bytes_sent=int(msg.bytes_sent),
                     dropped=int(msg.messages_dropped), malformed=int(msg.messages_malformed),
                     late=int(msg.messages_late), latency_ms=[float(v) for v in msg.latency_ms])
        elif isinstance(msg, LinkLossMessage):
            sp = msg.spec
            d.update(default=float(sp.default), links={k: float(v) for k, v in sp.links.items()},
                     partitions=[[list(map(int, p.robots)), float(p.start_s), float(p.end_s)] for p in sp.partitions],
                     burst=None if sp.burst is None else [float(sp.burst.p_enter), float(sp.burst.p_leave),
                                                           float(sp.burst.loss_bad)])
        elif isinstance(msg, WorldResult):
            traj = np.asarray(msg.trajectories, dtype=float)
            d.update(ticks=int(msg.ticks), robots=int(traj.shape[1]), steps=int(traj.shape[0]),
                     source=[float(v) for v in msg.source_xy[:2]], path=_f64(msg.path_m),
                     collisions=[int(c) for c in msg.collisions], trajectories=_f64(traj))
        return msgpack.packb(d, use_bin_type=True)

    # ------------------------------------------------------------------------------- decoding
    def decode(self, key: str, payload: bytes):
        """The message in ``payload`` received on ``key``; raises ProtocolError for anything
        malformed (never another exception)."""
        key = str(key)
        key_sender = self.keys.robot_id(key)
        kind = self.keys.kind(key)
        who = key_sender if key_sender is not None else "?"
        if kind is None:
            raise ProtocolError(key, who, "not a key this decoder handles")
        if not isinstance(payload, (bytes, bytearray, memoryview)):
            raise ProtocolError(key, who, f"payload must be bytes, got {type(payload).__name__}")
        if len(payload) > MAX_PAYLOAD_BYTES:
            raise ProtocolError(key, who, f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
        try:
            d = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False, max_bin_len=MAX_PAYLOAD_BYTES,
                                max_str_len=1 << 16, max_array_len=1 << 16, max_map_len=1 << 12)
        except Exception as exc:  # msgpack raises many types on garbage; all mean "not msgpack"
            raise ProtocolError(key, who, f"not valid msgpack ({type(exc).__name__}: {exc})") from None
        if not isinstance(d, dict):
            raise ProtocolError(key, who, f"message must be a map, got {type(d).__name__}")
        sender = d.get("sender", who)
        try:
            return self._decode(key, kind, key_sender, d)
        except ProtocolError:
            raise
        except Exception as exc:  # a check this decoder forgot must still not escape as a crash
            raise ProtocolError(key, sender, f"malformed ({type(exc).__name__}: {exc})") from None

    def _decode(self, key: str, kind: str, key_sender: int | None, d: dict):
        sender = d.get("sender", "?")
        v = d.get("v")
        if type(v) is not int or v != SCHEMA_VERSION:
            raise ProtocolError(key, sender, f"unsupported schema version {v!r} (this build speaks {SCHEMA_VERSION})")
        mtype = d.get("type")
        if not isinstance(mtype, str) or _KIND_OF_TYPE.get(mtype) != kind:
            raise ProtocolError(key, sender, f"message type {mtype!r} does not belong on this key")
        sender = _int(d, "sender", key, sender, lo=TOOL_SENDER, hi=MAX_ROBOTS)
        expected = key_sender if mtype not in ("sense", "clock", "result", "linkloss") else WORLD_SENDER
        if mtype == "linkloss":
            expected = TOOL_SENDER
        if mtype == "sense_req":
            expected = key_sender
        if sender != expected:
            raise ProtocolError(key, sender, f"sender {sender} may not publish on this key (expected {expected})")
        seq = _int(d, "seq", key, sender)
        self.last_stamp_ns = _int(d, "stamp_ns", key, sender)
        t_sim = _float(d, "t_sim", key, sender, lo=0.0)

        if mtype == "belief":
            if self.free is None:
                raise ProtocolError(key, sender, "this node has no belief grid")
            shape = d.get("shape")
            if not isinstance(shape, (list, tuple)) or list(shape) != list(self.free.shape):
                raise ProtocolError(key, sender, f"belief grid shape {shape!r} differs from ours {list(self.free.shape)}")
            cell = _float(d, "cell_m", key, sender)
            if abs(cell - self.cell_size_m) > 1e-9:
                raise ProtocolError(key, sender, f"belief cell size {cell} m differs from ours {self.cell_size_m} m")
            full = decode_log_belief(d, self.free.size, key, sender, self.free.shape)
            flat_free = self.free.reshape(-1)
            if np.any(np.isfinite(full[~flat_free])):
                raise ProtocolError(key, sender, "belief gives probability to cells that are not candidates")
            return BeliefMessage(sender, seq, t_sim, _int(d, "iteration", key, sender),
                                 _vec(d, "pose", 3, key, sender), full[flat_free])
        if mtype == "meas":
            n = _int(d, "n", key, sender, hi=MAX_SAMPLES)
            return MeasurementsMessage(sender, seq, t_sim, _int(d, "iteration", key, sender),
                                       _array(d, "positions", (n, 2), key, sender),
                                       _array(d, "values", (n,), key, sender))
        if mtype == "state":
            status = d.get("status")
            if status not in STATUSES:
                raise ProtocolError(key, sender, f"status {status!r} is not one of {', '.join(STATUSES)}")
            return StateMessage(sender, seq, t_sim, _int(d, "iteration", key, sender), _vec(d, "pose", 3, key, sender),
                                _vec(d, "goal", 2, key, sender, allow_nan=True), status)
        if mtype == "cmd":
            status = d.get("status")
            if status not in STATUSES:
                raise ProtocolError(key, sender, f"status {status!r} is not one of {', '.join(STATUSES)}")
            return CommandMessage(sender, seq, t_sim, _int(d, "tick", key, sender, lo=-1), _vec(d, "cmd", 2, key, sender),
                                  status, _seqs(d.get("sent"), "sent", key, sender))
        if mtype == "clock":
            mode = d.get("mode")
            if mode not in CLOCK_MODES:
                raise ProtocolError(key, sender, f"clock mode {mode!r} is not one of {', '.join(CLOCK_MODES)}")
            expect_raw = d.get("expect")
            if not isinstance(expect_raw, dict) or len(expect_raw) > MAX_ROBOTS:
                raise ProtocolError(key, sender, "field 'expect' must be a map of robot id to sequence numbers")
            expect = {}
            for r, seqs in expect_raw.items():
                rid = _robot_number(r) if isinstance(r, str) else None
                if rid is None:
                    raise ProtocolError(key, sender, f"'expect' key {r!r} is not a robot id")
                expect[rid] = _seqs(seqs, f"expect[{r}]", key, sender)
            done = d.get("done")
            if not isinstance(done, bool):
                raise ProtocolError(key, sender, "field 'done' must be a boolean")
            tick = _int(d, "tick", key, sender)
            readings = {}
            readings_raw = d.get("readings", {})
            if not isinstance(readings_raw, dict) or len(readings_raw) > MAX_ROBOTS:
                raise ProtocolError(key, sender, "field 'readings' must be a map of robot id to a reading")
            for r, fields_ in readings_raw.items():
                rid = _robot_number(r) if isinstance(r, str) else None
                if rid is None or not isinstance(fields_, dict):
                    raise ProtocolError(key, sender, f"'readings' key {r!r} is not a robot id with a reading")
                readings[rid] = _reading(fields_, sender, seq, t_sim, tick, rid, key, f"readings[{r}].")
            return ClockMessage(sender, seq, t_sim, tick, mode, expect, done,
                                _seqs(d.get("alive"), "alive", key, sender), readings)
        if mtype == "sense_req":
            return SenseRequest(sender, seq, t_sim, _int(d, "tick", key, sender))
        if mtype == "sense":
            robot = _int(d, "robot", key, sender, hi=MAX_ROBOTS)
            if robot != key_sender:
                raise ProtocolError(key, sender, f"reply for robot {robot} on robot {key_sender}'s key")
            return _reading(d, sender, seq, t_sim, _int(d, "tick", key, sender), robot, key)
        if mtype == "report":
            declared = d.get("declared")
            if not isinstance(declared, bool):
                raise ProtocolError(key, sender, "field 'declared' must be a boolean")
            return ReportMessage(sender, seq, t_sim, _int(d, "iteration", key, sender), declared,
                                 _vec(d, "estimate", 2, key, sender), _float(d, "entropy", key, sender, lo=0.0),
                                 _int(d, "measurements", key, sender), _int(d, "bytes_sent", key, sender),
                                 _int(d, "dropped", key, sender), _int(d, "malformed", key, sender),
                                 _int(d, "late", key, sender), _latency(d, key, sender))
        if mtype == "linkloss":
            return LinkLossMessage(sender, seq, t_sim, _linkloss_spec(d, key, sender))
        # result
        m = _int(d, "robots", key, sender, lo=1, hi=MAX_ROBOTS)
        steps = _int(d, "steps", key, sender, lo=1, hi=MAX_SAMPLES)
        collisions = d.get("collisions")
        if not isinstance(collisions, list) or len(collisions) != m or any(
                isinstance(c, bool) or not isinstance(c, int) or c < 0 for c in collisions):
            raise ProtocolError(key, sender, f"field 'collisions' must be {m} non-negative integers")
        return WorldResult(sender, seq, t_sim, _int(d, "ticks", key, sender), _vec(d, "source", 2, key, sender),
                           _array(d, "path", (m,), key, sender), np.array(collisions, dtype=np.int64),
                           _array(d, "trajectories", (steps, m, 3), key, sender))
