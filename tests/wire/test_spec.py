"""Message specs (swarm.wire.spec, swarm.wire.registry): a new message type is one spec — defined
here, it round trips through Wire.encode / decode / key_for with its sender rule checked — and
the protocol's own types are exactly the table of docs/protocol.md §1 and §6."""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np
import pytest
from wire_helpers import FREE, STAMP_NS, make_wire, messages, pack, unpack

import swarm.wire.wire
from swarm.wire import (
    DEFAULT_REGISTRY,
    KEY_ROBOT,
    TOOL_SENDER,
    WORLD,
    WORLD_SENDER,
    Field,
    KeyPattern,
    Keys,
    MessageSpec,
    ProtocolError,
    Registry,
    StateMessage,
    Wire,
)
from swarm.wire.spec import choice, count, f64_array, integer, vector


# ------------------------------------------------------------------- a new message type
@dataclass(frozen=True, eq=False)
class PingMessage:
    """A robot's ping: a tick, a mood, a pose and some samples (an example type, not the protocol's)."""

    sender: int
    seq: int
    t_sim: float
    tick: int
    mood: str
    pose: np.ndarray
    samples: np.ndarray


PING = MessageSpec(
    "ping",
    PingMessage,
    KeyPattern("ping", "ping/<id>"),
    KEY_ROBOT,
    (
        integer("tick"),
        choice("mood", ("calm", "busy"), "mood"),
        vector("pose", 3),
        count("n", lambda m: m.samples.size, hi=64),
        f64_array("samples", "samples", lambda got: (got["n"],)),
    ),
    check_order=("n", "tick", "mood", "pose", "samples"),
)


@dataclass(frozen=True, eq=False)
class BeaconMessage:
    """The world's beacon on a shared key."""

    sender: int
    seq: int
    t_sim: float
    strength: int


BEACON = MessageSpec(
    "beacon", BeaconMessage, KeyPattern("beacon", "world/beacon"), WORLD, (integer("strength", hi=10),), key_robot=None
)


def ping_wire(prefix: str = "") -> Wire:
    registry = DEFAULT_REGISTRY.with_specs(PING, BEACON)  # the protocol's types and two more
    return Wire(FREE, 0.2, keys=Keys(prefix), clock=lambda: STAMP_NS, registry=registry)


def ping(sender: int = 3, **change) -> PingMessage:
    fields = {"tick": 7, "mood": "busy", "pose": np.array([1.0, 2.0, 0.5]), "samples": np.linspace(0, 1, 5), **change}
    return PingMessage(sender, 41, 12.5, **fields)


@pytest.mark.parametrize("prefix", ["", "lab/run7"])
def test_a_new_message_type_round_trips_through_the_wire(prefix):
    wire = ping_wire(prefix)
    msg = ping()
    key = wire.key_for(msg)
    assert key == (f"{prefix}/" if prefix else "") + "gsl/ping/3"
    payload = wire.encode(msg)
    d = unpack(payload)
    assert list(d) == ["v", "type", "sender", "seq", "stamp_ns", "t_sim", "tick", "mood", "pose", "n", "samples"]
    assert d["type"] == "ping" and d["n"] == 5
    back = wire.decode(key, payload)
    assert isinstance(back, PingMessage)
    assert (back.sender, back.seq, back.t_sim, back.tick, back.mood) == (3, 41, 12.5, 7, "busy")
    assert np.array_equal(back.pose, msg.pose) and np.array_equal(back.samples, msg.samples)
    assert wire.last_stamp_ns == STAMP_NS
    # the protocol's own types still work on the same Wire
    state = messages()["state"]
    assert isinstance(wire.decode(wire.key_for(state), wire.encode(state)), StateMessage)


def test_a_new_message_types_sender_rule_is_checked():
    wire = ping_wire()
    payload = wire.encode(ping(sender=3))
    with pytest.raises(ProtocolError, match="may not publish"):
        wire.decode("gsl/ping/4", payload)  # robot 3 on robot 4's key
    d = unpack(payload)
    for forged in (WORLD_SENDER, TOOL_SENDER):
        d["sender"] = forged
        with pytest.raises(ProtocolError, match="may not publish"):
            wire.decode("gsl/ping/3", pack(d))
    beacon = BeaconMessage(WORLD_SENDER, 1, 3.0, 9)
    assert wire.key_for(beacon) == "gsl/world/beacon"
    assert wire.decode("gsl/world/beacon", wire.encode(beacon)).strength == 9
    for forged in (0, 3, TOOL_SENDER):
        with pytest.raises(ProtocolError, match="may not publish"):
            wire.decode("gsl/world/beacon", wire.encode(BeaconMessage(forged, 1, 3.0, 9)))


def test_a_new_message_types_fields_and_key_are_checked():
    wire = ping_wire()
    good = unpack(wire.encode(ping()))
    for change, match in (
        ({"tick": -1}, "tick"),
        ({"mood": "grumpy"}, "mood"),
        ({"pose": [0.0, 0.0]}, "pose"),
        ({"n": 65}, "'n'"),
        ({"samples": b"\0" * 8}, "samples"),
        ({"n": "5"}, "'n'"),
    ):
        with pytest.raises(ProtocolError, match=match):
            wire.decode("gsl/ping/3", pack({**good, **change}))
    with pytest.raises(ProtocolError, match="does not belong"):
        wire.decode("gsl/belief/3", pack(good))  # a ping is not a belief
    with pytest.raises(ProtocolError, match="does not belong"):
        wire.decode("gsl/ping/3", make_wire().encode(messages()["state"]))
    with pytest.raises(ProtocolError, match="not a key"):
        make_wire().decode("gsl/ping/3", pack(good))  # a Wire without the spec: not a protocol key
    with pytest.raises(KeyError):
        make_wire().encode(ping())


def test_a_spec_must_describe_its_type_completely_and_consistently():
    fields = PING.fields
    with pytest.raises(ValueError, match="share a name"):
        MessageSpec("p", PingMessage, PING.key, KEY_ROBOT, (*fields, integer("tick")))
    with pytest.raises(ValueError, match="check_order"):
        MessageSpec("p", PingMessage, PING.key, KEY_ROBOT, fields, check_order=("tick", "mood"))
    with pytest.raises(ValueError, match="fill"):
        MessageSpec("p", PingMessage, PING.key, KEY_ROBOT, fields[:-1], check_order=("n", "tick", "mood", "pose"))
    with pytest.raises(ValueError, match="key_robot"):
        MessageSpec("p", PingMessage, PING.key, KEY_ROBOT, fields, check_order=PING.check_order, key_robot=None)
    with pytest.raises(ValueError, match="share a type tag"):
        DEFAULT_REGISTRY.with_specs(PING, PING)
    with pytest.raises(ValueError, match="clashes"):
        DEFAULT_REGISTRY.with_specs(
            MessageSpec(
                "p", PingMessage, KeyPattern("belief", "pong/<id>"), KEY_ROBOT, fields, check_order=PING.check_order
            )
        )
    assert isinstance(Registry([PING]).by_type("ping"), MessageSpec) and Registry([PING]).by_type("belief") is None
    assert Field("x", None, lambda m, w: {}, lambda d, c: None).attr is None


# --------------------------------------------------------------------- the protocol's types
def test_the_protocols_specs_are_the_documented_table():
    """docs/protocol.md §1 (keys) and §6 (who may send what)."""
    table = {s.tag: (s.key.path, s.sender.fixed, s.key_robot) for s in DEFAULT_REGISTRY}
    robot = None
    assert table == {
        "belief": ("belief/<id>", robot, "sender"),
        "meas": ("meas/<id>", robot, "sender"),
        "state": ("state/<id>", robot, "sender"),
        "cmd": ("robot/<id>/cmd", robot, "sender"),
        "report": ("report/<id>", robot, "sender"),
        "sense_req": ("world/sense/<id>", robot, "sender"),
        "sense": ("world/sense/<id>", WORLD_SENDER, "robot_id"),
        "clock": ("world/clock", WORLD_SENDER, None),
        "result": ("world/result", WORLD_SENDER, None),
        "linkloss": ("ctl/linkloss", TOOL_SENDER, None),
        "recover": ("recover/<id>", robot, "peer"),  # sent by any robot but the key's (PEER)
        "relay": ("relay/<id>", robot, "sender"),
        "drive": ("driver/<id>/drive", robot, "sender"),
        "odom": ("driver/<id>/odom", robot, "sender"),
        "gas": ("driver/<id>/gas", robot, "sender"),
        "wind": ("driver/<id>/wind", robot, "sender"),
        "truth": ("driver/<id>/truth", robot, "sender"),
        "gas_req": ("world/gas/<id>", robot, "sender"),
        "gas_at": ("world/gas/<id>", WORLD_SENDER, "robot_id"),
    }
    assert DEFAULT_REGISTRY.by_type("recover").sender.peers
    wire = make_wire()
    for name, msg in messages().items():
        spec = DEFAULT_REGISTRY.by_class(type(msg))
        assert spec.tag == unpack(wire.encode(msg))["type"] == name
        assert wire.keys.kind(wire.key_for(msg)) == spec.key.kind


def test_the_wire_dispatches_on_specs_alone():
    """Wire names no message type: encode, decode, key_for and the sender rule follow the specs."""
    source = inspect.getsource(swarm.wire.wire)
    for spec in DEFAULT_REGISTRY:
        assert spec.cls.__name__ not in source
        assert f'"{spec.tag}"' not in source
