"""Shared by the wire tests: a small grid, one message of every type, raw msgpack helpers
(the tests craft payloads by hand, outside the Wire), and the contract's invariants."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import msgpack
import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from swarm.wire import (
    BELIEF_CODECS,
    SCHEMA_VERSION,
    TOOL_SENDER,
    WORLD_SENDER,
    BeliefMessage,
    BodyTruth,
    ClockMessage,
    CommandMessage,
    DriveCommand,
    GasAnswer,
    GasQuery,
    GasReadings,
    Keys,
    LinkBurst,
    LinkLossMessage,
    LinkLossSpec,
    MeasurementsMessage,
    Odometry,
    Partition,
    ProtocolError,
    RecoverRequest,
    RelayMessage,
    ReportMessage,
    SenseReply,
    SenseRequest,
    StateMessage,
    WindReadings,
    Wire,
    WorldResult,
    encode_log_belief,
)

ROOT = Path(__file__).resolve().parents[2]
FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# a small grid with an obstacle block, so some cells are not candidates
FREE = np.ones((6, 10), dtype=bool)
FREE[2:4, 3:6] = False
FREE[0, 0] = False
N_CAND = int(FREE.sum())
CELL_M = 0.2
STAMP_NS = 1_700_000_000_123_456_789
# docs/protocol.md §4 promises every logkl-zstd message KL(b ‖ b̂) ≤ 8·10⁻⁷ nats: tests assert the
# bound itself, not the implementation's KL_TARGET (test_protocol_doc checks the document says so)
DOCUMENTED_LOGKL_KL = 8e-7

TYPES_ON = {
    "belief": (BeliefMessage,),
    "meas": (MeasurementsMessage,),
    "state": (StateMessage,),
    "cmd": (CommandMessage,),
    "clock": (ClockMessage,),
    "sense": (SenseRequest, SenseReply),
    "report": (ReportMessage,),
    "result": (WorldResult,),
    "linkloss": (LinkLossMessage,),
    "recover": (RecoverRequest,),
    "relay": (RelayMessage,),
    "drive": (DriveCommand,),
    "odom": (Odometry,),
    "gas": (GasReadings,),
    "wind": (WindReadings,),
    "truth": (BodyTruth,),
    "gas_at": (GasQuery, GasAnswer),
}


def make_wire(codec: str = "logu16-zstd", keys: Keys | None = None, free=FREE, cell_m=CELL_M) -> Wire:
    return Wire(free, cell_m, codec, keys=keys or Keys(), clock=lambda: STAMP_NS)


def smooth_log_belief(rng: np.random.Generator, shape, span_nats: float, free=None) -> np.ndarray:
    """A realistic log-belief over the grid: a few Gaussian bumps in log space, scaled so its
    finite range is ``span_nats``; flat over the candidates of ``free`` (all cells if None)."""
    ny, nx = shape
    yy, xx = np.mgrid[0:ny, 0:nx].astype(float)
    field = np.zeros(shape)
    for _ in range(rng.integers(1, 4)):
        cy, cx = rng.uniform(0, ny), rng.uniform(0, nx)
        s = rng.uniform(0.1, 0.5) * max(ny, nx)
        field += rng.uniform(0.3, 1.0) * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * s * s))
    field += 0.02 * rng.standard_normal(shape)  # estimator roughness
    flat = field.reshape(-1) if free is None else field.reshape(-1)[np.asarray(free).reshape(-1)]
    return (flat - flat.max()) / (flat.max() - flat.min()) * span_nats


def messages(rng: np.random.Generator | None = None) -> dict[str, object]:
    """One message of every type (senders 2 / the world), with non-trivial content."""
    rng = rng or np.random.default_rng(0)
    log_b = smooth_log_belief(rng, FREE.shape, 30.0, FREE)
    log_b[[1, 7]] = -np.inf
    k = 7
    return {
        "belief": BeliefMessage(2, 11, 12.4, 3, np.array([1.25, 0.5, -2.75]), log_b),
        "meas": MeasurementsMessage(2, 12, 12.6, 3, rng.uniform(0, 5, (k, 2)), rng.uniform(0.1, 4.9, k)),
        "state": StateMessage(2, 13, 13.0, 3, np.array([1.0, 2.0, 0.1]), np.array([3.5, 0.25]), "searching"),
        "cmd": CommandMessage(2, 14, 13.2, 66, np.array([0.27, -1.5]), "declared", (11, 12, 13)),
        "clock": ClockMessage(
            WORLD_SENDER, 15, 13.4, 67, "lockstep", {0: (4, 5), 1: (), 2: (11, 12, 13)}, False, (0, 2)
        ),
        "sense_req": SenseRequest(2, 16, 13.4, 67),
        "sense": SenseReply(
            WORLD_SENDER,
            17,
            13.4,
            67,
            2,
            np.array([1.0, 2.0, 0.1]),
            np.linspace(13.2, 13.4, 5),
            rng.uniform(0, 5, (5, 2)),
            rng.uniform(0, 100, 5),
        ),
        "report": ReportMessage(
            2,
            18,
            90.0,
            29,
            True,
            np.array([4.1, 1.3]),
            1.75,
            450,
            123456,
            3,
            1,
            2,
            (0.75, 2.5, 9.125),
            recovery_requests=4,
            recovery_replies=3,
            recovery_bytes=2048,
            share_timeouts=1,
            linkloss_applied=((12.5, LinkLossSpec(0.3, {"0->2": 0.5})),),
            model_fit=0.8125,
            wind_fit=-0.25,
        ),
        "result": WorldResult(
            WORLD_SENDER,
            19,
            90.0,
            450,
            np.array([4.0, 1.2]),
            np.array([10.5, 11.0, 9.25]),
            np.array([0, 2, 1]),
            rng.uniform(0, 5, (4, 3, 3)),
        ),
        "linkloss": LinkLossMessage(
            TOOL_SENDER,
            20,
            0.0,
            LinkLossSpec(
                0.1,
                {"0->2": 0.5, "*->1": 0.25, "2->*": 1.0},
                (Partition((1, 2), 60.0, 120.5),),
                LinkBurst(0.1, 0.5, 0.9),
            ),
        ),
        "recover": RecoverRequest(2, 21, 13.6, 0, "meas", 3),
        "relay": RelayMessage(2, 29, 13.9, 0, "belief", 2, b"\x93\x01\x02\x03"),
        # the driver layer (docs/protocol.md §8)
        "drive": DriveCommand(2, 22, 13.7, np.array([0.2, -0.5])),
        "odom": Odometry(2, 23, 13.75, np.array([1.0, 2.0, 0.1]), np.diag([1e-4, 1e-4, 4e-4]) + 1e-5),
        "gas": GasReadings(2, 24, 13.8, "ohm", np.array([12.8, 13.3, 13.8]), rng.uniform(300.0, 500.0, 3)),
        "wind": WindReadings(2, 25, 13.8, np.array([13.3, 13.8]), rng.uniform(-0.5, 0.5, (2, 2))),
        "truth": BodyTruth(2, 26, 13.8, np.array([1.01, 1.98, 0.11]), 6.25, 2),
        "gas_req": GasQuery(2, 27, 13.8, rng.uniform(0, 5, (2, 2))),
        "gas_at": GasAnswer(WORLD_SENDER, 28, 13.8, 2, rng.uniform(0, 100, 2), rng.uniform(-0.5, 0.5, (2, 2))),
    }


def unpack(payload: bytes) -> dict:
    return msgpack.unpackb(payload, raw=False, strict_map_key=False)


def pack(d: dict) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def header(mtype: str, sender: int, **fields) -> dict:
    d = {"v": SCHEMA_VERSION, "type": mtype, "sender": sender, "seq": 1, "stamp_ns": STAMP_NS, "t_sim": 1.0}
    d.update(fields)
    return d


def belief_fields(free=FREE, full=None, codec="logu16-zstd", **override) -> dict:
    if full is None:
        full = np.full(free.size, -np.inf)
        full[free.reshape(-1)] = smooth_log_belief(np.random.default_rng(1), free.shape, 25.0, free)
    d = header(
        "belief",
        2,
        iteration=1,
        pose=[0.0, 0.0, 0.0],
        shape=list(free.shape),
        cell_m=CELL_M,
        **encode_log_belief(full, codec, free.shape),
    )
    d.update(override)
    return d


def check_decode(wire: Wire, key: str, payload) -> object | None:
    """Decode; anything but a message of a type that belongs on ``key`` or a ProtocolError fails
    the test. A decoded message must also satisfy the contract's invariants."""
    try:
        msg = wire.decode(key, payload)
    except ProtocolError as exc:
        assert exc.key == str(key)
        return None
    kind = wire.keys.kind(key)
    assert isinstance(msg, TYPES_ON[kind]), (kind, type(msg))
    rid = wire.keys.robot_id(key)
    if isinstance(msg, (ClockMessage, SenseReply, WorldResult, GasAnswer)):
        assert msg.sender == WORLD_SENDER
    elif isinstance(msg, LinkLossMessage):
        assert msg.sender == TOOL_SENDER
    elif isinstance(msg, RecoverRequest):
        assert 0 <= msg.sender != rid == msg.peer
        assert msg.kind in ("belief", "meas") and msg.iteration >= 0
    else:
        assert msg.sender == rid
    assert msg.seq >= 0 and math.isfinite(msg.t_sim) and msg.t_sim >= 0
    if isinstance(msg, BeliefMessage):
        assert msg.log_belief.shape == (int(wire.free.sum()),)
        assert not np.isnan(msg.log_belief).any() and not (msg.log_belief == np.inf).any()
        assert np.isfinite(msg.log_belief).any()
        assert np.isfinite(msg.pose).all()
    if isinstance(msg, StateMessage):
        assert np.isfinite(msg.pose).all() and not np.isinf(msg.goal_xy).any()
    if isinstance(msg, ClockMessage):
        assert all(isinstance(r, int) and r >= 0 for r in msg.alive)
    if isinstance(msg, ReportMessage):
        assert len(msg.latency_ms) in (0, 3) and all(math.isfinite(v) for v in msg.latency_ms)
    if isinstance(msg, LinkLossMessage):
        sp = msg.spec
        assert 0 <= sp.default <= 1 and all(0 <= v <= 1 for v in sp.links.values())
        assert all(0 <= q.start_s < q.end_s for q in sp.partitions)
    for name in (
        "positions_m",
        "values",
        "sample_t_s",
        "concentration_ppm",
        "trajectories",
        "path_m",
        "command",
        "estimate_xy",
        "source_xy",
    ):
        if hasattr(msg, name):
            assert np.isfinite(getattr(msg, name)).all(), name
    return msg


def kl(p_log: np.ndarray, q_log: np.ndarray) -> float:
    """KL(p‖q) in nats of two log-beliefs after normalising each."""
    p = np.exp(p_log - p_log.max())
    p /= p.sum()
    q = np.exp(q_log - q_log.max())
    q /= q.sum()
    m = p > 0
    return float(np.sum(p[m] * (np.log(p[m]) - np.log(q[m]))))


def assert_same(a, b) -> None:
    """Field-by-field equality, exact for float64 (NaN equal to NaN, for the state's goal)."""
    assert type(a) is type(b)
    for name, va in vars(a).items():
        vb = getattr(b, name)
        if isinstance(va, np.ndarray):
            assert np.array_equal(np.asarray(va, dtype=float), np.asarray(vb, dtype=float), equal_nan=True), name
        elif isinstance(va, float):
            assert va == vb, name
        elif isinstance(va, dict):
            assert {int(k): tuple(v) for k, v in va.items()} == vb, name
        elif isinstance(va, tuple):
            assert tuple(va) == vb, name
        else:
            assert va == vb, name


def clock_with_readings() -> ClockMessage:
    m = messages()
    sense = m["sense"]
    other = SenseReply(
        WORLD_SENDER, 15, 13.4, 67, 0, np.array([3.0, 1.0, -0.5]), np.zeros(0), np.zeros((0, 2)), np.zeros(0)
    )
    return replace(m["clock"], readings={2: replace(sense, seq=15), 0: other})


# the scalar values the fuzz tests put in a message's fields (test_wire, test_delta)
FUZZ_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),
    st.integers(-3, 70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-320, 1e308, -1e308]),
    st.text(max_size=12),
    st.binary(max_size=64),
    st.sampled_from(["searching", "declared", "lockstep", "realtime", *BELIEF_CODECS]),
)
