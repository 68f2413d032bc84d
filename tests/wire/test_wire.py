"""Wire (swarm.wire.wire, docs/protocol.md §2, §3, §6): every message round trips, and every
check the decoder makes — versions, types against keys, senders, fields, shapes, zstd bombs,
malformed payloads — with fuzzing of every decoder: always a message or a ProtocolError."""

from __future__ import annotations

import time
import tracemalloc

import msgpack
import numpy as np
import pytest
import zstandard
from hypothesis import example, given
from hypothesis import strategies as st
from wire_helpers import (
    CELL_M,
    FREE,
    FUZZ,
    FUZZ_SCALARS,
    N_CAND,
    STAMP_NS,
    TYPES_ON,
    assert_same,
    belief_fields,
    check_decode,
    clock_with_readings,
    header,
    make_wire,
    messages,
    pack,
    unpack,
)

from swarm.wire import (
    BELIEF_CODECS,
    MAX_PAYLOAD_BYTES,
    MAX_ROBOTS,
    SCHEMA_VERSION,
    TOOL_SENDER,
    WORLD_SENDER,
    BeliefMessage,
    ClockMessage,
    CommandMessage,
    Keys,
    LinkLossMessage,
    LinkLossSpec,
    MeasurementsMessage,
    ProtocolError,
    ReportMessage,
    SenseReply,
    StateMessage,
    Wire,
    WorldResult,
)


def test_clock_carries_each_robots_reading_for_the_tick():
    wire = make_wire()
    msg = clock_with_readings()
    back = wire.decode(wire.keys.clock, wire.encode(msg))
    assert sorted(back.readings) == [0, 2]
    for rid, reading in msg.readings.items():
        got = back.readings[rid]
        assert (got.sender, got.seq, got.tick, got.robot_id, got.t_sim) == (
            WORLD_SENDER,
            msg.seq,
            msg.tick,
            rid,
            msg.t_sim,
        )
        for name in ("pose", "sample_t_s", "positions_m", "concentration_ppm"):
            assert np.array_equal(getattr(got, name), getattr(reading, name)), name
    assert "readings" not in unpack(wire.encode(messages()["clock"]))  # optional: absent when empty


@pytest.mark.parametrize(
    "readings, match",
    [
        ([1, 2], "readings"),
        ({"x": {}}, "readings"),
        ({"01": {}}, "readings"),
        ({"2": 5}, "readings"),
        ({"2": {"pose": [0, 0, 0], "n": 2, "t": b"", "positions": b"", "conc": b""}}, r"readings\[2\]"),
        ({"2": {"pose": [0, 0], "n": 0, "t": b"", "positions": b"", "conc": b""}}, r"readings\[2\]"),
        (
            {
                "2": {
                    "pose": [0, 0, 0],
                    "n": 1,
                    "t": np.array([1.0]).tobytes(),
                    "positions": np.zeros(2).tobytes(),
                    "conc": np.array([np.nan]).tobytes(),
                }
            },
            "non-finite",
        ),
    ],
)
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
        "sense": SenseReply(
            WORLD_SENDER, 1, 0.0, 0, 4, np.zeros(3), np.zeros(2), np.zeros((2, 2)), np.array([0.0, np.inf])
        ),
        "result": WorldResult(
            WORLD_SENDER, 1, 0.0, 1, np.zeros(2), np.zeros(2), np.zeros(2, int), np.full((2, 2, 3), np.nan)
        ),
        "clock": ClockMessage(WORLD_SENDER, 1, np.inf, 0),
    }
    for what, msg in bad.items():
        with pytest.raises(ProtocolError, match="finite"):
            wire.decode(wire.key_for(msg), wire.encode(msg))
            pytest.fail(f"{what}: a non-finite value was accepted")


def test_linkloss_key_carries_only_the_tools_link_loss_specification():
    wire = make_wire()
    with pytest.raises(ProtocolError, match="does not belong"):
        wire.decode(Keys().linkloss, pack(header("state", TOOL_SENDER)))
    back = wire.decode(Keys().linkloss, wire.encode(LinkLossMessage(TOOL_SENDER, 3, 0.0, LinkLossSpec())))
    assert back.spec == LinkLossSpec() and back.spec.lossless


@pytest.mark.parametrize(
    "override",
    [
        {"default": 1.5},
        {"default": -0.1},
        {"default": None},
        {"links": {"0->2": 2.0}},
        {"links": {"0-2": 0.5}},
        {"links": {"a->b": 0.5}},
        {"links": [["0->2", 0.5]]},
        {"links": {3: 0.5}},
        {"partitions": [[[1], 120.0, 60.0]]},
        {"partitions": [[[], 0.0, 1.0]]},
        {"partitions": [[[-1], 0.0, 1.0]]},
        {"partitions": [[1, 0.0, 1.0]]},
        {"partitions": [[[1], 0.0]]},
        {"partitions": [[[1], 0.0, float("inf")]]},
        {"partitions": {}},
        {"burst": [0.1, 0.5]},
        {"burst": [0.1, 0.5, 1.5]},
        {"burst": [0.1, float("nan"), 1.0]},
        {"burst": "on"},
    ],
)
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
    if kind == "recover":  # its key names the robot asked: not the one the request names, nor the asker
        d = unpack(payload)
        for other, peer in ((3, 0), (2, 2)):
            with pytest.raises(ProtocolError):
                wire.decode(wire.keys.recover(other), pack({**d, "peer": peer}))
        return
    for other in (0, 3, 4096):
        key = getattr(wire.keys, kind)(other)
        with pytest.raises(ProtocolError):
            wire.decode(key, payload)


@pytest.mark.parametrize("sender", [0, 2, TOOL_SENDER])
def test_only_the_world_sends_clock_sense_replies_and_results(sender):
    wire = make_wire()
    m = messages()
    forged = [
        ClockMessage(sender, 1, 0.0, 0),
        SenseReply(sender, 1, 0.0, 0, 2, np.zeros(3), np.zeros(0), np.zeros((0, 2)), np.zeros(0)),
        WorldResult(sender, 1, 0.0, 1, np.zeros(2), np.zeros(1), np.zeros(1, int), np.zeros((2, 1, 3))),
    ]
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


@pytest.mark.parametrize("v", [0, 2, -1, 2**40, "1", 1.0, True, None, [1], b"\x01"])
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
        for kind, key in (
            ("belief", keys.belief(rid)),
            ("meas", keys.meas(rid)),
            ("state", keys.state(rid)),
            ("cmd", keys.cmd(rid)),
            ("sense", keys.sense(rid)),
            ("report", keys.report(rid)),
            ("clock", keys.clock),
            ("result", keys.world_result),
            ("linkloss", keys.linkloss),
        ):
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
    wider = np.ones_like(FREE)  # our free cells ⊂ theirs: fine, -inf on the extra ones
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
    full[0] = -50.0  # cell (0, 0) is not a candidate
    with pytest.raises(ProtocolError, match="not candidates"):
        make_wire().decode("gsl/belief/2", pack(belief_fields(full=full, codec=codec)))


@pytest.mark.parametrize(
    "codec, data",
    [
        ("logu16-zstd", zstandard.ZstdCompressor().compress(np.full(60, 65535, "<u2").tobytes())),
        ("logu8-clip", zstandard.ZstdCompressor().compress(np.full(60, 255, "<u1").tobytes())),
        ("raw-f32", np.full(60, -np.inf, "<f4").tobytes()),
        ("logkl-zstd", zstandard.ZstdCompressor().compress(np.zeros(120, "<u1").tobytes())),
    ],
)
def test_an_all_minus_inf_belief_is_rejected(codec, data):
    d = belief_fields(enc=codec, data=data, step0=0.01, width=2)
    with pytest.raises(ProtocolError, match="no finite entry"):
        make_wire().decode("gsl/belief/2", pack(d))


@pytest.mark.parametrize(
    "data, match",
    [
        (np.full(60, 1.0, "<f4").tobytes()[:-4], "bytes"),
        (np.full(60, 1.0, "<f4").tobytes() + b"\0\0\0\0", "bytes"),
        (np.r_[np.zeros(59), np.nan].astype("<f4").tobytes(), "NaN"),
        (np.r_[np.zeros(59), np.inf].astype("<f4").tobytes(), "inf"),
    ],
)
def test_raw_f32_beliefs_are_checked(data, match):
    with pytest.raises(ProtocolError, match=match):
        make_wire().decode("gsl/belief/2", pack(belief_fields(enc="raw-f32", data=data)))


@pytest.mark.parametrize(
    "override, match",
    [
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
    ],
)
def test_belief_fields_are_checked(override, match):
    with pytest.raises(ProtocolError, match=match):
        make_wire().decode("gsl/belief/2", pack(belief_fields(**override)))


def test_logu8_levels_above_the_sentinel_cannot_exist_and_254_is_lmax():
    data = zstandard.ZstdCompressor().compress(np.where(FREE.reshape(-1), 254, 255).astype("<u1").tobytes())
    back = make_wire().decode("gsl/belief/2", pack(belief_fields(enc="logu8-clip", lmin=-14.0, lmax=-2.5, data=data)))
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
    bomb = zstandard.ZstdCompressor(level=3).compress(bytes(64 << 20))  # 64 MiB of zeros in ~2 KB
    assert zstandard.frame_content_size(bomb) == 64 << 20 and len(bomb) < 16 << 10
    seconds, peak = _decode_bounded(pack(belief_fields(enc=codec, data=bomb)))
    assert seconds < 0.5 and peak < 8 << 20


@pytest.mark.parametrize("codec", ["logu16-zstd", "logu8-clip"])
def test_a_zstd_bomb_without_a_declared_size_stops_at_the_grid_size(codec):
    bomb = zstandard.ZstdCompressor(level=3, write_content_size=False).compress(bytes(64 << 20))
    assert zstandard.frame_content_size(bomb) == -1
    seconds, peak = _decode_bounded(pack(belief_fields(enc=codec, data=bomb)))
    assert seconds < 0.5 and peak < 8 << 20


@pytest.mark.parametrize("declared", [True, False])
def test_two_frames_are_not_one_belief(declared):
    """Each half of the belief in its own frame: only the first frame is read, and it is short."""
    raw = zstandard.ZstdDecompressor().decompress(belief_fields()["data"])
    assert len(raw) == 2 * FREE.size
    zc = zstandard.ZstdCompressor(write_content_size=declared)
    with pytest.raises(ProtocolError, match="declares 60|to 60 bytes"):
        make_wire().decode("gsl/belief/2", pack(belief_fields(data=zc.compress(raw[:60]) + zc.compress(raw[60:]))))


@pytest.mark.parametrize("codec", ["logkl-zstd", "logu16-zstd", "logu8-clip"])
def test_bytes_after_the_zstd_frame_are_not_read(codec):
    """docs/protocol.md §4: the decoder reads the first zstd frame and ignores what follows it."""
    d = unpack(make_wire(codec).encode(messages()["belief"]))
    want = make_wire(codec).decode("gsl/belief/2", pack(d))
    for tail in (b"garbage", d["data"], b"\0" * 64):
        back = make_wire(codec).decode("gsl/belief/2", pack({**d, "data": d["data"] + tail}))
        assert np.array_equal(back.log_belief, want.log_belief)


def test_float32_fields_are_accepted_and_widened_exactly():
    """docs/protocol.md §2: a msgpack float 32 (0xca) where a float is expected is read exactly."""
    wire = make_wire()
    msg = messages()["state"]
    d = unpack(wire.encode(msg))
    payload = msgpack.packb(d, use_bin_type=True, use_single_float=True)
    assert b"\xca" in payload and b"\xcb" not in payload
    back = wire.decode(wire.key_for(msg), payload)
    assert back.t_sim == float(np.float32(msg.t_sim))
    assert np.array_equal(back.pose, msg.pose.astype(np.float32).astype(np.float64))
    assert not np.array_equal(back.pose, msg.pose)  # 0.1 is not a float32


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


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xc1",
        pack([1, 2]),
        pack(1),
        pack("v"),
        pack(None),
        b"\xdf\xff\xff\xff\xff",
        b"\xdd\xff\xff\xff\xff",
        b"\xc6\x00\xff\xff\xff",
        b"\x91" * 5000 + b"\xc0",
    ],
)
def test_garbage_and_msgpack_bombs_are_rejected(payload):
    with pytest.raises(ProtocolError):
        make_wire().decode("gsl/state/2", payload)


def test_oversized_payloads_are_rejected_before_parsing():
    with pytest.raises(ProtocolError, match="exceeds"):
        make_wire().decode("gsl/state/2", bytes(MAX_PAYLOAD_BYTES + 1))


@pytest.mark.parametrize("n", [-1, 8, 2**20 + 1, 2**62, 1.0, "7", None])
def test_sample_counts_must_match_the_arrays(n):
    wire = make_wire()
    for name in ("meas", "sense"):
        msg = messages()[name]
        d = unpack(wire.encode(msg))
        d["n"] = n
        with pytest.raises(ProtocolError):
            wire.decode(wire.key_for(msg), pack(d))


@pytest.mark.parametrize(
    "override",
    [
        {"robots": 2},
        {"robots": 0},
        {"steps": 5},
        {"steps": 0},
        {"collisions": [0, 2]},
        {"collisions": [0, -2, 1]},
        {"collisions": [0, True, 1]},
        {"collisions": [0, 2.0, 1]},
        {"path": b"\0" * 8},
        {"ticks": -1},
    ],
)
def test_world_result_shapes_are_checked(override):
    wire = make_wire()
    d = unpack(wire.encode(messages()["result"]))
    d.update(override)
    with pytest.raises(ProtocolError):
        wire.decode(wire.keys.world_result, pack(d))


@pytest.mark.parametrize(
    "name, override",
    [
        ("clock", {"mode": "fast"}),
        ("clock", {"done": 1}),
        ("clock", {"expect": [[0, [1]]]}),
        ("clock", {"expect": {"x": [1]}}),
        ("clock", {"expect": {0: [1]}}),
        ("clock", {"expect": {"٣": [1]}}),
        ("clock", {"expect": {"03": [1]}}),
        ("clock", {"expect": {"0": [-1]}}),
        ("clock", {"expect": {"0": 1}}),
        ("clock", {"expect": {"0": list(range(4097))}}),
        ("clock", {"tick": -1}),
        ("clock", {"alive": [-1]}),
        ("clock", {"alive": None}),
        ("clock", {"alive": [0, True]}),
        ("report", {"late": -1}),
        ("report", {"latency_ms": [1.0, 2.0]}),
        ("report", {"latency_ms": [1.0, 2.0, float("nan")]}),
        ("report", {"latency_ms": None}),
        ("cmd", {"tick": -2}),
        ("cmd", {"status": "Searching"}),
        ("cmd", {"sent": [1, True]}),
        ("cmd", {"cmd": [0.0]}),
        ("cmd", {"sent": None}),
        ("state", {"status": None}),
        ("state", {"goal": [0, 0, 0]}),
        ("state", {"iteration": -1}),
        ("report", {"declared": "yes"}),
        ("report", {"entropy": -0.5}),
        ("report", {"bytes_sent": -1}),
        ("meas", {"values": b"\0" * 8}),
        ("sense", {"robot": 3}),
        ("sense", {"t": b"\0" * 39}),
        ("sense_req", {"tick": 1.5}),
        ("belief", {"pose": [0.0, 0.0, "0"]}),
        ("belief", {"iteration": None}),
        ("state", {"seq": -1}),
        ("state", {"seq": 2**64 - 1}),
        ("state", {"stamp_ns": -5}),
        ("state", {"t_sim": -0.1}),
        ("state", {"sender": 2.0}),
        ("state", {"sender": "2"}),
    ],
)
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
ALL_KEYS = [
    Keys().belief(2),
    Keys().meas(2),
    Keys().state(2),
    Keys().cmd(2),
    Keys().sense(2),
    Keys().report(2),
    Keys().clock,
    Keys().world_result,
    Keys().linkloss,
    Keys().recover(0),
    Keys().drive(2),
    Keys().odom(2),
    Keys().gas(2),
    Keys().wind(2),
    Keys().truth(2),
    Keys().gas_at(2),
    Keys().relay(2),
]
KEY_OF_TYPE = {
    "belief": ALL_KEYS[0],
    "meas": ALL_KEYS[1],
    "state": ALL_KEYS[2],
    "cmd": ALL_KEYS[3],
    "sense_req": ALL_KEYS[4],
    "sense": ALL_KEYS[4],
    "report": ALL_KEYS[5],
    "clock": ALL_KEYS[6],
    "result": ALL_KEYS[7],
    "linkloss": ALL_KEYS[8],
    "recover": ALL_KEYS[9],
    "drive": ALL_KEYS[10],
    "odom": ALL_KEYS[11],
    "gas": ALL_KEYS[12],
    "wind": ALL_KEYS[13],
    "truth": ALL_KEYS[14],
    "gas_req": ALL_KEYS[15],
    "gas_at": ALL_KEYS[15],
    "relay": ALL_KEYS[16],
}
WIRES = {codec: make_wire(codec) for codec in BELIEF_CODECS}
VALID = {(codec, name): WIRES[codec].encode(msg) for codec in BELIEF_CODECS for name, msg in messages().items()}

values = st.recursive(
    FUZZ_SCALARS,
    lambda inner: (
        st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=4) | st.integers(-5, 5), inner, max_size=4)
    ),
    max_leaves=12,
)


@FUZZ
@given(payload=st.binary(max_size=512), key=st.sampled_from(ALL_KEYS))
def test_fuzz_random_bytes(payload, key):
    check_decode(WIRES["logu16-zstd"], key, payload)


@FUZZ
@given(
    d=st.dictionaries(
        st.sampled_from(["v", "type", "sender", "seq", "stamp_ns", "t_sim", "n", "shape"]) | st.text(max_size=6),
        values,
        max_size=10,
    ),
    key=st.sampled_from(ALL_KEYS),
)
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
            payload[i] = data.draw(st.sampled_from([0x00, 0x7F, 0x80, 0xC0, 0xC1, 0xCB, 0xCF, 0xD3, 0xDF, 0xFF]))
        elif op == "truncate":
            del payload[i:]
        elif op == "extend":
            payload += data.draw(st.binary(min_size=1, max_size=16))
        elif op == "insert":
            payload[i:i] = data.draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del payload[i : i + data.draw(st.integers(1, 8))]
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
@given(
    data=st.data(),
    enc=st.sampled_from(BELIEF_CODECS) | st.text(max_size=12),
    lmin=finite_or_not,
    lmax=finite_or_not,
    shape=st.sampled_from([[6, 10], [10, 6], [60], [6, 10, 1], [2**31, 2**31], [0, 0]])
    | st.lists(st.integers(-(2**63), 2**64 - 1), max_size=3),
)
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
    count = st.integers(-3, 12) | st.sampled_from([2**20, 2**20 + 1, 2**40, 2**64 - 1, -(2**63)])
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
@given(
    name=st.sampled_from(sorted(FIELDS)),
    sender=st.integers(-5, 4100),
    rid=st.integers(0, 4100),
    prefix=st.sampled_from(["", "run1", "lab/run7"]),
)
def test_fuzz_senders_and_keys(name, sender, rid, prefix):
    """Any sender on any robot's key: decoded only when the sender may publish there."""
    keys = Keys(prefix)
    wire = make_wire(keys=keys)
    d = unpack(VALID[("logu16-zstd", name)])
    d["sender"] = sender
    if name in ("sense", "gas_at"):
        d["robot"] = rid
    if name == "recover":
        d["peer"] = rid
    kind = Keys().kind(KEY_OF_TYPE[name])
    key = {"clock": keys.clock, "result": keys.world_result, "linkloss": keys.linkloss}.get(kind) or getattr(
        keys, kind
    )(rid)
    msg = check_decode(wire, key, pack(d))
    if name in ("clock", "result"):
        allowed = sender == WORLD_SENDER
    elif name == "linkloss":
        allowed = sender == TOOL_SENDER
    elif name in ("sense", "gas_at"):
        allowed = sender == WORLD_SENDER and rid <= MAX_ROBOTS
    elif name == "recover":  # any robot may ask any other robot, never itself
        allowed = 0 <= sender <= MAX_ROBOTS and sender != rid <= MAX_ROBOTS
    elif name == "relay":  # a robot relays on its own key, and never its own share (origin 0 here)
        allowed = 0 != sender == rid <= MAX_ROBOTS
    else:
        allowed = sender == rid <= MAX_ROBOTS
    assert (msg is not None) == allowed


key_parts = st.sampled_from(
    [
        "gsl",
        "belief",
        "meas",
        "state",
        "robot",
        "cmd",
        "world",
        "sense",
        "clock",
        "result",
        "report",
        "alive",
        "ctl",
        "linkloss",
        "lab",
        "run7",
        "2",
        "*",
        "**",
        "",
    ]
) | st.text(max_size=4)
id_tokens = st.sampled_from(["2", "0", "02", "-2", "+2", "²", "٣", "2.0", " 2", "*", "", "9999999"]) | st.text(
    max_size=3
)
shaped_keys = st.tuples(
    st.sampled_from(
        [
            "gsl/belief/{}",
            "gsl/meas/{}",
            "gsl/state/{}",
            "gsl/robot/{}/cmd",
            "gsl/world/sense/{}",
            "gsl/report/{}",
            "gsl/alive/{}",
            "gsl/world/{}",
        ]
    ),
    id_tokens,
).map(lambda t: t[0].format(t[1]))


@FUZZ
@example(key="gsl/state/²", name="state", prefix="", prefixed=False)
@example(key="gsl/world/sense/٣", name="sense", prefix="lab/run7", prefixed=True)
@example(key="gsl/world/clock", name="clock", prefix="lab/run7", prefixed=False)
@given(
    key=st.lists(key_parts, max_size=6).map("/".join) | shaped_keys,
    name=st.sampled_from(sorted(FIELDS)),
    prefix=st.sampled_from(["", "lab/run7"]),
    prefixed=st.booleans(),
)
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
