"""The wire contract (swarm/protocol.py, DESIGN §4, docs/protocol.md): round trips, keys, every
check the decoder makes, fuzzing of every decoder, the belief codecs' loss, and the byte-level
spec's example decoder run against our encoder."""

from __future__ import annotations

import math
import re
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zstandard
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from swarm.protocol import (BELIEF_CODECS, KL_MAX_DEPTH_NATS, KL_STEP_CAP_NATS, KL_TARGET, LOGU8_CLIP_NATS, MAX_PAYLOAD_BYTES, MAX_ROBOTS, SCHEMA_VERSION, TOOL_SENDER,
                            WORLD_SENDER, BeliefMessage, ClockMessage, CommandMessage, Keys, LinkBurst, LinkLossMessage,
                            LinkLossSpec, MeasurementsMessage, Partition, ProtocolError, ReportMessage, SenseReply,
                            SenseRequest, StateMessage, Wire, WorldResult, decode_log_belief, encode_log_belief,
                            roundtrip_log_belief)

ROOT = Path(__file__).resolve().parents[2]
FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# a small grid with an obstacle block, so some cells are not candidates
FREE = np.ones((6, 10), dtype=bool)
FREE[2:4, 3:6] = False
FREE[0, 0] = False
N_CAND = int(FREE.sum())
CELL_M = 0.2
STAMP_NS = 1_700_000_000_123_456_789

TYPES_ON = {"belief": (BeliefMessage,), "meas": (MeasurementsMessage,), "state": (StateMessage,),
            "cmd": (CommandMessage,), "clock": (ClockMessage,), "sense": (SenseRequest, SenseReply),
            "report": (ReportMessage,), "result": (WorldResult,), "linkloss": (LinkLossMessage,)}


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
    field += 0.02 * rng.standard_normal(shape)        # estimator roughness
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
        "clock": ClockMessage(WORLD_SENDER, 15, 13.4, 67, "lockstep", {0: (4, 5), 1: (), 2: (11, 12, 13)}, False,
                              (0, 2)),
        "sense_req": SenseRequest(2, 16, 13.4, 67),
        "sense": SenseReply(WORLD_SENDER, 17, 13.4, 67, 2, np.array([1.0, 2.0, 0.1]), np.linspace(13.2, 13.4, 5),
                            rng.uniform(0, 5, (5, 2)), rng.uniform(0, 100, 5)),
        "report": ReportMessage(2, 18, 90.0, 29, True, np.array([4.1, 1.3]), 1.75, 450, 123456, 3, 1, 2,
                                (0.75, 2.5, 9.125)),
        "result": WorldResult(WORLD_SENDER, 19, 90.0, 450, np.array([4.0, 1.2]), np.array([10.5, 11.0, 9.25]),
                              np.array([0, 2, 1]), rng.uniform(0, 5, (4, 3, 3))),
        "linkloss": LinkLossMessage(TOOL_SENDER, 20, 0.0, LinkLossSpec(
            0.1, {"0->2": 0.5, "*->1": 0.25, "2->*": 1.0}, (Partition((1, 2), 60.0, 120.5),), LinkBurst(0.1, 0.5, 0.9))),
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
    d = header("belief", 2, iteration=1, pose=[0.0, 0.0, 0.0], shape=list(free.shape), cell_m=CELL_M,
               **encode_log_belief(full, codec, free.shape))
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
    if isinstance(msg, (ClockMessage, SenseReply, WorldResult)):
        assert msg.sender == WORLD_SENDER
    elif isinstance(msg, LinkLossMessage):
        assert msg.sender == TOOL_SENDER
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
    for name in ("positions_m", "values", "sample_t_s", "concentration_ppm", "trajectories", "path_m", "command",
                 "estimate_xy", "source_xy"):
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


# ------------------------------------------------------------------------------- round trips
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
    other = SenseReply(WORLD_SENDER, 15, 13.4, 67, 0, np.array([3.0, 1.0, -0.5]), np.zeros(0), np.zeros((0, 2)),
                       np.zeros(0))
    return replace(m["clock"], readings={2: replace(sense, seq=15), 0: other})


def test_clock_carries_each_robots_reading_for_the_tick():
    wire = make_wire()
    msg = clock_with_readings()
    back = wire.decode(wire.keys.clock, wire.encode(msg))
    assert sorted(back.readings) == [0, 2]
    for rid, reading in msg.readings.items():
        got = back.readings[rid]
        assert (got.sender, got.seq, got.tick, got.robot_id, got.t_sim) == (WORLD_SENDER, msg.seq, msg.tick, rid,
                                                                             msg.t_sim)
        for name in ("pose", "sample_t_s", "positions_m", "concentration_ppm"):
            assert np.array_equal(getattr(got, name), getattr(reading, name)), name
    assert "readings" not in unpack(wire.encode(messages()["clock"]))     # optional: absent when empty


@pytest.mark.parametrize("readings, match", [
    ([1, 2], "readings"), ({"x": {}}, "readings"), ({"01": {}}, "readings"), ({"2": 5}, "readings"),
    ({"2": {"pose": [0, 0, 0], "n": 2, "t": b"", "positions": b"", "conc": b""}}, r"readings\[2\]"),
    ({"2": {"pose": [0, 0], "n": 0, "t": b"", "positions": b"", "conc": b""}}, r"readings\[2\]"),
    ({"2": {"pose": [0, 0, 0], "n": 1, "t": np.array([1.0]).tobytes(), "positions": np.zeros(2).tobytes(),
            "conc": np.array([np.nan]).tobytes()}}, "non-finite"),
])
def test_malformed_clock_readings_are_protocol_errors(readings, match):
    wire = make_wire()
    d = unpack(wire.encode(messages()["clock"]))
    d["readings"] = readings
    with pytest.raises(ProtocolError, match=match):
        wire.decode(wire.keys.clock, pack(d))


@pytest.mark.parametrize("name", [n for n in messages() if n != "belief"])
def test_every_message_round_trips_exactly(name):
    wire = make_wire()
    msg = messages()[name]
    payload = wire.encode(msg, stamp_ns=STAMP_NS + 5)
    back = wire.decode(wire.key_for(msg), payload)
    assert_same(msg, back)
    assert wire.last_stamp_ns == STAMP_NS + 5


def test_encode_stamps_with_the_wire_clock_by_default():
    wire = make_wire()
    wire.decode(wire.key_for(messages()["state"]), wire.encode(messages()["state"]))
    assert wire.last_stamp_ns == STAMP_NS


def test_state_goal_may_be_nan_and_nowhere_else():
    wire = make_wire()
    st_msg = StateMessage(4, 1, 0.0, 0, np.array([1.0, 2.0, 0.0]), np.full(2, np.nan), "searching")
    back = wire.decode(wire.keys.state(4), wire.encode(st_msg))
    assert np.isnan(back.goal_xy).all()
    bad = {
        "state pose": StateMessage(4, 1, 0.0, 0, np.array([np.nan, 2.0, 0.0]), np.zeros(2), "searching"),
        "state goal +inf": StateMessage(4, 1, 0.0, 0, np.zeros(3), np.array([np.inf, 0.0]), "searching"),
        "t_sim": StateMessage(4, 1, np.nan, 0, np.zeros(3), np.zeros(2), "searching"),
        "belief pose": BeliefMessage(4, 1, 0.0, 0, np.array([0.0, np.nan, 0.0]), np.zeros(N_CAND)),
        "cmd": CommandMessage(4, 1, 0.0, 3, np.array([np.nan, 0.0]), "searching"),
        "meas": MeasurementsMessage(4, 1, 0.0, 0, np.zeros((2, 2)), np.array([1.0, np.nan])),
        "report": ReportMessage(4, 1, 0.0, 0, False, np.array([np.nan, 0.0]), 1.0, 0, 0, 0, 0),
        "report entropy": ReportMessage(4, 1, 0.0, 0, False, np.zeros(2), np.inf, 0, 0, 0, 0),
        "sense": SenseReply(WORLD_SENDER, 1, 0.0, 0, 4, np.zeros(3), np.zeros(2), np.zeros((2, 2)),
                            np.array([0.0, np.inf])),
        "result": WorldResult(WORLD_SENDER, 1, 0.0, 1, np.zeros(2), np.zeros(2), np.zeros(2, int),
                              np.full((2, 2, 3), np.nan)),
        "clock": ClockMessage(WORLD_SENDER, 1, np.inf, 0),
    }
    for what, msg in bad.items():
        with pytest.raises(ProtocolError, match="finite"):
            wire.decode(wire.key_for(msg), wire.encode(msg))
            pytest.fail(f"{what}: a non-finite value was accepted")


@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_belief_round_trips_within_the_codec_bound(codec):
    wire = make_wire(codec)
    msg = messages()["belief"]
    back = wire.decode(wire.keys.belief(2), wire.encode(msg))
    assert_same(BeliefMessage(msg.sender, msg.seq, msg.t_sim, msg.iteration, msg.pose, back.log_belief), back)
    a, b = msg.log_belief, back.log_belief
    finite = np.isfinite(a)
    assert np.array_equal(np.isfinite(b), finite)               # -inf stays -inf, nothing else becomes it
    lmax, lmin = a[finite].max(), a[finite].min()
    if codec == "raw-f32":
        assert np.array_equal(b[finite], a[finite].astype(np.float32).astype(float))
    elif codec == "logu16-zstd":
        assert np.abs(b[finite] - a[finite]).max() <= (lmax - lmin) / 65534 / 2 * (1 + 1e-9)
    elif codec == "logkl-zstd":
        assert kl(a, b) <= KL_TARGET
        assert np.abs(b[finite] - a[finite]).max() <= KL_STEP_CAP_NATS / 2 * (1 + 1e-9)
    else:
        lo = lmax - LOGU8_CLIP_NATS
        kept = finite & (a >= lo)
        assert np.abs(b[kept] - a[kept]).max() <= LOGU8_CLIP_NATS / 254 / 2 * (1 + 1e-9)
        assert np.all(b[finite & (a < lo)] == pytest.approx(lo))


@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_belief_encoding_sends_the_full_grid_with_minus_inf_off_the_candidates(codec):
    wire = make_wire(codec)
    d = unpack(wire.encode(messages()["belief"]))
    assert d["shape"] == [6, 10] and d["cell_m"] == CELL_M and d["enc"] == codec
    full = decode_log_belief(d, FREE.size)
    assert np.isneginf(full[~FREE.reshape(-1)]).all()


def test_belief_constant_over_the_candidates_round_trips():
    wire = make_wire()
    msg = BeliefMessage(0, 1, 0.0, 0, np.zeros(3), np.full(N_CAND, -math.log(N_CAND)))
    back = wire.decode(wire.keys.belief(0), wire.encode(msg))
    assert np.array_equal(back.log_belief, msg.log_belief)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_encoder_refuses_nan_or_plus_inf_beliefs(bad):
    log_b = np.zeros(N_CAND)
    log_b[3] = bad
    with pytest.raises(ValueError):
        make_wire().encode(BeliefMessage(0, 1, 0.0, 0, np.zeros(3), log_b))
    with pytest.raises(ValueError):
        make_wire().encode(BeliefMessage(0, 1, 0.0, 0, np.zeros(3), np.full(N_CAND, -np.inf)))


def test_encoder_handles_a_subnormal_log_range_without_nan_levels():
    with np.errstate(all="raise"):
        for log_b in ([0.0, 5e-324], [0.0, 1e-320, -np.inf]):
            out = decode_log_belief(encode_log_belief(np.array(log_b)), len(log_b))
            assert np.array_equal(np.isfinite(out), np.isfinite(log_b))
            assert np.allclose(out[np.isfinite(out)], 0.0)


# ------------------------------------------------------------------------------------ keys
def test_keys_without_prefix():
    k = Keys()
    assert [k.belief(3), k.meas(3), k.state(3), k.cmd(3), k.sense(3), k.alive(3), k.report(3)] == [
        "gsl/belief/3", "gsl/meas/3", "gsl/state/3", "gsl/robot/3/cmd", "gsl/world/sense/3", "gsl/alive/3",
        "gsl/report/3"]
    assert (k.clock, k.world_result, k.linkloss, k.everything) == (
        "gsl/world/clock", "gsl/world/result", "gsl/ctl/linkloss", "gsl/**")
    assert k.belief("*") == "gsl/belief/*"


def test_keys_with_prefix():
    k = Keys("lab/run7")
    assert k.belief(3) == "lab/run7/gsl/belief/3" and k.cmd(0) == "lab/run7/gsl/robot/0/cmd"
    assert k.clock == "lab/run7/gsl/world/clock" and k.everything == "lab/run7/gsl/**"


@pytest.mark.parametrize("prefix", ["", "lab/run7", "r"])
def test_robot_id_and_kind_of_every_key(prefix):
    k = Keys(prefix)
    per_robot = {"belief": k.belief, "meas": k.meas, "state": k.state, "cmd": k.cmd, "sense": k.sense,
                 "report": k.report}
    for kind, make in per_robot.items():
        for rid in (0, 7, 4096, 999999):
            assert k.robot_id(make(rid)) == rid
            assert k.kind(make(rid)) == kind
    assert k.robot_id(k.alive(5)) == 5 and k.kind(k.alive(5)) == "alive"
    for key, kind in ((k.clock, "clock"), (k.world_result, "result"), (k.linkloss, "linkloss")):
        assert k.kind(key) == kind and k.robot_id(key) is None


@pytest.mark.parametrize("prefix", ["", "lab/run7"])
@pytest.mark.parametrize("tail", [
    "gsl/belief/x", "gsl/belief/-1", "gsl/belief/+1", "gsl/belief/ 1", "gsl/belief/1.0", "gsl/belief/007",
    "gsl/belief/1234567", "gsl/belief/*", "gsl/belief/²", "gsl/belief/٣", "gsl/belief/3/extra", "gsl/belief",
    "gsl/robot/3", "gsl/robot/3/state", "gsl/world/sense", "gsl/world/clock/3", "gsl/other/3", "gsl", "",
    "gsl/world/clocks", "GSL/belief/3"])
def test_keys_outside_the_protocol(prefix, tail):
    k = Keys(prefix)
    key = f"{prefix}/{tail}" if prefix else tail
    assert k.robot_id(key) is None and k.kind(key) is None
    with pytest.raises(ProtocolError):
        make_wire(keys=k).decode(key, make_wire().encode(messages()["state"]))


def test_keys_of_another_run_are_not_ours():
    ours, theirs, bare = Keys("lab/run7"), Keys("lab/run8"), Keys()
    for key in (theirs.clock, theirs.world_result, theirs.linkloss, theirs.belief(1), bare.clock, bare.belief(1)):
        assert ours.kind(key) is None and ours.robot_id(key) is None
    for key in (ours.clock, ours.belief(1)):
        assert bare.kind(key) is None and bare.robot_id(key) is None
    wire = make_wire(keys=ours)
    clock = ClockMessage(WORLD_SENDER, 1, 0.0, 0)
    with pytest.raises(ProtocolError, match="not a key"):
        wire.decode(theirs.clock, wire.encode(clock))
    assert isinstance(wire.decode(ours.clock, wire.encode(clock)), ClockMessage)


@pytest.mark.parametrize("prefix", ["a/*", "/a", "a/", "a$b", "a?b", "a#", "**"])
def test_prefix_must_be_a_plain_key_path(prefix):
    with pytest.raises(ValueError):
        Keys(prefix)


def test_linkloss_key_carries_only_the_tools_link_loss_specification():
    wire = make_wire()
    with pytest.raises(ProtocolError, match="does not belong"):
        wire.decode(Keys().linkloss, pack(header("state", TOOL_SENDER)))
    back = wire.decode(Keys().linkloss, wire.encode(LinkLossMessage(TOOL_SENDER, 3, 0.0, LinkLossSpec())))
    assert back.spec == LinkLossSpec() and back.spec.lossless


@pytest.mark.parametrize("override", [
    {"default": 1.5}, {"default": -0.1}, {"default": None}, {"links": {"0->2": 2.0}}, {"links": {"0-2": 0.5}},
    {"links": {"a->b": 0.5}}, {"links": [["0->2", 0.5]]}, {"links": {3: 0.5}}, {"partitions": [[[1], 120.0, 60.0]]},
    {"partitions": [[[], 0.0, 1.0]]}, {"partitions": [[[-1], 0.0, 1.0]]}, {"partitions": [[1, 0.0, 1.0]]},
    {"partitions": [[[1], 0.0]]}, {"partitions": [[[1], 0.0, float("inf")]]}, {"partitions": {}},
    {"burst": [0.1, 0.5]}, {"burst": [0.1, 0.5, 1.5]}, {"burst": [0.1, float("nan"), 1.0]}, {"burst": "on"},
])
def test_link_loss_specifications_are_checked(override):
    wire = make_wire()
    d = unpack(wire.encode(messages()["linkloss"]))
    d.update(override)
    with pytest.raises(ProtocolError):
        wire.decode(Keys().linkloss, pack(d))


# ------------------------------------------------------------------------- decoder checks
def test_protocol_error_names_key_and_sender():
    wire = make_wire()
    payload = pack(header("state", 3, iteration=0, pose=[0.0, 0.0], goal=[0.0, 0.0], status="searching"))
    with pytest.raises(ProtocolError) as info:
        wire.decode("gsl/state/3", payload)
    assert info.value.key == "gsl/state/3" and info.value.sender == 3
    assert "gsl/state/3" in str(info.value) and "sender 3" in str(info.value) and "pose" in str(info.value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("name", list(messages()))
def test_a_robot_cannot_publish_on_another_robots_key(name):
    wire = make_wire()
    msg = messages()[name]
    payload = wire.encode(msg)
    kind = wire.keys.kind(wire.key_for(msg))
    if kind in ("clock", "result", "linkloss"):
        return
    for other in (0, 3, 4096):
        key = getattr(wire.keys, kind)(other)
        with pytest.raises(ProtocolError):
            wire.decode(key, payload)


@pytest.mark.parametrize("sender", [0, 2, TOOL_SENDER])
def test_only_the_world_sends_clock_sense_replies_and_results(sender):
    wire = make_wire()
    m = messages()
    forged = [ClockMessage(sender, 1, 0.0, 0),
              SenseReply(sender, 1, 0.0, 0, 2, np.zeros(3), np.zeros(0), np.zeros((0, 2)), np.zeros(0)),
              WorldResult(sender, 1, 0.0, 1, np.zeros(2), np.zeros(1), np.zeros(1, int), np.zeros((2, 1, 3)))]
    if sender != TOOL_SENDER:
        forged.append(LinkLossMessage(sender, 1, 0.0, LinkLossSpec(0.5)))
    for msg in forged:
        with pytest.raises(ProtocolError, match="may not publish"):
            wire.decode(wire.key_for(msg), wire.encode(msg))
    with pytest.raises(ProtocolError, match="may not publish"):
        wire.decode(wire.keys.linkloss, wire.encode(LinkLossMessage(WORLD_SENDER, 1, 0.0, LinkLossSpec(0.5))))
    # and the world is not a robot: it cannot send a robot's messages or sensor requests
    for name in ("belief", "meas", "state", "cmd", "sense_req", "report"):
        d = unpack(wire.encode(m[name]))
        d["sender"] = WORLD_SENDER
        with pytest.raises(ProtocolError, match="may not publish"):
            wire.decode(wire.key_for(m[name]), pack(d))


def test_sense_reply_must_be_for_the_robot_of_its_key():
    wire = make_wire()
    reply = messages()["sense"]
    with pytest.raises(ProtocolError, match="reply for robot 2"):
        wire.decode(wire.keys.sense(3), wire.encode(reply))


@pytest.mark.parametrize("v", [0, 2, -1, 2 ** 40, "1", 1.0, True, None, [1], b"\x01"])
def test_unsupported_versions_are_rejected(v):
    wire = make_wire()
    for msg in messages().values():
        d = unpack(wire.encode(msg))
        d["v"] = v
        with pytest.raises(ProtocolError, match="version"):
            wire.decode(wire.key_for(msg), pack(d))


def test_a_missing_version_is_rejected():
    wire = make_wire()
    d = unpack(wire.encode(messages()["state"]))
    del d["v"]
    with pytest.raises(ProtocolError, match="version"):
        wire.decode("gsl/state/2", pack(d))


def test_every_message_is_rejected_on_every_other_kind_of_key():
    wire = make_wire()
    keys = wire.keys
    for name, msg in messages().items():
        payload = wire.encode(msg)
        own = keys.kind(wire.key_for(msg))
        rid = msg.sender if msg.sender >= 0 else 2
        for kind, key in (("belief", keys.belief(rid)), ("meas", keys.meas(rid)), ("state", keys.state(rid)),
                          ("cmd", keys.cmd(rid)), ("sense", keys.sense(rid)), ("report", keys.report(rid)),
                          ("clock", keys.clock), ("result", keys.world_result), ("linkloss", keys.linkloss)):
            if kind == own:
                continue
            with pytest.raises(ProtocolError):
                wire.decode(key, payload)
                pytest.fail(f"{name} accepted on {key}")


@pytest.mark.parametrize("mtype", ["", "Belief", "beliefs", "sense_reply", 7, None, ["belief"]])
def test_unknown_message_types_are_rejected(mtype):
    d = unpack(make_wire().encode(messages()["belief"]))
    d["type"] = mtype
    with pytest.raises(ProtocolError, match="type"):
        make_wire().decode("gsl/belief/2", pack(d))


def test_belief_shape_and_cell_size_must_match_ours():
    payload = make_wire().encode(messages()["belief"])
    for free in (np.ones((6, 11), bool), np.ones((10, 6), bool), np.ones(60, bool), np.ones((1, 6, 10), bool)):
        with pytest.raises(ProtocolError, match="shape"):
            Wire(free, CELL_M).decode("gsl/belief/2", payload)
    with pytest.raises(ProtocolError, match="cell size"):
        make_wire(cell_m=0.1).decode("gsl/belief/2", payload)
    with pytest.raises(ProtocolError, match="no belief grid"):
        Wire(None).decode("gsl/belief/2", payload)
    with pytest.raises(ValueError, match="no belief grid"):
        Wire(None).encode(messages()["belief"])
    for shape in ([6], [6, 10, 1], [60, 1], "6x10", None, [6.5, 10], {"ny": 6}):
        d = belief_fields(shape=shape)
        with pytest.raises(ProtocolError, match="shape"):
            make_wire().decode("gsl/belief/2", pack(d))


def test_a_belief_over_a_different_candidate_set_is_checked_cell_by_cell():
    payload = make_wire().encode(messages()["belief"])
    wider = np.ones_like(FREE)                 # our free cells ⊂ theirs: fine, -inf on the extra ones
    back = Wire(wider, CELL_M).decode("gsl/belief/2", payload)
    assert np.isneginf(back.log_belief[~FREE.reshape(-1)]).all()
    narrower = FREE.copy()
    narrower[5, 9] = False
    with pytest.raises(ProtocolError, match="not candidates"):
        Wire(narrower, CELL_M).decode("gsl/belief/2", payload)


@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_a_belief_giving_probability_to_a_non_candidate_cell_is_rejected(codec):
    full = np.full(FREE.size, -np.inf)
    full[FREE.reshape(-1)] = -1.0
    full[0] = -50.0                              # cell (0, 0) is not a candidate
    with pytest.raises(ProtocolError, match="not candidates"):
        make_wire().decode("gsl/belief/2", pack(belief_fields(full=full, codec=codec)))


@pytest.mark.parametrize("codec, data", [
    ("logu16-zstd", zstandard.ZstdCompressor().compress(np.full(60, 65535, "<u2").tobytes())),
    ("logu8-clip", zstandard.ZstdCompressor().compress(np.full(60, 255, "<u1").tobytes())),
    ("raw-f32", np.full(60, -np.inf, "<f4").tobytes()),
    ("logkl-zstd", zstandard.ZstdCompressor().compress(np.zeros(120, "<u1").tobytes())),
])
def test_an_all_minus_inf_belief_is_rejected(codec, data):
    d = belief_fields(enc=codec, data=data, step0=0.01, width=2)
    with pytest.raises(ProtocolError, match="no finite entry"):
        make_wire().decode("gsl/belief/2", pack(d))


@pytest.mark.parametrize("data, match", [
    (np.full(60, 1.0, "<f4").tobytes()[:-4], "bytes"),
    (np.full(60, 1.0, "<f4").tobytes() + b"\0\0\0\0", "bytes"),
    (np.r_[np.zeros(59), np.nan].astype("<f4").tobytes(), "NaN"),
    (np.r_[np.zeros(59), np.inf].astype("<f4").tobytes(), "inf"),
])
def test_raw_f32_beliefs_are_checked(data, match):
    with pytest.raises(ProtocolError, match=match):
        make_wire().decode("gsl/belief/2", pack(belief_fields(enc="raw-f32", data=data)))


@pytest.mark.parametrize("override, match", [
    ({"lmin": 1.0, "lmax": 0.0}, "range"),
    ({"lmin": -1.5e308, "lmax": 1.5e308}, "range"),
    ({"lmin": float("nan")}, "lmin"),
    ({"lmax": float("inf")}, "lmax"),
    ({"lmin": "0"}, "lmin"),
    ({"lmax": True}, "lmax"),
    ({"enc": "logu16"}, "encoding"),
    ({"enc": "LOGU16-ZSTD"}, "encoding"),
    ({"enc": None}, "encoding"),
    ({"data": "not bytes"}, "bytes"),
    ({"data": b"\x28\xb5\x2f\xfd garbage"}, "declares 103"),
    ({"data": b"\x28\xb5\x2f\xfd\x00"}, "zstd"),
    ({"data": b""}, "zstd"),
    ({"data": zstandard.ZstdCompressor().compress(bytes(119))}, "119"),
    ({"data": zstandard.ZstdCompressor().compress(bytes(121))}, "121"),
    ({"data": zstandard.ZstdCompressor(write_content_size=False).compress(bytes(119))}, "119"),
])
def test_belief_fields_are_checked(override, match):
    with pytest.raises(ProtocolError, match=match):
        make_wire().decode("gsl/belief/2", pack(belief_fields(**override)))


def test_logu8_levels_above_the_sentinel_cannot_exist_and_254_is_lmax():
    data = zstandard.ZstdCompressor().compress(np.where(FREE.reshape(-1), 254, 255).astype("<u1").tobytes())
    back = make_wire().decode("gsl/belief/2", pack(belief_fields(enc="logu8-clip", lmin=-14.0, lmax=-2.5,
                                                                  data=data)))
    assert back.log_belief == pytest.approx(np.full(N_CAND, -2.5), abs=1e-12)


# ------------------------------------------------------------------------------- zstd bombs
def _decode_bounded(payload: bytes) -> tuple[float, int]:
    """(seconds, peak Python-allocated bytes) of one decode that must fail."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(ProtocolError):
            make_wire().decode("gsl/belief/2", payload)
        return time.perf_counter() - t0, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("codec", ["logu16-zstd", "logu8-clip"])
def test_a_zstd_bomb_declaring_its_size_is_refused_before_decompressing(codec):
    bomb = zstandard.ZstdCompressor(level=3).compress(bytes(64 << 20))      # 64 MiB of zeros in ~2 KB
    assert zstandard.frame_content_size(bomb) == 64 << 20 and len(bomb) < 16 << 10
    seconds, peak = _decode_bounded(pack(belief_fields(enc=codec, data=bomb)))
    assert seconds < 0.5 and peak < 8 << 20


@pytest.mark.parametrize("codec", ["logu16-zstd", "logu8-clip"])
def test_a_zstd_bomb_without_a_declared_size_stops_at_the_grid_size(codec):
    bomb = zstandard.ZstdCompressor(level=3, write_content_size=False).compress(bytes(64 << 20))
    assert zstandard.frame_content_size(bomb) == -1
    seconds, peak = _decode_bounded(pack(belief_fields(enc=codec, data=bomb)))
    assert seconds < 0.5 and peak < 8 << 20


def test_two_frames_are_not_one_belief():
    one = zstandard.ZstdCompressor().compress(np.zeros(60, "<u2").tobytes())
    with pytest.raises(ProtocolError):
        make_wire().decode("gsl/belief/2", pack(belief_fields(data=one + one)))


# ---------------------------------------------------------------------- malformed payloads
@pytest.mark.parametrize("name", list(messages()))
def test_every_truncation_of_a_valid_payload_is_rejected(name):
    wire = make_wire()
    msg = messages()[name]
    key, payload = wire.key_for(msg), wire.encode(msg)
    step = max(1, len(payload) // 400)
    for n in [*range(0, len(payload), step), len(payload) - 1]:
        with pytest.raises(ProtocolError):
            wire.decode(key, payload[:n])
    with pytest.raises(ProtocolError, match="msgpack"):
        wire.decode(key, payload + b"\xc0")
    assert isinstance(wire.decode(key, bytearray(payload)), TYPES_ON[wire.keys.kind(key)])
    assert isinstance(wire.decode(key, memoryview(payload)), TYPES_ON[wire.keys.kind(key)])


@pytest.mark.parametrize("payload", [None, "text", 42, [b"x"], np.zeros(3)])
def test_a_payload_that_is_not_bytes_is_rejected(payload):
    with pytest.raises(ProtocolError, match="bytes"):
        make_wire().decode("gsl/state/2", payload)


@pytest.mark.parametrize("payload", [
    b"", b"\xc1", pack([1, 2]), pack(1), pack("v"), pack(None), b"\xdf\xff\xff\xff\xff",
    b"\xdd\xff\xff\xff\xff", b"\xc6\x00\xff\xff\xff", b"\x91" * 5000 + b"\xc0",
])
def test_garbage_and_msgpack_bombs_are_rejected(payload):
    with pytest.raises(ProtocolError):
        make_wire().decode("gsl/state/2", payload)


def test_oversized_payloads_are_rejected_before_parsing():
    with pytest.raises(ProtocolError, match="exceeds"):
        make_wire().decode("gsl/state/2", bytes(MAX_PAYLOAD_BYTES + 1))


@pytest.mark.parametrize("n", [-1, 8, 2 ** 20 + 1, 2 ** 62, 1.0, "7", None])
def test_sample_counts_must_match_the_arrays(n):
    wire = make_wire()
    for name in ("meas", "sense"):
        msg = messages()[name]
        d = unpack(wire.encode(msg))
        d["n"] = n
        with pytest.raises(ProtocolError):
            wire.decode(wire.key_for(msg), pack(d))


@pytest.mark.parametrize("override", [
    {"robots": 2}, {"robots": 0}, {"steps": 5}, {"steps": 0}, {"collisions": [0, 2]}, {"collisions": [0, -2, 1]},
    {"collisions": [0, True, 1]}, {"collisions": [0, 2.0, 1]}, {"path": b"\0" * 8}, {"ticks": -1},
])
def test_world_result_shapes_are_checked(override):
    wire = make_wire()
    d = unpack(wire.encode(messages()["result"]))
    d.update(override)
    with pytest.raises(ProtocolError):
        wire.decode(wire.keys.world_result, pack(d))


@pytest.mark.parametrize("name, override", [
    ("clock", {"mode": "fast"}), ("clock", {"done": 1}), ("clock", {"expect": [[0, [1]]]}),
    ("clock", {"expect": {"x": [1]}}), ("clock", {"expect": {0: [1]}}), ("clock", {"expect": {"٣": [1]}}),
    ("clock", {"expect": {"03": [1]}}), ("clock", {"expect": {"0": [-1]}}), ("clock", {"expect": {"0": 1}}),
    ("clock", {"expect": {"0": list(range(4097))}}), ("clock", {"tick": -1}), ("clock", {"alive": [-1]}),
    ("clock", {"alive": None}), ("clock", {"alive": [0, True]}), ("report", {"late": -1}),
    ("report", {"latency_ms": [1.0, 2.0]}), ("report", {"latency_ms": [1.0, 2.0, float("nan")]}),
    ("report", {"latency_ms": None}),
    ("cmd", {"tick": -2}), ("cmd", {"status": "Searching"}), ("cmd", {"sent": [1, True]}), ("cmd", {"cmd": [0.0]}),
    ("cmd", {"sent": None}), ("state", {"status": None}), ("state", {"goal": [0, 0, 0]}),
    ("state", {"iteration": -1}), ("report", {"declared": "yes"}), ("report", {"entropy": -0.5}),
    ("report", {"bytes_sent": -1}), ("meas", {"values": b"\0" * 8}), ("sense", {"robot": 3}),
    ("sense", {"t": b"\0" * 39}), ("sense_req", {"tick": 1.5}), ("belief", {"pose": [0.0, 0.0, "0"]}),
    ("belief", {"iteration": None}), ("state", {"seq": -1}), ("state", {"seq": 2 ** 64 - 1}),
    ("state", {"stamp_ns": -5}), ("state", {"t_sim": -0.1}), ("state", {"sender": 2.0}), ("state", {"sender": "2"}),
])
def test_field_checks(name, override):
    wire = make_wire()
    msg = messages()[name]
    d = unpack(wire.encode(msg))
    d.update(override)
    with pytest.raises(ProtocolError):
        wire.decode(wire.key_for(msg), pack(d))


def test_hello_is_a_command_for_tick_minus_one_and_unknown_fields_are_ignored():
    wire = make_wire()
    hello = CommandMessage(5, 1, 0.0, -1, np.zeros(2), "searching", ())
    d = unpack(wire.encode(hello))
    d["future_field"] = {"anything": [1, 2.0, b"x"]}
    back = wire.decode(wire.keys.cmd(5), pack(d))
    assert back.tick == -1 and back.sent == ()


# -------------------------------------------------------------------------------- fuzzing
ALL_KEYS = [Keys().belief(2), Keys().meas(2), Keys().state(2), Keys().cmd(2), Keys().sense(2), Keys().report(2),
            Keys().clock, Keys().world_result, Keys().linkloss]
KEY_OF_TYPE = {"belief": ALL_KEYS[0], "meas": ALL_KEYS[1], "state": ALL_KEYS[2], "cmd": ALL_KEYS[3],
               "sense_req": ALL_KEYS[4], "sense": ALL_KEYS[4], "report": ALL_KEYS[5], "clock": ALL_KEYS[6],
               "result": ALL_KEYS[7], "linkloss": ALL_KEYS[8]}
WIRES = {codec: make_wire(codec) for codec in BELIEF_CODECS}
VALID = {(codec, name): WIRES[codec].encode(msg) for codec in BELIEF_CODECS for name, msg in messages().items()}

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-2 ** 63, 2 ** 64 - 1), st.integers(-3, 70),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1e-320, 1e308, -1e308]),
    st.text(max_size=12), st.binary(max_size=64), st.sampled_from(["searching", "declared", "lockstep", "realtime",
                                                                   *BELIEF_CODECS]))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=6) | st.dictionaries(
    st.text(max_size=4) | st.integers(-5, 5), inner, max_size=4), max_leaves=12)


@FUZZ
@given(payload=st.binary(max_size=512), key=st.sampled_from(ALL_KEYS))
def test_fuzz_random_bytes(payload, key):
    check_decode(WIRES["logu16-zstd"], key, payload)


@FUZZ
@given(d=st.dictionaries(st.sampled_from(["v", "type", "sender", "seq", "stamp_ns", "t_sim", "n", "shape"]) | st.text(
    max_size=6), values, max_size=10), key=st.sampled_from(ALL_KEYS))
def test_fuzz_random_maps(d, key):
    check_decode(WIRES["logu16-zstd"], key, pack(d))


FIELDS = {name: list(unpack(payload)) for (codec, name), payload in VALID.items() if codec == "logu16-zstd"}


@FUZZ
@given(data=st.data(), name=st.sampled_from(sorted(FIELDS)), codec=st.sampled_from(BELIEF_CODECS))
def test_fuzz_valid_headers_random_field_values(data, name, codec):
    """A message of the right type, version and sender, with some fields replaced, dropped or
    added at random."""
    d = unpack(VALID[(codec, name)])
    body = [f for f in FIELDS[name] if f not in ("v", "type", "sender")]
    for f in data.draw(st.lists(st.sampled_from(body), min_size=1, max_size=4, unique=True)):
        if data.draw(st.integers(0, 5)) == 0:
            del d[f]
        else:
            d[f] = data.draw(values)
    for f, v in data.draw(st.dictionaries(st.text(max_size=6), values, max_size=2)).items():
        d.setdefault(f, v)
    check_decode(WIRES[codec], KEY_OF_TYPE[name], pack(d))


@FUZZ
@given(data=st.data(), name=st.sampled_from(sorted(FIELDS)), codec=st.sampled_from(BELIEF_CODECS))
def test_fuzz_mutated_encodings(data, name, codec):
    """Valid encodings with bytes flipped, cut, inserted or appended."""
    payload = bytearray(VALID[(codec, name)])
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "set", "truncate", "extend", "insert", "delete"]))
        i = data.draw(st.integers(0, max(len(payload) - 1, 0)))
        if op == "flip" and payload:
            payload[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "set" and payload:
            payload[i] = data.draw(st.sampled_from([0x00, 0x7f, 0x80, 0xc0, 0xc1, 0xcb, 0xcf, 0xd3, 0xdf, 0xff]))
        elif op == "truncate":
            del payload[i:]
        elif op == "extend":
            payload += data.draw(st.binary(min_size=1, max_size=16))
        elif op == "insert":
            payload[i:i] = data.draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del payload[i:i + data.draw(st.integers(1, 8))]
    check_decode(WIRES[codec], KEY_OF_TYPE[name], bytes(payload))


@FUZZ
@given(v=values, name=st.sampled_from(sorted(FIELDS)))
def test_fuzz_wrong_versions(v, name):
    d = unpack(VALID[("logu16-zstd", name)])
    d["v"] = v
    if type(v) is int and v == SCHEMA_VERSION:
        return
    with pytest.raises(ProtocolError, match="version"):
        WIRES["logu16-zstd"].decode(KEY_OF_TYPE[name], pack(d))


finite_or_not = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([np.nan, np.inf, -np.inf, -0.0])


@FUZZ
@given(data=st.data(), enc=st.sampled_from(BELIEF_CODECS) | st.text(max_size=12), lmin=finite_or_not,
       lmax=finite_or_not, shape=st.sampled_from([[6, 10], [10, 6], [60], [6, 10, 1], [2 ** 31, 2 ** 31], [0, 0]])
       | st.lists(st.integers(-2 ** 63, 2 ** 64 - 1), max_size=3))
def test_fuzz_belief_fields(data, enc, lmin, lmax, shape):
    """Beliefs with random codecs, shapes, ranges and level data, some of it of the right size."""
    width = {"logu16-zstd": 2, "logu8-clip": 1, "raw-f32": 4}.get(enc, 2)
    n = data.draw(st.sampled_from([60, 60, 59, 61, 0, 1 << 20]))
    kind = data.draw(st.sampled_from(["levels", "zstd-random", "random", "f32"]))
    if kind == "levels":
        top = (1 << (8 * width)) - 1 if width < 4 else 65535
        q = data.draw(st.lists(st.integers(0, top), min_size=1, max_size=4))
        raw = np.resize(np.array(q, dtype={1: "<u1", 2: "<u2"}.get(width, "<u2")), min(n, 4096)).tobytes()
        payload = zstandard.ZstdCompressor().compress(raw)
    elif kind == "zstd-random":
        payload = zstandard.ZstdCompressor().compress(data.draw(st.binary(max_size=256)))
    elif kind == "f32":
        vals = data.draw(st.lists(finite_or_not, min_size=1, max_size=4))
        with np.errstate(over="ignore"):
            payload = np.resize(np.array(vals, dtype=np.float64).astype("<f4"), min(n, 4096)).tobytes()
    else:
        payload = data.draw(st.binary(max_size=256))
    d = belief_fields(enc=enc, lmin=lmin, lmax=lmax, shape=shape, data=payload)
    msg = check_decode(WIRES["logu16-zstd"], "gsl/belief/2", pack(d))
    if msg is not None:
        assert enc in BELIEF_CODECS and shape == [6, 10]


@FUZZ
@given(data=st.data(), name=st.sampled_from(["meas", "sense", "result"]))
def test_fuzz_sample_arrays(data, name):
    """Counts and shapes against the array bytes: random n, robots, steps and byte lengths,
    with NaN, inf and negative values inside."""
    d = unpack(VALID[("logu16-zstd", name)])
    count = st.integers(-3, 12) | st.sampled_from([2 ** 20, 2 ** 20 + 1, 2 ** 40, 2 ** 64 - 1, -2 ** 63])
    for f in ("n", "robots", "steps"):
        if f in d and data.draw(st.booleans()):
            d[f] = data.draw(count)
    for f in ("positions", "values", "t", "conc", "path", "trajectories"):
        if f in d and data.draw(st.booleans()):
            k = data.draw(st.integers(0, 40))
            vals = data.draw(st.lists(finite_or_not | st.floats(-1e6, 0), min_size=1, max_size=4))
            d[f] = np.resize(np.array(vals, dtype="<f8"), k).tobytes() + data.draw(st.binary(max_size=3))
    if "collisions" in d and data.draw(st.booleans()):
        d["collisions"] = data.draw(st.lists(st.integers(-2, 3) | st.booleans(), max_size=4))
    check_decode(WIRES["logu16-zstd"], KEY_OF_TYPE[name], pack(d))


@FUZZ
@given(name=st.sampled_from(sorted(FIELDS)), sender=st.integers(-5, 4100), rid=st.integers(0, 4100),
       prefix=st.sampled_from(["", "run1", "lab/run7"]))
def test_fuzz_senders_and_keys(name, sender, rid, prefix):
    """Any sender on any robot's key: decoded only when the sender may publish there."""
    keys = Keys(prefix)
    wire = make_wire(keys=keys)
    d = unpack(VALID[("logu16-zstd", name)])
    d["sender"] = sender
    if name == "sense":
        d["robot"] = rid
    kind = Keys().kind(KEY_OF_TYPE[name])
    key = {"clock": keys.clock, "result": keys.world_result, "linkloss": keys.linkloss}.get(kind) or getattr(
        keys, kind)(rid)
    msg = check_decode(wire, key, pack(d))
    if name in ("clock", "result"):
        allowed = sender == WORLD_SENDER
    elif name == "linkloss":
        allowed = sender == TOOL_SENDER
    elif name == "sense":
        allowed = sender == WORLD_SENDER and rid <= MAX_ROBOTS
    else:
        allowed = sender == rid <= MAX_ROBOTS
    assert (msg is not None) == allowed


key_parts = st.sampled_from(["gsl", "belief", "meas", "state", "robot", "cmd", "world", "sense", "clock", "result",
                             "report", "alive", "ctl", "linkloss", "lab", "run7", "2", "*", "**", ""]) | st.text(
    max_size=4)
id_tokens = st.sampled_from(["2", "0", "02", "-2", "+2", "²", "٣", "2.0", " 2", "*", "", "9999999"]) | st.text(
    max_size=3)
shaped_keys = st.tuples(st.sampled_from(["gsl/belief/{}", "gsl/meas/{}", "gsl/state/{}", "gsl/robot/{}/cmd",
                                         "gsl/world/sense/{}", "gsl/report/{}", "gsl/alive/{}", "gsl/world/{}"]),
                        id_tokens).map(lambda t: t[0].format(t[1]))


@FUZZ
@example(key="gsl/state/²", name="state", prefix="", prefixed=False)
@example(key="gsl/world/sense/٣", name="sense", prefix="lab/run7", prefixed=True)
@example(key="gsl/world/clock", name="clock", prefix="lab/run7", prefixed=False)
@given(key=st.lists(key_parts, max_size=6).map("/".join) | shaped_keys, name=st.sampled_from(sorted(FIELDS)),
       prefix=st.sampled_from(["", "lab/run7"]), prefixed=st.booleans())
def test_fuzz_random_keys(key, name, prefix, prefixed):
    """Any key string at all (unicode digits, signs, wildcards, empty levels): a message of the
    right type for that key, or a ProtocolError."""
    keys = Keys(prefix)
    if prefix and prefixed:
        key = f"{prefix}/{key}"
    rid, kind = keys.robot_id(key), keys.kind(key)
    assert rid is None or (isinstance(rid, int) and 0 <= rid <= 999999)
    assert kind in (None, "belief", "meas", "state", "cmd", "sense", "report", "alive", "clock", "result", "linkloss")
    msg = check_decode(make_wire(keys=keys), key, VALID[("logu16-zstd", name)])
    if msg is not None:
        assert key == make_wire(keys=keys).key_for(msg)


# ----------------------------------------------------------------------------- codec loss
def test_logu16_kl_is_below_1e6_on_realistic_beliefs():
    rng = np.random.default_rng(7)
    free = np.ones((20, 50), dtype=bool)
    free[5:8, 10:30] = False
    free[12:20, 40:42] = False
    worst = 0.0
    for span in np.linspace(20.0, 50.0, 16):
        for _ in range(3):
            log_b = smooth_log_belief(rng, free.shape, span, free)
            wire = Wire(free, CELL_M, "logu16-zstd")
            back = wire.decode("gsl/belief/0", wire.encode(BeliefMessage(0, 1, 0.0, 0, np.zeros(3), log_b)))
            worst = max(worst, kl(log_b, back.log_belief))
    assert worst < 1e-6
    assert worst > 0.0      # it is lossy, just not by much


@FUZZ
@given(values_=st.lists(st.floats(-1e6, 1e6) | st.just(-np.inf), min_size=1, max_size=300),
       scale=st.sampled_from([1e-3, 1.0, 30.0, 1e4]))
def test_logu8_clip_never_vetoes_a_cell(values_, scale):
    """No decoded probability is zero where the sender's was not: clipping at lmax − 14 nats
    keeps every cell at least e^-14 of the peak."""
    log_b = np.array(values_) * scale
    if not np.isfinite(log_b).any():
        return
    out = decode_log_belief(encode_log_belief(log_b, "logu8-clip"), log_b.size)
    finite = np.isfinite(log_b)
    assert np.array_equal(np.isfinite(out), finite)
    p = np.exp(out[finite] - out[finite].max())
    assert np.all(p > 0) and np.all(p >= math.exp(-LOGU8_CLIP_NATS) * (1 - 1e-4))


@FUZZ
@given(values_=st.lists(st.floats(-1e6, 1e6) | st.just(-np.inf), min_size=1, max_size=300),
       codec=st.sampled_from(BELIEF_CODECS))
def test_codecs_keep_exactly_the_zero_cells(values_, codec):
    log_b = np.array(values_)
    if not np.isfinite(log_b).any():
        return
    out = decode_log_belief(encode_log_belief(log_b, codec), log_b.size)
    assert np.array_equal(np.isneginf(out), np.isneginf(log_b))
    assert np.isfinite(out[np.isfinite(log_b)]).all()


@FUZZ
@given(values_=st.lists(st.floats(-1e4, 1e4) | st.just(-np.inf), min_size=1, max_size=300),
       scale=st.sampled_from([1e-3, 1.0, 30.0, 1e3]))
def test_logkl_meets_its_kl_target_and_error_bound_whatever_the_belief(values_, scale):
    """logkl-zstd picks its step per message: KL below 8e-7 (so below the issue's 1e-6) and at
    most half a cap (0.5 nats) of error on any cell, so a product of experts keeps its vetoes."""
    log_b = np.array(values_) * scale
    finite = np.isfinite(log_b)
    if not finite.any():
        return
    out = decode_log_belief(encode_log_belief(log_b, "logkl-zstd"), log_b.size)
    assert np.array_equal(np.isfinite(out), finite)
    assert kl(log_b, out) <= KL_TARGET
    near = finite & (log_b >= log_b[finite].max() - KL_MAX_DEPTH_NATS)
    assert np.abs(out[near] - log_b[near]).max() <= KL_STEP_CAP_NATS / 2 * (1 + 1e-9)


@FUZZ
@given(seed=st.integers(0, 2 ** 32 - 1), span=st.floats(1.0, 200.0), zeros=st.integers(0, 5))
def test_logkl_roundtrip_of_the_candidates_equals_the_wire(seed, span, zeros):
    """A robot fuses roundtrip_log_belief(its candidates); peers decode the full grid from the
    wire: the numbers must be identical, bit for bit (batch ≡ swarm rests on it)."""
    rng = np.random.default_rng(seed)
    log_b = smooth_log_belief(rng, FREE.shape, span, FREE)
    log_b[rng.choice(log_b.size, size=zeros, replace=False)] = -np.inf
    if not np.isfinite(log_b).any():
        return
    wire = make_wire("logkl-zstd")
    back = wire.decode(wire.keys.belief(2), wire.encode(BeliefMessage(2, 1, 0.0, 0, np.zeros(3), log_b)))
    assert np.array_equal(back.log_belief, roundtrip_log_belief(log_b, "logkl-zstd"))


def test_logkl_rejects_bad_step_width_and_sizes():
    wire = make_wire("logkl-zstd")
    good = unpack(wire.encode(messages()["belief"]))
    bad = {"step0 zero": {"step0": 0.0}, "step0 above the cap": {"step0": 2.0}, "step0 nan": {"step0": math.nan},
           "width 3": {"width": 3}, "width str": {"width": "2"}, "no step0": {"step0": None},
           "short data": {"data": zstandard.ZstdCompressor().compress(b"\x00" * (2 * FREE.size - 2))},
           "negative level": {"data": zstandard.ZstdCompressor().compress(
               np.array([1] + [0] * (FREE.size - 1), dtype="<u2").view(np.uint8).reshape(-1, 2).T.tobytes())}}
    for what, change in bad.items():
        d = {**good, **change}
        if change.get("step0", 0) is None:
            del d["step0"]
        with pytest.raises(ProtocolError):
            wire.decode(wire.keys.belief(2), msgpack.packb(d, use_bin_type=True))
            pytest.fail(f"{what}: accepted")


def test_logkl_is_smaller_than_logu16_on_realistic_beliefs():
    rng = np.random.default_rng(11)
    free = np.ones((20, 50), dtype=bool)
    free[5:8, 10:30] = False
    sizes = {"logkl-zstd": 0, "logu16-zstd": 0}
    for span in np.linspace(20.0, 50.0, 8):
        log_b = smooth_log_belief(rng, free.shape, span, free)
        for codec in sizes:
            sizes[codec] += len(Wire(free, CELL_M, codec).encode(BeliefMessage(0, 1, 0.0, 0, np.zeros(3), log_b)))
    assert sizes["logkl-zstd"] < 0.75 * sizes["logu16-zstd"]


# ----------------------------------------------------------------- the documented decoder
def documented_decoder() -> dict:
    """Run the Python example of docs/protocol.md (the block after the decode-example marker)
    in a fresh namespace, so the spec and the code cannot drift apart."""
    text = (ROOT / "docs" / "protocol.md").read_text()
    found = re.search(r"<!-- decode-example -->\s*```python\n(.*?)```", text, re.DOTALL)
    assert found, "docs/protocol.md lost its decode example"
    source = found.group(1)
    assert "swarm" not in source
    assert re.findall(r"^import (\w+)", source, re.MULTILINE) == ["msgpack", "numpy", "zstandard"]
    namespace: dict = {}
    exec(compile(source, "docs/protocol.md", "exec"), namespace)
    return namespace


@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_documented_decoder_reads_our_beliefs(codec):
    decode_belief = documented_decoder()["decode_belief"]
    free = np.ones((20, 50), dtype=bool)
    free[5:8, 10:30] = False
    wire = Wire(free, CELL_M, codec, keys=Keys("lab/run7"))
    rng = np.random.default_rng(3)
    for span in (0.0, 3.0, 25.0, 48.0, 400.0):
        log_b = smooth_log_belief(rng, free.shape, span, free)
        log_b[rng.integers(0, log_b.size, 20)] = -np.inf
        msg = BeliefMessage(4, 9, 31.5, 6, np.array([2.5, 1.5, 0.5]), log_b)
        payload = wire.encode(msg)
        doc = decode_belief(payload)
        ours = wire.decode(wire.keys.belief(4), payload)
        full = np.full(free.size, -np.inf)
        full[free.reshape(-1)] = ours.log_belief
        assert doc["log_belief"].shape == (20, 50)
        assert np.array_equal(doc["log_belief"], full.reshape(20, 50))
        assert (doc["sender"], doc["seq"], doc["iteration"], doc["t_sim"], doc["cell_m"]) == (4, 9, 6, 31.5, CELL_M)
        assert doc["pose"] == [2.5, 1.5, 0.5]
        p = doc["probability"]
        assert p.shape == (20, 50) and abs(p.sum() - 1.0) < 1e-12 and np.all(p[~free] == 0)


def test_documented_byte_dump_is_what_we_send():
    text = (ROOT / "docs" / "protocol.md").read_text()
    found = re.search(r"<!-- bytes-example -->\s*```\n(.*?)```", text, re.DOTALL)
    assert found, "docs/protocol.md lost its byte dump"
    hex_bytes = []
    for line in found.group(1).splitlines():
        for token in line.split():
            if not re.fullmatch(r"[0-9a-f]{2}", token):
                break
            hex_bytes.append(token)
    documented = bytes.fromhex("".join(hex_bytes))
    assert documented == Wire().encode(SenseRequest(2, 16, 13.4, 67), stamp_ns=1_700_000_000_123_456_789)
    assert len(documented) == 71


def test_logkl_step_search_runs_once_per_belief_and_gives_what_a_fresh_search_gives(monkeypatch):
    """The robot's roundtrip and the wire's encode of the same belief share one step search
    (a per-thread memo keyed by the finite values); a belief that differs anywhere is searched
    anew, and what comes out of the memo is what a search gives, read-only."""
    import swarm.protocol as P

    rng = np.random.default_rng(5)
    log_b = np.log(rng.dirichlet(np.full(600, 0.3)))
    log_b[::7] = -np.inf
    finite = np.isfinite(log_b)
    lmax = float(log_b[finite].max())
    searched = []
    real = P._kl_search

    def counting(exact, top):
        searched.append(exact.size)
        return real(exact, top)

    monkeypatch.setattr(P, "_kl_search", counting)
    monkeypatch.setattr(P._KL_MEMO, "results", {}, raising=False)
    first = P._kl_quantize(log_b, finite, lmax)
    again = roundtrip_log_belief(log_b)
    assert len(searched) == 1
    assert np.array_equal(again[finite], first[2]) and np.all(np.isneginf(again[~finite]))
    fresh = real(log_b[finite], lmax)
    assert first[0] == fresh[0] and np.array_equal(first[1], fresh[1]) and np.array_equal(first[2], fresh[2])
    assert not first[1].flags.writeable and not first[2].flags.writeable
    other = log_b.copy()
    other[3] -= 1e-9                                # one cell, a nano-nat: searched again
    P._kl_quantize(other, finite, float(other[finite].max()))
    assert len(searched) == 2
    for k in range(P.KL_MEMO_SIZE + 1):             # the memo stays bounded
        shifted = log_b - 0.01 * (k + 1)
        P._kl_quantize(shifted, finite, float(shifted[finite].max()))
    assert len(P._KL_MEMO.results) == P.KL_MEMO_SIZE
