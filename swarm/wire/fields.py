"""The checks of one decoded field (docs/protocol.md §2–§3), and the encodings they invert.

Each check reads field ``name`` of a decoded map and returns its value, or raises a
``ProtocolError`` naming the key and the sender; they trust nothing about the value's type."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from swarm.wire.errors import ProtocolError
from swarm.wire.limits import MAX_SEQS


def check_float(d: dict, name: str, key: str, sender: object, lo: float = -math.inf) -> float:
    """A finite number ≥ ``lo`` (an integer is accepted, a boolean is not)."""
    v = d.get(name)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ProtocolError(key, sender, f"field {name!r} must be a number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v) or v < lo:
        raise ProtocolError(key, sender, f"field {name!r} = {v} is not finite or below {lo}")
    return v


def check_int(d: dict, name: str, key: str, sender: object, lo: int = 0, hi: int = 2**63 - 1) -> int:
    """An integer (not a boolean, not a float) in [lo, hi]."""
    v = d.get(name)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolError(key, sender, f"field {name!r} must be an integer, got {type(v).__name__}")
    if not lo <= v <= hi:
        raise ProtocolError(key, sender, f"field {name!r} = {v} is outside [{lo}, {hi}]")
    return v


def check_vector(d: dict, name: str, n: int, key: str, sender: object, allow_nan: bool = False) -> np.ndarray:
    """A list of ``n`` finite numbers (NaN too with ``allow_nan``), as float64."""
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


def check_array(d: dict, name: str, shape: tuple[int, ...], key: str, sender: object) -> np.ndarray:
    """A little-endian float64 array sent as bytes, of a known shape, finite."""
    v = d.get(name)
    size = int(np.prod(shape))
    if not isinstance(v, bytes) or len(v) != 8 * size:
        raise ProtocolError(key, sender, f"field {name!r} must be {8 * size} bytes of float64 {shape}")
    a = np.frombuffer(v, dtype="<f8").astype(np.float64).reshape(shape)
    if not np.isfinite(a).all():
        raise ProtocolError(key, sender, f"field {name!r} holds a non-finite value")
    return a


def check_seqs(v: object, name: str, key: str, sender: object) -> tuple[int, ...]:
    """A list of at most MAX_SEQS non-negative integers (``v`` is the field's value)."""
    if not isinstance(v, (list, tuple)) or len(v) > MAX_SEQS:
        raise ProtocolError(key, sender, f"field {name!r} must be a list of at most {MAX_SEQS} sequence numbers")
    if any(isinstance(x, bool) or not isinstance(x, int) or x < 0 for x in v):
        raise ProtocolError(key, sender, f"field {name!r} must hold non-negative integers")
    return tuple(v)


def f64_bytes(a: Any) -> bytes:
    """An array as the bytes ``check_array`` reads: float64 little-endian, row-major."""
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def floats(v: Any, n: int | None = None) -> list[float]:
    """The first ``n`` elements (all with None) of a sequence, as the floats of a vector field."""
    return [float(x) for x in (v if n is None else v[:n])]
