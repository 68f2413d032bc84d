"""Delta beliefs on the wire (docs/protocol.md §4.1): the round trip rebuilds the sender's own copy
bit for bit, every delta is within the KL bound of logkl-zstd, a belief without the optional fields
is today's, and malformed delta fields are protocol errors, never crashes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import zstandard
from hypothesis import given
from hypothesis import strategies as st
from wire_helpers import (
    DOCUMENTED_LOGKL_KL,
    FREE,
    FUZZ,
    FUZZ_SCALARS,
    N_CAND,
    check_decode,
    make_wire,
    pack,
    smooth_log_belief,
    unpack,
)

from swarm.wire import BeliefMessage, ProtocolError, apply_delta, make_delta, roundtrip_log_belief
from swarm.wire.codecs import _kl_nats
from swarm.wire.delta import DELTA_MAX_LEVEL, delta_steps

KEY = "gsl/belief/2"


def _pair(seed: int, drift: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(a reference as peers decode it, a later belief): the second is the first plus a smooth change."""
    rng = np.random.default_rng(seed)
    ref = roundtrip_log_belief(smooth_log_belief(rng, FREE.shape, 30.0, FREE))
    change = smooth_log_belief(rng, FREE.shape, 8.0 * drift, FREE) + 0.01 * rng.standard_normal(N_CAND)
    return ref, ref + change


def _delta_message(seed: int = 0) -> tuple[BeliefMessage, np.ndarray, np.ndarray]:
    ref, new = _pair(seed)
    made = make_delta(new, ref)
    assert made is not None
    delta, rebuilt = made
    msg = BeliefMessage(2, 11, 12.4, 3, np.array([1.25, 0.5, -2.75]), new, ref=1, delta=delta, acks=((0, 2), (1, 3)))
    return msg, ref, rebuilt


@pytest.mark.parametrize("seed", range(12))
def test_a_delta_round_trips_to_the_senders_own_copy_within_the_kl_bound(seed):
    msg, ref, rebuilt = _delta_message(seed)
    wire = make_wire("logkl-zstd")
    got = wire.decode(KEY, wire.encode(msg))
    assert got.ref == 1 and got.acks == ((0, 2), (1, 3)) and got.log_belief.shape == (0,)
    assert np.array_equal(apply_delta(ref, got.delta), rebuilt)  # every receiver's copy is the sender's
    kl = _kl_nats(msg.log_belief, rebuilt)
    assert kl <= DOCUMENTED_LOGKL_KL and msg.delta.kl == pytest.approx(kl)
    assert np.max(np.abs(rebuilt - msg.log_belief)) <= 0.5 + 1e-12  # no cell off by more than half a nat


def test_the_step_doubles_every_two_ln2_nats_below_the_references_peak_up_to_one_nat():
    ref = np.array([0.0, -1.0, -1.5, -2.9, -10.0, -200.0, -np.inf])
    steps = delta_steps(ref, 2.0**-10)
    assert steps.tolist() == [2.0**-10, 2.0**-10, 2.0**-9, 2.0**-8, 2.0**-3, 1.0]


def test_a_belief_whose_zero_cells_changed_is_not_a_delta():
    ref, new = _pair(3)
    vetoed = new.copy()
    vetoed[5] = -np.inf
    assert make_delta(vetoed, ref) is None
    revived = ref.copy()
    revived[5] = -np.inf
    assert make_delta(new, revived) is None


def test_a_delta_against_another_reference_is_refused_or_rebuilds_something_else():
    msg, ref, rebuilt = _delta_message(4)
    with pytest.raises(ValueError, match="cells"):
        apply_delta(ref[:-1], msg.delta)
    holed = ref.copy()
    holed[np.flatnonzero(msg.delta.levels)[0]] = -np.inf
    with pytest.raises(ValueError, match="probability zero"):
        apply_delta(holed, msg.delta)


def test_a_delta_belief_is_written_in_the_documented_key_order():
    from test_protocol_points import documented_order

    msg, _, _ = _delta_message(9)
    keys = list(unpack(make_wire("logkl-zstd").encode(msg)))
    order, _ = documented_order("belief")
    assert keys == [f for f in order if f in keys]  # enc, lmin and lmax are absent (§4.1)
    assert keys[-6:] == ["ref", "offset", "step0", "width", "data", "acks"]


def test_without_the_optional_fields_a_belief_is_written_as_before():
    """No ref, delta or acks: the map holds exactly today's keys (old receivers read it)."""
    msg, _, _ = _delta_message(5)
    whole = replace(msg, ref=-1, delta=None, acks=())
    wire = make_wire("logkl-zstd")
    d = unpack(wire.encode(whole))
    assert "ref" not in d and "acks" not in d and "offset" not in d
    assert d["enc"] == "logkl-zstd"
    plain = BeliefMessage(msg.sender, msg.seq, msg.t_sim, msg.iteration, msg.pose, msg.log_belief)
    assert wire.encode(whole) == wire.encode(plain)
    got = wire.decode(KEY, wire.encode(whole))
    assert got.ref == -1 and got.delta is None and got.acks == ()
    with_acks = unpack(wire.encode(replace(whole, acks=((0, 1),))))
    assert with_acks["acks"] == {"0": 1} and with_acks["enc"] == "logkl-zstd"


def _delta_fields(**override) -> dict:
    msg, _, _ = _delta_message(6)
    d = unpack(make_wire("logkl-zstd").encode(msg))
    for k, v in override.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


@pytest.mark.parametrize(
    "override, match",
    [
        ({"ref": -1}, "ref"),
        ({"ref": 3}, "later"),
        ({"ref": 9}, "later"),
        ({"ref": 1.0}, "ref"),
        ({"ref": True}, "ref"),
        ({"offset": None}, "offset"),
        ({"offset": float("nan")}, "offset"),
        ({"offset": "0"}, "offset"),
        ({"step0": 2.0}, "step0"),
        ({"step0": 0.0}, "step0"),
        ({"step0": None}, "step0"),
        ({"width": 3}, "width"),
        ({"width": None}, "width"),
        ({"data": "not bytes"}, "bytes"),
        ({"data": b""}, "zstd"),
        ({"data": zstandard.ZstdCompressor().compress(bytes(2 * FREE.size - 1))}, str(2 * FREE.size)),
        ({"width": 4, "data": zstandard.ZstdCompressor().compress(b"\xff" * 4 * FREE.size)}, "beyond"),
        ({"acks": [1, 2]}, "acks"),
        ({"acks": {"01": 2}}, "acks"),
        ({"acks": {"1": -2}}, "acks"),
        ({"acks": {"1": 2.0}}, "acks"),
    ],
)
def test_delta_fields_are_checked(override, match):
    with pytest.raises(ProtocolError, match=match):
        make_wire("logkl-zstd").decode(KEY, pack(_delta_fields(**override)))


def test_a_delta_with_levels_off_the_candidates_is_refused():
    z = np.zeros(FREE.size, dtype="<u2")
    z[np.flatnonzero(~FREE.reshape(-1))[0]] = 2  # level +1 on a non-candidate cell (row diffs: then -1)
    planes = np.ascontiguousarray(z.view(np.uint8).reshape(-1, 2).T).tobytes()
    data = zstandard.ZstdCompressor().compress(planes)
    with pytest.raises(ProtocolError, match="not candidates"):
        make_wire("logkl-zstd").decode(KEY, pack(_delta_fields(data=data)))


def test_levels_up_to_the_limit_round_trip():
    ref = roundtrip_log_belief(smooth_log_belief(np.random.default_rng(7), FREE.shape, 30.0, FREE))
    from swarm.wire import BeliefDelta

    levels = np.zeros(N_CAND, dtype=np.int64)
    levels[0], levels[-1] = DELTA_MAX_LEVEL - 1, -(DELTA_MAX_LEVEL - 1)
    delta = BeliefDelta(0.0, 2.0**-30, levels)
    msg = BeliefMessage(2, 11, 12.4, 3, np.zeros(3), ref, ref=2, delta=delta)
    wire = make_wire("logkl-zstd")
    got = wire.decode(KEY, wire.encode(msg))
    assert np.array_equal(got.delta.levels, levels)


DELTA_PAYLOAD = make_wire("logkl-zstd").encode(_delta_message(8)[0])
DELTA_KEYS = list(unpack(DELTA_PAYLOAD))
scalars = st.one_of(FUZZ_SCALARS, st.dictionaries(st.text(max_size=3), st.integers(-3, 5), max_size=3))


@FUZZ
@given(data=st.data())
def test_fuzz_delta_field_values(data):
    """A valid delta belief with some fields replaced or dropped: a message or a ProtocolError."""
    d = unpack(DELTA_PAYLOAD)
    body = [f for f in DELTA_KEYS if f not in ("v", "type", "sender")]
    for f in data.draw(st.lists(st.sampled_from(body), min_size=1, max_size=4, unique=True)):
        if data.draw(st.integers(0, 5)) == 0:
            del d[f]
        else:
            d[f] = data.draw(scalars)
    try:
        msg = make_wire("logkl-zstd").decode(KEY, pack(d))
    except ProtocolError:
        return
    assert isinstance(msg, BeliefMessage)
    assert (msg.ref >= 0) == (msg.delta is not None)
    if msg.delta is None:
        check_decode(make_wire("logkl-zstd"), KEY, pack(d))


@FUZZ
@given(data=st.data())
def test_fuzz_mutated_delta_encodings(data):
    payload = bytearray(DELTA_PAYLOAD)
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, max(len(payload) - 1, 0)))
        op = data.draw(st.sampled_from(["flip", "truncate", "insert"]))
        if op == "flip" and payload:
            payload[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "truncate":
            del payload[i:]
        elif op == "insert":
            payload[i:i] = data.draw(st.binary(min_size=1, max_size=8))
    try:
        make_wire("logkl-zstd").decode(KEY, bytes(payload))
    except ProtocolError:
        pass
