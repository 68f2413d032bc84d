"""A reader of gsl-swarm recordings written from docs/protocol.md and docs/traffic.md alone, as a
third party would: msgpack, zstandard, numpy, the ``mcap`` reader and the standard library, and
no module of the project (tests/integration/test_independent_reader.py checks the imports).

``read_recording(path)`` gives the ``run`` metadata, the candidate mask it carries and every raw
message; ``decode(key, payload, grid)`` checks one payload's header (§2) and fields (§3) and
gives them as a dict, a belief with its log-belief over the full grid (§4)."""

from __future__ import annotations

import base64
import json
import math
import re
from dataclasses import dataclass

import msgpack
import numpy as np
import zstandard
from mcap.reader import make_reader

HEADER = ("v", "type", "sender", "seq", "stamp_ns", "t_sim")
ROBOT_ID = r"(0|[1-9][0-9]{0,5})"  # canonical ASCII decimal, at most 6 digits (§1)
KEYS = {  # key after the prefix -> (message type, whether it names a robot)
    r"gsl/world/clock": ("clock", False),
    r"gsl/world/result": ("result", False),
    r"gsl/ctl/linkloss": ("linkloss", False),
    rf"gsl/belief/{ROBOT_ID}": ("belief", True),
    rf"gsl/meas/{ROBOT_ID}": ("meas", True),
    rf"gsl/state/{ROBOT_ID}": ("state", True),
    rf"gsl/report/{ROBOT_ID}": ("report", True),
    rf"gsl/robot/{ROBOT_ID}/cmd": ("cmd", True),
}
WORLD, TOOL, MAX_ROBOT = -1, -2, 4096
STATUSES = ("searching", "declared")
LEVELS = {"logu16-zstd": (65534, "<u2"), "logu8-clip": (254, "<u1")}
K, C = 2.0, 1.0  # logkl-zstd's constants (nats, §4)


class Malformed(ValueError):
    """A payload that breaks a rule of docs/protocol.md; the message names the key."""


@dataclass(frozen=True)
class Grid:
    """The belief grid a recording's ``run`` metadata describes: shape (ny, nx), cell size and
    the (ny, nx) bool candidate mask."""

    shape: tuple[int, int]
    cell_m: float
    candidates: np.ndarray


@dataclass(frozen=True)
class Raw:
    """One message of a raw channel: its topic (the Zenoh key with the run prefix) and times."""

    topic: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


def grid_of(run: dict[str, str]) -> Grid:
    """The grid of a ``run`` metadata record: belief_shape (JSON), belief_cell_m (decimal) and
    belief_candidates (base64 of the row-major mask, 8 cells a byte, first cell in the top bit)."""
    ny, nx = json.loads(run["belief_shape"])
    if run["belief_candidates_format"] != "packbits-msb-base64":
        raise Malformed(f"unknown candidate format {run['belief_candidates_format']!r}")
    packed = np.frombuffer(base64.b64decode(run["belief_candidates"], validate=True), dtype=np.uint8)
    if packed.size != (ny * nx + 7) // 8:
        raise Malformed(f"candidate mask of {packed.size} bytes for {ny} x {nx} cells")
    mask = np.unpackbits(packed, bitorder="big")
    if mask[ny * nx :].any():
        raise Malformed("candidate mask padding is not zero")
    candidates = mask[: ny * nx].astype(bool).reshape(ny, nx)
    if int(candidates.sum()) != int(run["belief_candidates_count"]):
        raise Malformed("candidate mask disagrees with belief_candidates_count")
    return Grid((ny, nx), float(run["belief_cell_m"]), candidates)


def read_recording(path) -> tuple[dict[str, dict[str, str]], list[Raw]]:
    """({metadata name: record}, every message of the msgpack channels, in file order)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        raw = [
            Raw(channel.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
            for _, channel, m in reader.iter_messages(log_time_order=True)
            if channel.message_encoding == "msgpack"
        ]
    return metadata, raw


def key_type(key: str, prefix: str) -> tuple[str, int | None]:
    """(message type, robot id or None) of a protocol key of the run ``prefix``."""
    rest = key[len(prefix) + 1 :] if prefix and key.startswith(prefix + "/") else key
    if prefix and rest == key:
        raise Malformed(f"{key}: not under the run prefix {prefix!r}")
    for pattern, (mtype, per_robot) in KEYS.items():
        if m := re.fullmatch(pattern, rest):
            return mtype, int(m.group(1)) if per_robot else None
    raise Malformed(f"{key}: not a protocol key")


# ----------------------------------------------------------------------------- field checks
def _int(d: dict, name: str, lo: int = 0, hi: int = 2**63 - 1) -> int:
    v = d[name]
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise Malformed(f"{name} = {v!r} is not an integer in [{lo}, {hi}]")
    return v


def _float(v: object, name: str, lo: float = -math.inf, nan: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise Malformed(f"{name} = {v!r} is not a number")
    v = float(v)
    if not (math.isfinite(v) or (nan and math.isnan(v))) or v < lo:
        raise Malformed(f"{name} = {v} is out of range")
    return v


def _vector(d: dict, name: str, n: int, nan: bool = False) -> list[float]:
    v = d[name]
    if not isinstance(v, list) or len(v) != n:
        raise Malformed(f"{name} is not a vector of {n}")
    return [_float(x, name, nan=nan) for x in v]


def _f64(d: dict, name: str, *shape: int) -> np.ndarray:
    v = d[name]
    if not isinstance(v, bytes) or len(v) != 8 * math.prod(shape):
        raise Malformed(f"{name} is not {math.prod(shape)} float64")
    a = np.frombuffer(v, dtype="<f8").reshape(shape)
    if not np.isfinite(a).all():
        raise Malformed(f"{name} holds a non-finite value")
    return a


def _ints(v: object, name: str, n: int | None = None) -> list[int]:
    if not isinstance(v, list) or (n is not None and len(v) != n) or len(v) > 65536:
        raise Malformed(f"{name} is not a list of integers")
    return [_int({name: x}, name) for x in v]


def _choice(d: dict, name: str, allowed: tuple[str, ...]) -> str:
    if d[name] not in allowed:
        raise Malformed(f"{name} = {d[name]!r} is not one of {allowed}")
    return d[name]


# --------------------------------------------------------------------------------- beliefs
def _zstd_exact(data: bytes, size: int) -> bytes:
    if zstandard.frame_content_size(data) not in (-1, size):
        raise Malformed("zstd frame declares the wrong size")
    raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if len(raw) != size:
        raise Malformed("zstd frame of the wrong size")
    return raw


def _logkl_depths(q: np.ndarray, s0: float) -> np.ndarray:
    d_s, u_s = K * np.log(C / s0), K / s0 - K / C
    return np.where(q <= u_s, -K * np.log1p(-np.minimum(q, u_s) * s0 / K), d_s + (q - u_s) * C)


def log_belief(d: dict, ny: int, nx: int) -> np.ndarray:
    """The (ny·nx,) log-belief of a belief map's codec fields, row-major (−inf: probability zero)."""
    n, lmin, lmax, enc = ny * nx, _float(d["lmin"], "lmin"), _float(d["lmax"], "lmax"), d["enc"]
    if enc == "raw-f32":
        if len(d["data"]) != 4 * n:
            raise Malformed("raw-f32 data of the wrong size")
        return np.frombuffer(d["data"], dtype="<f4").astype(np.float64)
    if enc == "logkl-zstd":
        w, s0 = _int(d, "width", 2, 4), _float(d["step0"], "step0", lo=2.0**-30)
        planes = np.frombuffer(_zstd_exact(d["data"], w * n), dtype=np.uint8).reshape(w, n)
        z = planes.T.copy().view(f"<u{w}").reshape(-1).astype(np.int64)
        e = np.where(z % 2 == 0, z // 2, -(z + 1) // 2).reshape(ny, nx)
        v = np.cumsum(np.cumsum(e, axis=0), axis=1).reshape(-1)  # the planar predictor inverted
        if v.min() < 0 or v.max() > 2**22:
            raise Malformed("logkl-zstd level out of [0, 2^22]")
        out = np.full(n, -np.inf)
        out[v > 0] = lmax - _logkl_depths((v[v > 0] - 1).astype(np.float64), s0)
        return out
    if enc not in LEVELS:
        raise Malformed(f"unknown belief codec {enc!r}")
    levels, dtype = LEVELS[enc]
    q = np.frombuffer(_zstd_exact(d["data"], np.dtype(dtype).itemsize * n), dtype=dtype)
    out = lmin + q.astype(np.float64) * ((lmax - lmin) / levels)
    out[q == levels + 1] = -np.inf
    return out


def _belief(d: dict, grid: Grid) -> dict:
    shape = d["shape"]
    if shape != list(grid.shape) or abs(_float(d["cell_m"], "cell_m", lo=0.0) - grid.cell_m) > 1e-9:
        raise Malformed(f"belief grid {shape} x {d['cell_m']} m is not the recording's")
    got = log_belief(d, *grid.shape)
    if np.isnan(got).any() or np.isposinf(got).any() or not np.isfinite(got).any():
        raise Malformed("belief with NaN, +inf or no finite cell")
    log_b = got.reshape(grid.shape)
    if np.isfinite(log_b[~grid.candidates]).any():
        raise Malformed("belief gives probability to a cell that is not a candidate")
    return {
        "iteration": _int(d, "iteration"),
        "pose": _vector(d, "pose", 3),
        "enc": d["enc"],
        "log_belief": log_b,
    }


# ------------------------------------------------------------------------------ the others
def _report(d: dict) -> dict:
    n = _int(d, "n_credible", hi=2**20)
    out = {"iteration": _int(d, "iteration"), "credible": _ints(d["credible"], "credible", n)}
    if not isinstance(d["declared"], bool):
        raise Malformed("declared is not a boolean")
    out["estimate"] = _vector(d, "estimate", 2)
    for name in ("measurements", "bytes_sent", "dropped", "malformed", "late"):
        out[name] = _int(d, name)
    out["linkloss"] = d.get("linkloss", [])
    return out


def _result(d: dict) -> dict:
    m, s = _int(d, "robots", 1, MAX_ROBOT), _int(d, "steps", 1, 2**20)
    return {
        "ticks": _int(d, "ticks"),
        "source": _vector(d, "source", 2),
        "path": _f64(d, "path", m),
        "collisions": _ints(d["collisions"], "collisions", m),
        "trajectories": _f64(d, "trajectories", s, m, 3),
    }


def _clock(d: dict) -> dict:
    if not isinstance(d["done"], bool) or not isinstance(d["expect"], dict):
        raise Malformed("clock's done or expect of the wrong type")
    expect = {}
    for r, seqs in d["expect"].items():
        if not re.fullmatch(ROBOT_ID, r):
            raise Malformed(f"expect key {r!r} is not a robot id")
        expect[int(r)] = _ints(seqs, "expect")
    alive = _ints(d["alive"], "alive")
    if alive != sorted(alive):
        raise Malformed("alive is not ascending")
    readings = d.get("readings", {})
    for rd in readings.values():
        k = _int(rd, "n", hi=2**20)
        _vector(rd, "pose", 3), _f64(rd, "t", k), _f64(rd, "positions", k, 2), _f64(rd, "conc", k)
    return {
        "tick": _int(d, "tick"),
        "mode": _choice(d, "mode", ("lockstep", "realtime")),
        "done": d["done"],
        "alive": alive,
        "expect": expect,
        "readings": readings,
    }


def _fields(mtype: str, d: dict, grid: Grid) -> dict:
    if mtype == "belief":
        return _belief(d, grid)
    if mtype == "state":
        goal = _vector(d, "goal", 2, nan=True)  # a NaN coordinate, one or both: no goal (§3, state)
        goal = None if any(math.isnan(g) for g in goal) else goal
        status = _choice(d, "status", STATUSES)
        return {"iteration": _int(d, "iteration"), "pose": _vector(d, "pose", 3), "goal": goal, "status": status}
    if mtype == "cmd":
        return {
            "tick": _int(d, "tick", lo=-1),
            "cmd": _vector(d, "cmd", 2),
            "status": _choice(d, "status", STATUSES),
            "sent": _ints(d["sent"], "sent"),
        }
    if mtype == "meas":
        n = _int(d, "n", hi=2**20)
        return {
            "iteration": _int(d, "iteration"),
            "positions": _f64(d, "positions", n, 2),
            "values": _f64(d, "values", n),
        }
    if mtype == "linkloss":
        return {name: d[name] for name in ("default", "links", "partitions", "burst")}
    return {"clock": _clock, "report": _report, "result": _result}[mtype](d)


def decode(key: str, payload: bytes, grid: Grid, prefix: str = "") -> dict:
    """The header and fields of one payload received on ``key``; raises Malformed."""
    mtype, key_robot = key_type(key, prefix)
    d = msgpack.unpackb(payload, raw=False)
    if not isinstance(d, dict) or not all(isinstance(k, str) for k in d):
        raise Malformed(f"{key}: not a map with string keys")
    try:
        if type(d["v"]) is not int or d["v"] != 1 or d["type"] != mtype:
            raise Malformed(f"v={d['v']!r} type={d['type']!r} on a {mtype} key")
        sender = _int(d, "sender", TOOL, MAX_ROBOT)
        wanted = {"clock": WORLD, "result": WORLD, "linkloss": TOOL}.get(mtype, key_robot)
        if sender != wanted:
            raise Malformed(f"sender {sender}, expected {wanted}")
        out = {
            "key": key,
            "type": mtype,
            "sender": sender,
            "seq": _int(d, "seq"),
            "stamp_ns": _int(d, "stamp_ns"),
            "t_sim": _float(d["t_sim"], "t_sim", lo=0.0),
            "keys": list(d),  # the map's keys in the order they were written
        }
        out.update(_fields(mtype, d, grid))
    except KeyError as exc:
        raise Malformed(f"{key}: field {exc} is missing") from None
    except Malformed as exc:
        raise Malformed(f"{key}: {exc}") from None
    return out


def probabilities(log_b: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """The normalised probability of each candidate, in row-major order (§3, belief)."""
    lc = log_b[candidates]
    p = np.exp(lc - lc.max())
    return p / p.sum()
