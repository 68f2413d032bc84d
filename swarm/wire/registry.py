"""The protocol's message types, one ``MessageSpec`` each (docs/protocol.md §3): the fields are
listed in the order they are written; ``check_order`` is the order a decoder checks them in.
``DEFAULT_REGISTRY`` is what every ``Wire`` speaks unless given another."""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm.wire.codecs import decode_log_belief, encode_log_belief
from swarm.wire.delta import decode_delta, encode_delta
from swarm.wire.errors import ProtocolError
from swarm.wire.fields import check_float, check_int, check_seqs, check_vector, floats
from swarm.wire.keys import (
    BELIEF_KEY,
    CLOCK_KEY,
    CMD_KEY,
    DRIVE_KEY,
    GAS_AT_KEY,
    GAS_KEY,
    LINKLOSS_KEY,
    MEAS_KEY,
    ODOM_KEY,
    RECOVER_KEY,
    RELAY_KEY,
    REPORT_KEY,
    RESULT_KEY,
    SENSE_KEY,
    STATE_KEY,
    TRUTH_KEY,
    WIND_KEY,
    robot_number,
)
from swarm.wire.limits import MAX_PARTITIONS, MAX_ROBOTS, MAX_SAMPLES
from swarm.wire.linkspec import LinkBurst, LinkLossSpec, Partition
from swarm.wire.messages import (
    CLOCK_MODES,
    GAS_UNITS,
    RECOVER_KINDS,
    STATUSES,
    BeliefDelta,
    BeliefMessage,
    BodyTruth,
    ClockMessage,
    CommandMessage,
    DriveCommand,
    GasAnswer,
    GasQuery,
    GasReadings,
    LinkLossMessage,
    MeasurementsMessage,
    Odometry,
    RecoverRequest,
    RelayMessage,
    ReportMessage,
    SenseReply,
    SenseRequest,
    StateMessage,
    WindReadings,
    WorldResult,
)
from swarm.wire.spec import (
    KEY_ROBOT,
    PEER,
    TOOL,
    WORLD,
    Context,
    Field,
    MessageSpec,
    Registry,
    boolean,
    check_fields,
    choice,
    count,
    f64_array,
    int_list,
    integer,
    number,
    optional,
    put_fields,
    seq_list,
    vector,
)


# ------------------------------------------------------------------------------------ belief
def _belief_shape() -> Field:
    def get(d: dict, c: Context) -> list | tuple:
        shape, ours = d.get("shape"), list(c.wire.free.shape)
        if not isinstance(shape, (list, tuple)) or list(shape) != ours:
            raise ProtocolError(c.key, c.sender, f"belief grid shape {shape!r} differs from ours {ours}")
        return shape

    return Field("shape", None, lambda m, w: {"shape": list(w.free.shape)}, get)


def _belief_cell() -> Field:
    def get(d: dict, c: Context) -> float:
        cell = check_float(d, "cell_m", c.key, c.sender)
        if abs(cell - c.wire.cell_size_m) > 1e-9:
            raise ProtocolError(c.key, c.sender, f"belief cell size {cell} m differs from ours {c.wire.cell_size_m} m")
        return cell

    return Field("cell_m", None, lambda m, w: {"cell_m": w.cell_size_m}, get)


def _belief_data() -> Field:
    """The codec's fields (§4): the belief over the full grid, −inf off the candidates."""

    def put(m: BeliefMessage, w: Any) -> dict:
        if m.delta is not None:
            return {}  # a delta belief carries its delta's fields instead (§4.1)
        full = np.full(w.free.size, -np.inf)
        full[w.free.reshape(-1)] = m.log_belief
        return encode_log_belief(full, w.belief_codec, w.free.shape)

    def get(d: dict, c: Context) -> np.ndarray:
        if "ref" in d:
            return np.zeros(0)  # a delta: its receiver rebuilds the belief from its reference
        free = c.wire.free
        full = decode_log_belief(d, free.size, c.key, c.sender, free.shape)
        flat_free = free.reshape(-1)
        if np.any(np.isfinite(full[~flat_free])):
            raise ProtocolError(c.key, c.sender, "belief gives probability to cells that are not candidates")
        return full[flat_free]

    return Field("log_belief", "log_belief", put, get)


def _belief_ref() -> Field:
    """Optional (absent: a whole belief, −1): the sender's earlier iteration a delta is against."""

    def get(d: dict, c: Context) -> int:
        if "ref" not in d:
            return -1
        ref = check_int(d, "ref", c.key, c.sender)
        iteration = check_int(d, "iteration", c.key, c.sender)
        if ref >= iteration:
            raise ProtocolError(c.key, c.sender, f"delta of iteration {iteration} against a later one ({ref})")
        return ref

    return Field("ref", "ref", lambda m, w: {} if m.ref < 0 else {"ref": int(m.ref)}, get)


def _belief_delta() -> Field:
    """A delta belief's ``offset``, ``step0``, ``width`` and ``data`` (§4.1), there only with ``ref``."""

    def put(m: BeliefMessage, w: Any) -> dict:
        if m.delta is None:
            return {}
        if m.ref < 0:
            raise ValueError("a delta belief needs the iteration of its reference (ref)")
        return encode_delta(m.delta, w.free)

    def get(d: dict, c: Context) -> BeliefDelta | None:
        return decode_delta(d, c.wire.free, c.key, c.sender) if "ref" in d else None

    return Field("delta", "delta", put, get)


def _belief_acks() -> Field:
    """Optional (absent: none): robot id → the iteration of the latest belief of that robot the
    sender holds as a reference (§4.1)."""

    def put(m: BeliefMessage, w: Any) -> dict:
        return {"acks": {str(int(r)): int(i) for r, i in m.acks}} if m.acks else {}

    def get(d: dict, c: Context) -> tuple[tuple[int, int], ...]:
        raw = _robot_map(d.get("acks", {}), "field 'acks' must be a map of robot id to an iteration", c)
        acks = []
        for r, it in raw.items():
            rid = robot_number(r) if isinstance(r, str) else None
            if rid is None or rid > MAX_ROBOTS or type(it) is not int or not 0 <= it < 2**63:
                raise ProtocolError(c.key, c.sender, f"'acks' entry {r!r}: {it!r} is not a robot id and an iteration")
            acks.append((rid, it))
        return tuple(sorted(acks))

    return Field("acks", "acks", put, get)


BELIEF = MessageSpec(
    "belief",
    BeliefMessage,
    BELIEF_KEY,
    KEY_ROBOT,
    (
        integer("iteration"),
        vector("pose", 3),
        _belief_shape(),
        _belief_cell(),
        _belief_data(),
        _belief_ref(),
        _belief_delta(),
        _belief_acks(),
    ),
    check_order=("shape", "cell_m", "log_belief", "iteration", "pose", "ref", "delta", "acks"),
    needs_grid=True,
)

MEAS = MessageSpec(
    "meas",
    MeasurementsMessage,
    MEAS_KEY,
    KEY_ROBOT,
    (
        integer("iteration"),
        count("n", lambda m: m.values.size, hi=MAX_SAMPLES),
        f64_array("positions", "positions_m", lambda got: (got["n"], 2)),
        f64_array("values", "values", lambda got: (got["n"],)),
    ),
    check_order=("n", "iteration", "positions", "values"),
)

STATE = MessageSpec(
    "state",
    StateMessage,
    STATE_KEY,
    KEY_ROBOT,
    (
        integer("iteration"),
        vector("pose", 3),
        vector("goal", 2, "goal_xy", allow_nan=True),
        choice("status", STATUSES, "status"),
    ),
    check_order=("status", "iteration", "pose", "goal"),
)

CMD = MessageSpec(
    "cmd",
    CommandMessage,
    CMD_KEY,
    KEY_ROBOT,
    (integer("tick", lo=-1), vector("cmd", 2, "command"), choice("status", STATUSES, "status"), seq_list("sent")),
    check_order=("status", "tick", "cmd", "sent"),
)


# ---------------------------------------------------------------------- sensor readings
def _reading_wind() -> Field:
    """Optional, added to version 1 later (§3, sense): the world's wind at each sample, n × 2
    float64. Absent — an older sender, or a reading without wind (all NaN) — it decodes as
    (n, 2) NaN, "no anemometer reading"; present, it is finite like every bin."""
    inner = optional(f64_array("wind", "wind_mps", lambda got: (got["n"], 2)), None)

    def put(m: SenseReply, w: Any) -> dict:
        wind = np.asarray(m.wind_mps, dtype=float)
        missing = np.isnan(wind)
        if wind.size and missing.all():
            return {}
        if missing.any():
            raise ValueError("wind_mps is NaN in some samples only: a reading carries the wind of all or none")
        return inner.put(m, w)

    def get(d: dict, c: Context) -> np.ndarray:
        wind = inner.get(d, c)
        return np.full((c.got["n"], 2), np.nan) if wind is None else wind

    return Field(inner.name, inner.attr, put, get)


READING_FIELDS = (
    vector("pose", 3),
    count("n", lambda m: m.sample_t_s.size, hi=MAX_SAMPLES),
    f64_array("t", "sample_t_s", lambda got: (got["n"],)),
    f64_array("positions", "positions_m", lambda got: (got["n"], 2)),
    f64_array("conc", "concentration_ppm", lambda got: (got["n"],)),
    _reading_wind(),
)
READING_ORDER = ("n", "pose", "t", "positions", "conc", "wind")
"""A sensor reading's fields: a ``sense`` reply's, and each entry of a clock's ``readings``."""


def _reading(d: dict, c: Context, tick: int, robot: int, where: str) -> SenseReply:
    """One entry of a clock's ``readings`` (problems prefixed with ``where``)."""
    inner = Context(c.key, c.sender, c.key_robot, c.seq, c.t_sim, c.wire)
    try:
        got = check_fields(READING_FIELDS, READING_ORDER, d, inner)
    except ProtocolError as exc:
        raise ProtocolError(c.key, c.sender, f"{where}{exc.problem}") from None
    return SenseReply(
        c.sender, c.seq, c.t_sim, tick, robot, got["pose"], got["t"], got["positions"], got["conc"], got["wind"]
    )


def _key_robot_field(name: str, attr: str, what: str) -> Field:
    """A robot id that must be the one the key names (``what``: the message, for the error)."""

    def get(d: dict, c: Context) -> int:
        robot = check_int(d, name, c.key, c.sender, hi=MAX_ROBOTS)
        if robot != c.key_robot:
            raise ProtocolError(c.key, c.sender, f"{what} for robot {robot} on robot {c.key_robot}'s key")
        return robot

    return Field(name, attr, lambda m, w: {name: int(getattr(m, attr))}, get)


def _sense_robot() -> Field:
    return _key_robot_field("robot", "robot_id", "reply")


SENSE_REQ = MessageSpec("sense_req", SenseRequest, SENSE_KEY, KEY_ROBOT, (integer("tick"),))

SENSE = MessageSpec(
    "sense",
    SenseReply,
    SENSE_KEY,
    WORLD,
    (integer("tick"), _sense_robot(), *READING_FIELDS),
    check_order=("robot", "tick", *READING_ORDER),
    key_robot="robot_id",
)


# ------------------------------------------------------------------------------------ clock
def _robot_map(raw: object, problem: str, c: Context) -> dict:
    """A map keyed by robot id (at most MAX_ROBOTS entries; its keys are checked by the caller)."""
    if not isinstance(raw, dict) or len(raw) > MAX_ROBOTS:
        raise ProtocolError(c.key, c.sender, problem)
    return raw


def _clock_expect() -> Field:
    def get(d: dict, c: Context) -> dict[int, tuple[int, ...]]:
        expect = {}
        raw = _robot_map(d.get("expect"), "field 'expect' must be a map of robot id to sequence numbers", c)
        for r, seqs in raw.items():
            rid = robot_number(r) if isinstance(r, str) else None
            if rid is None:
                raise ProtocolError(c.key, c.sender, f"'expect' key {r!r} is not a robot id")
            expect[rid] = check_seqs(seqs, f"expect[{r}]", c.key, c.sender)
        return expect

    return Field(
        "expect",
        "expect",
        lambda m, w: {"expect": {str(int(r)): [int(s) for s in seqs] for r, seqs in m.expect.items()}},
        get,
    )


def _clock_readings() -> Field:
    """Optional: absent when there are none (§3, clock)."""

    def put(m: ClockMessage, w: Any) -> dict:
        if not m.readings:
            return {}
        return {"readings": {str(int(r)): put_fields(READING_FIELDS, rd, w) for r, rd in m.readings.items()}}

    def get(d: dict, c: Context) -> dict[int, SenseReply]:
        readings = {}
        raw = _robot_map(d.get("readings", {}), "field 'readings' must be a map of robot id to a reading", c)
        for r, fields_ in raw.items():
            rid = robot_number(r) if isinstance(r, str) else None
            if rid is None or not isinstance(fields_, dict):
                raise ProtocolError(c.key, c.sender, f"'readings' key {r!r} is not a robot id with a reading")
            readings[rid] = _reading(fields_, c, c.got["tick"], rid, f"readings[{r}].")
        return readings

    return Field("readings", "readings", put, get)


CLOCK = MessageSpec(
    "clock",
    ClockMessage,
    CLOCK_KEY,
    WORLD,
    (
        integer("tick"),
        choice("mode", CLOCK_MODES, "clock mode"),
        boolean("done"),
        seq_list("alive"),
        _clock_expect(),
        _clock_readings(),
    ),
    check_order=("mode", "expect", "done", "tick", "readings", "alive"),
    key_robot=None,
)


# ----------------------------------------------------------------------------------- report
def _latency() -> Field:
    def get(d: dict, c: Context) -> tuple[float, ...]:
        v = d.get("latency_ms")
        if not isinstance(v, list) or len(v) not in (0, 3):
            raise ProtocolError(c.key, c.sender, "field 'latency_ms' must be [] or [p50, p99, max]")
        return tuple(float(x) for x in check_vector(d, "latency_ms", len(v), c.key, c.sender))

    return Field("latency_ms", "latency_ms", lambda m, w: {"latency_ms": floats(m.latency_ms)}, get)


def _linkloss_applied() -> Field:
    """[[t_sim, specification], ...]: each link-loss specification the robot applied, and when."""

    def put(m: ReportMessage, w: Any) -> dict:
        return {
            "linkloss": [
                [float(t), _linkloss_put(LinkLossMessage(m.sender, 0, t, sp), w)] for t, sp in m.linkloss_applied
            ]
        }

    def get(d: dict, c: Context) -> tuple:
        v = d.get("linkloss")
        if (
            not isinstance(v, list)
            or len(v) > MAX_PARTITIONS
            or not all(isinstance(e, list) and len(e) == 2 for e in v)
        ):
            raise ProtocolError(c.key, c.sender, "field 'linkloss' must be a list of [t_sim, specification]")
        out = []
        for t, spec in v:
            if not isinstance(spec, dict):
                raise ProtocolError(c.key, c.sender, "field 'linkloss' holds a specification that is not a map")
            out.append((check_float({"t": t}, "t", c.key, c.sender, lo=0.0), _linkloss_get(spec, c)))
        return tuple(out)

    return Field("linkloss", "linkloss_applied", put, get)


def _radio_counts() -> Field:
    """Absent without a radio of limited range; else [unheard, relays, duplicates, air_bytes]."""

    def put(m: ReportMessage, w: Any) -> dict:
        return {"radio": [int(v) for v in m.radio]} if m.radio else {}

    def get(d: dict, c: Context) -> tuple[int, ...]:
        if "radio" not in d:
            return ()
        v = d["radio"]
        if not (isinstance(v, list) and len(v) == 4):
            raise ProtocolError(c.key, c.sender, "field 'radio' must be [unheard, relays, duplicates, air_bytes]")
        return tuple(check_int({"n": n}, "n", c.key, c.sender) for n in v)

    return Field("radio", "radio", put, get)


def _fit(name: str) -> Field:
    """Absent when the robot's method has no such fit; else a number in [-1, 1]."""

    def put(m: ReportMessage, w: Any) -> dict:
        value = getattr(m, name)
        return {} if value is None else {name: float(value)}

    def get(d: dict, c: Context) -> float | None:
        if name not in d:
            return None
        v = check_float(d, name, c.key, c.sender, lo=-1.0)
        if v > 1.0:
            raise ProtocolError(c.key, c.sender, f"field {name!r} = {v} is above 1")
        return v

    return Field(name, name, put, get)


REPORT = MessageSpec(
    "report",
    ReportMessage,
    REPORT_KEY,
    KEY_ROBOT,
    (
        integer("iteration"),
        boolean("declared"),
        vector("estimate", 2, "estimate_xy"),
        number("entropy", "final_entropy", lo=0.0),
        integer("measurements"),
        integer("bytes_sent"),
        integer("dropped", "messages_dropped"),
        integer("malformed", "messages_malformed"),
        integer("late", "messages_late"),
        _latency(),
        count("n_credible", lambda m: len(m.credible_cells), hi=MAX_SAMPLES),
        int_list("credible", "credible_cells", "n_credible"),
        optional(integer("belief_bytes"), 0),
        optional(integer("recovery_requests"), 0),
        optional(integer("recovery_replies"), 0),
        optional(integer("recovery_bytes"), 0),
        optional(integer("share_timeouts"), 0),
        optional(_linkloss_applied(), ()),
        _fit("model_fit"),
        optional(integer("bumps"), 0),
        _fit("wind_fit"),
        _radio_counts(),
    ),
    check_order=(
        "declared",
        "iteration",
        "estimate",
        "entropy",
        "measurements",
        "bytes_sent",
        "dropped",
        "malformed",
        "late",
        "latency_ms",
        "n_credible",
        "credible",
        "belief_bytes",
        "recovery_requests",
        "recovery_replies",
        "recovery_bytes",
        "share_timeouts",
        "linkloss",
        "model_fit",
        "bumps",
        "wind_fit",
        "radio",
    ),
)


# ----------------------------------------------------------------------------------- result
def _trajectories(m: WorldResult) -> np.ndarray:
    return np.asarray(m.trajectories, dtype=float)


def _as_float(v: object) -> np.ndarray:
    return np.asarray(v, dtype=float)


RESULT = MessageSpec(
    "result",
    WorldResult,
    RESULT_KEY,
    WORLD,
    (
        integer("ticks"),
        count("robots", lambda m: _trajectories(m).shape[1], lo=1, hi=MAX_ROBOTS),
        count("steps", lambda m: _trajectories(m).shape[0], lo=1, hi=MAX_SAMPLES),
        vector("source", 2, "source_xy"),
        f64_array("path", "path_m", lambda got: (got["robots"],)),
        int_list("collisions", "collisions", "robots"),
        f64_array("trajectories", "trajectories", lambda got: (got["steps"], got["robots"], 3), as_array=_as_float),
    ),
    check_order=("robots", "steps", "collisions", "ticks", "source", "path", "trajectories"),
    key_robot=None,
)


# --------------------------------------------------------------------------------- linkloss
def _linkloss_put(m: LinkLossMessage, w: Any) -> dict:
    sp = m.spec
    return {
        "default": float(sp.default),
        "links": {k: float(v) for k, v in sp.links.items()},
        "partitions": [[list(map(int, p.robots)), float(p.start_s), float(p.end_s)] for p in sp.partitions],
        "burst": None
        if sp.burst is None
        else [float(sp.burst.p_enter), float(sp.burst.p_leave), float(sp.burst.loss_bad)],
        # the radio (optional: a specification without a range is written as before it had one)
        **({} if sp.range_m is None else {"range_m": float(sp.range_m), "wall_factor": float(sp.wall_factor)}),
    }


def _linkloss_get(d: dict, c: Context) -> LinkLossSpec:
    key, sender = c.key, c.sender
    links, parts, burst = d.get("links"), d.get("partitions"), d.get("burst")
    if not isinstance(links, dict) or len(links) > MAX_ROBOTS or not all(isinstance(k, str) for k in links):
        raise ProtocolError(key, sender, "field 'links' must be a map of 'i->j' to probabilities")
    if not isinstance(parts, list) or len(parts) > MAX_PARTITIONS:
        raise ProtocolError(key, sender, "field 'partitions' must be a list of [robots, start_s, end_s]")
    try:
        partitions = []
        for p in parts:
            if not (isinstance(p, list) and len(p) == 3 and isinstance(p[0], list)):
                raise ValueError(f"partition {p!r} must be [robots, start_s, end_s]")
            robots = check_seqs(p[0], "partitions.robots", key, sender)
            partitions.append(
                Partition(
                    robots, check_float({"s": p[1]}, "s", key, sender), check_float({"e": p[2]}, "e", key, sender)
                )
            )
        if burst is not None:
            burst = LinkBurst(*check_vector({"burst": burst}, "burst", 3, key, sender))
        link_p = {k: check_float(links, k, key, sender) for k in links}
        radio = {}
        if "range_m" in d:
            radio = {
                "range_m": check_float(d, "range_m", key, sender, lo=0.0),
                "wall_factor": check_float(d, "wall_factor", key, sender, lo=0.0),
            }
        return LinkLossSpec(check_float(d, "default", key, sender), link_p, tuple(partitions), burst, **radio)
    except ValueError as exc:
        if isinstance(exc, ProtocolError):
            raise
        raise ProtocolError(key, sender, f"invalid link-loss specification: {exc}") from None


LINKLOSS = MessageSpec(
    "linkloss",
    LinkLossMessage,
    LINKLOSS_KEY,
    TOOL,
    (Field("spec", "spec", _linkloss_put, _linkloss_get),),
    key_robot=None,
)


# ---------------------------------------------------------------------------------- recover
def _recover_peer() -> Field:
    return _key_robot_field("peer", "peer", "request")


RECOVER = MessageSpec(
    "recover",
    RecoverRequest,
    RECOVER_KEY,
    PEER,
    (_recover_peer(), choice("kind", RECOVER_KINDS, "recovered kind"), integer("iteration")),
    check_order=("peer", "kind", "iteration"),
    key_robot="peer",
)
"""The query payload of a ``get`` on gsl/recover/<id>; the reply is the stored belief or meas
payload itself (docs/protocol.md §5.1)."""


# ------------------------------------------------------------------------------------ relay
def _relay_origin() -> Field:
    def get(d: dict, c: Context) -> int:
        origin = check_int(d, "origin", c.key, c.sender, 0, MAX_ROBOTS - 1)
        if origin == c.sender:
            raise ProtocolError(c.key, c.sender, "a robot relays its peers' shares, not its own")
        return origin

    return Field("origin", "origin", lambda m, w: {"origin": int(m.origin)}, get)


def _relay_payload() -> Field:
    def get(d: dict, c: Context) -> bytes:
        v = d.get("data")
        if not isinstance(v, bytes) or not v:
            raise ProtocolError(c.key, c.sender, "field 'data' must be the relayed payload (a non-empty bin)")
        return v

    return Field("data", "payload", lambda m, w: {"data": bytes(m.payload)}, get)


RELAY = MessageSpec(
    "relay",
    RelayMessage,
    RELAY_KEY,
    KEY_ROBOT,
    (
        _relay_origin(),
        choice("kind", RECOVER_KINDS, "relayed kind"),
        integer("hops", lo=1, hi=MAX_ROBOTS),
        _relay_payload(),
    ),
)
"""A peer's belief or measurement batch passed on verbatim; its receiver decodes ``data`` as on
``gsl/<kind>/<origin>`` (docs/protocol.md §5.2)."""


# ---------------------------------------------------------------- the driver layer (§8)
def _covariance() -> Field:
    """A 3 × 3 covariance: finite, symmetric (within 1e-9 of the largest entry), no negative variance."""
    inner = f64_array(
        "cov", "covariance", lambda got: (3, 3), as_array=lambda v: np.asarray(v, dtype=float).reshape(3, 3)
    )

    def get(d: dict, c: Context) -> np.ndarray:
        cov = inner.get(d, c)
        if np.any(np.diag(cov) < 0) or np.abs(cov - cov.T).max() > 1e-9 * max(1.0, np.abs(cov).max()):
            raise ProtocolError(c.key, c.sender, "field 'cov' is not a covariance (symmetric, variances >= 0)")
        return cov

    return Field(inner.name, inner.attr, inner.put, get)


def _increasing(inner: Field) -> Field:
    """``inner``, a (K,) array of times that must increase strictly."""

    def get(d: dict, c: Context) -> np.ndarray:
        t = inner.get(d, c)
        if t.size > 1 and np.any(np.diff(t) <= 0):
            raise ProtocolError(c.key, c.sender, f"field {inner.name!r}: reading times must increase strictly")
        return t

    return Field(inner.name, inner.attr, inner.put, get)


DRIVE = MessageSpec("drive", DriveCommand, DRIVE_KEY, KEY_ROBOT, (vector("cmd", 2, "command"),))

ODOM = MessageSpec(
    "odom", Odometry, ODOM_KEY, KEY_ROBOT, (vector("pose", 3), _covariance()), check_order=("pose", "cov")
)

GAS = MessageSpec(
    "gas",
    GasReadings,
    GAS_KEY,
    KEY_ROBOT,
    (
        choice("unit", GAS_UNITS, "gas unit"),
        count("n", lambda m: np.asarray(m.values).size, hi=MAX_SAMPLES),
        _increasing(f64_array("t", "sample_t_s", lambda got: (got["n"],))),
        f64_array("values", "values", lambda got: (got["n"],)),
    ),
    check_order=("unit", "n", "t", "values"),
)

WIND = MessageSpec(
    "wind",
    WindReadings,
    WIND_KEY,
    KEY_ROBOT,
    (
        count("n", lambda m: np.asarray(m.sample_t_s).size, hi=MAX_SAMPLES),
        _increasing(f64_array("t", "sample_t_s", lambda got: (got["n"],))),
        f64_array("wind", "wind_mps", lambda got: (got["n"], 2)),
    ),
    check_order=("n", "t", "wind"),
)

TRUTH = MessageSpec(
    "truth",
    BodyTruth,
    TRUTH_KEY,
    KEY_ROBOT,
    (vector("pose", 3), number("path", "path_m", lo=0.0), integer("collisions")),
    check_order=("pose", "path", "collisions"),
)

GAS_QUERY = MessageSpec(
    "gas_req",
    GasQuery,
    GAS_AT_KEY,
    KEY_ROBOT,
    (
        count("n", lambda m: np.asarray(m.positions_m).shape[0], hi=MAX_SAMPLES),
        f64_array("positions", "positions_m", lambda got: (got["n"], 2)),
    ),
    check_order=("n", "positions"),
)
"""The query payload of a ``get`` on gsl/world/gas/<id> (a simulated driver); the reply is a ``gas_at``."""

GAS_ANSWER = MessageSpec(
    "gas_at",
    GasAnswer,
    GAS_AT_KEY,
    WORLD,
    (
        _key_robot_field("robot", "robot_id", "answer"),
        count("n", lambda m: np.asarray(m.concentration_ppm).size, hi=MAX_SAMPLES),
        f64_array("conc", "concentration_ppm", lambda got: (got["n"],)),
        f64_array("wind", "wind_mps", lambda got: (got["n"], 2)),
    ),
    check_order=("robot", "n", "conc", "wind"),
    key_robot="robot_id",
)


SPECS = (
    BELIEF,
    MEAS,
    STATE,
    CMD,
    CLOCK,
    SENSE_REQ,
    SENSE,
    REPORT,
    RESULT,
    LINKLOSS,
    RECOVER,
    RELAY,
    DRIVE,
    ODOM,
    GAS,
    WIND,
    TRUTH,
    GAS_QUERY,
    GAS_ANSWER,
)
DEFAULT_REGISTRY = Registry(SPECS)
"""The message types of schema version 1."""
