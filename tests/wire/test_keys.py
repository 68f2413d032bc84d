"""Keys (swarm.wire.keys, docs/protocol.md §1): every key with and without a run prefix, the
robot id and kind of each, and the keys outside the protocol."""

from __future__ import annotations

import pytest
from wire_helpers import make_wire, messages

from swarm.wire import WORLD_SENDER, ClockMessage, Keys, ProtocolError


def test_keys_without_prefix():
    k = Keys()
    assert [k.belief(3), k.meas(3), k.state(3), k.cmd(3), k.sense(3), k.alive(3), k.report(3)] == [
        "gsl/belief/3",
        "gsl/meas/3",
        "gsl/state/3",
        "gsl/robot/3/cmd",
        "gsl/world/sense/3",
        "gsl/alive/3",
        "gsl/report/3",
    ]
    assert (k.clock, k.world_result, k.linkloss, k.everything) == (
        "gsl/world/clock",
        "gsl/world/result",
        "gsl/ctl/linkloss",
        "gsl/**",
    )
    assert k.belief("*") == "gsl/belief/*"


def test_keys_with_prefix():
    k = Keys("lab/run7")
    assert k.belief(3) == "lab/run7/gsl/belief/3" and k.cmd(0) == "lab/run7/gsl/robot/0/cmd"
    assert k.clock == "lab/run7/gsl/world/clock" and k.everything == "lab/run7/gsl/**"


@pytest.mark.parametrize("prefix", ["", "lab/run7", "r"])
def test_robot_id_and_kind_of_every_key(prefix):
    k = Keys(prefix)
    per_robot = {
        "belief": k.belief,
        "meas": k.meas,
        "state": k.state,
        "cmd": k.cmd,
        "sense": k.sense,
        "report": k.report,
    }
    for kind, make in per_robot.items():
        for rid in (0, 7, 4096, 999999):
            assert k.robot_id(make(rid)) == rid
            assert k.kind(make(rid)) == kind
    assert k.robot_id(k.alive(5)) == 5 and k.kind(k.alive(5)) == "alive"
    for key, kind in ((k.clock, "clock"), (k.world_result, "result"), (k.linkloss, "linkloss")):
        assert k.kind(key) == kind and k.robot_id(key) is None


@pytest.mark.parametrize("prefix", ["", "lab/run7"])
@pytest.mark.parametrize(
    "tail",
    [
        "gsl/belief/x",
        "gsl/belief/-1",
        "gsl/belief/+1",
        "gsl/belief/ 1",
        "gsl/belief/1.0",
        "gsl/belief/007",
        "gsl/belief/1234567",
        "gsl/belief/*",
        "gsl/belief/²",
        "gsl/belief/٣",
        "gsl/belief/3/extra",
        "gsl/belief",
        "gsl/robot/3",
        "gsl/robot/3/state",
        "gsl/world/sense",
        "gsl/world/clock/3",
        "gsl/other/3",
        "gsl",
        "",
        "gsl/world/clocks",
        "GSL/belief/3",
    ],
)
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
