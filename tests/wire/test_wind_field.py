"""The optional ``wind`` field of a sensor reading (docs/protocol.md §3, sense; §6): a ``sense``
reply and each reading of a clock carry the world's wind at every sample exactly; a reading of an
older sender, without the field, decodes with NaN wind; a malformed one is a ProtocolError."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from wire_helpers import assert_same, clock_with_readings, make_wire, messages, pack, unpack

from swarm.wire import WORLD_SENDER, ProtocolError, SenseReply


def with_wind(reply: SenseReply, seed: int = 0) -> SenseReply:
    k = reply.sample_t_s.size
    return replace(reply, wind_mps=np.random.default_rng(seed).normal(0.0, 0.7, (k, 2)))


def windy_clock():
    clock = clock_with_readings()
    return replace(clock, readings={r: with_wind(rd, r) for r, rd in clock.readings.items()})


def test_a_sense_reply_round_trips_its_wind_exactly():
    wire = make_wire()
    msg = with_wind(messages()["sense"])
    payload = wire.encode(msg)
    assert unpack(payload)["wind"] == msg.wind_mps.astype("<f8").tobytes()  # n × 2, row-major, LE
    back = wire.decode(wire.key_for(msg), payload)
    assert back.wind_mps.shape == (5, 2) and np.array_equal(back.wind_mps, msg.wind_mps)
    assert_same(msg, back)


def test_a_clock_round_trips_each_readings_wind_exactly():
    wire = make_wire()
    msg = windy_clock()
    back = wire.decode(wire.keys.clock, wire.encode(msg))
    assert sorted(back.readings) == [0, 2]
    for rid, reading in msg.readings.items():
        assert_same(reading, back.readings[rid])
    assert back.readings[0].wind_mps.shape == (0, 2)  # no samples: an empty wind


def test_an_older_senders_reading_decodes_with_nan_wind():
    """A reply and a clock encoded without the ``wind`` key (as a sender from before the field
    writes them) decode, every other field as sent, with an (n, 2) array of NaN."""
    wire = make_wire()
    msg = with_wind(messages()["sense"])
    d = unpack(wire.encode(msg))
    del d["wind"]
    back = wire.decode(wire.key_for(msg), pack(d))
    assert back.wind_mps.shape == (5, 2) and np.isnan(back.wind_mps).all()
    assert_same(replace(msg, wind_mps=None), back)
    c = unpack(wire.encode(windy_clock()))
    for fields in c["readings"].values():
        del fields["wind"]
    old = wire.decode(wire.keys.clock, pack(c))
    assert old.readings[2].wind_mps.shape == (5, 2) and np.isnan(old.readings[2].wind_mps).all()
    assert old.readings[0].wind_mps.shape == (0, 2)


def test_a_reading_without_wind_is_sent_without_the_field():
    """A reply built without wind carries NaN (n, 2); the wire leaves the field out (a bin is
    finite), and the receiver gets the same NaN back."""
    wire = make_wire()
    msg = messages()["sense"]
    assert msg.wind_mps.shape == (5, 2) and np.isnan(msg.wind_mps).all()
    payload = wire.encode(msg)
    assert "wind" not in unpack(payload)
    assert_same(msg, wire.decode(wire.key_for(msg), payload))
    empty = SenseReply(WORLD_SENDER, 1, 0.0, 0, 2, np.zeros(3), np.zeros(0), np.zeros((0, 2)), np.zeros(0))
    assert unpack(wire.encode(empty))["wind"] == b""
    partly = msg.wind_mps.copy()
    partly[1:] = 0.5
    with pytest.raises(ValueError, match="wind_mps"):
        wire.encode(replace(msg, wind_mps=partly))


@pytest.mark.parametrize(
    "wind, match",
    [
        (b"\0" * 72, "'wind' must be 80 bytes"),  # n = 5: 5 × 2 float64
        (b"\0" * 40, "'wind' must be 80 bytes"),  # n × 1
        (np.zeros((5, 3)).tobytes(), "'wind' must be 80 bytes"),
        ([0.0] * 10, "'wind' must be"),
        ("0" * 80, "'wind' must be"),
        (None, "'wind' must be"),
        (np.r_[np.zeros(9), np.nan].tobytes(), "'wind' holds a non-finite value"),
        (np.r_[np.zeros(9), np.inf].tobytes(), "'wind' holds a non-finite value"),
    ],
    ids=["short", "n-by-1", "n-by-3", "a-list", "a-string", "nil", "nan", "inf"],
)
def test_a_malformed_wind_is_a_protocol_error_naming_the_field(wind, match):
    wire = make_wire()
    msg = with_wind(messages()["sense"])
    d = unpack(wire.encode(msg))
    d["wind"] = wind
    with pytest.raises(ProtocolError, match=match):
        wire.decode(wire.key_for(msg), pack(d))
    c = unpack(wire.encode(windy_clock()))
    c["readings"]["2"]["wind"] = wind
    with pytest.raises(ProtocolError, match=r"readings\[2\]\.field " + match):
        wire.decode(wire.keys.clock, pack(c))
