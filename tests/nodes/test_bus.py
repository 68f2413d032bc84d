"""The in-process bus (tools/bus.py): Zenoh's shape in memory, and the world's and robots' node
machines on it delivering in the order the lockstep rules say (docs/protocol.md §5)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.wire import BeliefMessage, Keys, SharedDecodes, Wire
from tools.batch import build_mission, run_mission
from tools.bus import Bus
from tools.mission import MissionConfig

LOG_B = np.log(np.full(6, 1 / 6))
FREE = np.array([[True, True, True], [True, True, True]])


def test_put_reaches_the_matching_subscribers_in_publication_order():
    bus, got = Bus(), []
    bus.subscribe("gsl/belief/*", lambda k, p: got.append(("belief*", k, p)))
    bus.subscribe("gsl/belief/1", lambda k, p: got.append(("belief1", k, p)))
    bus.subscribe("gsl/**", lambda k, p: got.append(("all", k, p)))
    bus.put("gsl/belief/1", b"a")
    bus.put("gsl/state/2", b"b")
    bus.put("gsl/belief/2", b"c")
    bus.subscribe("gsl/state/*", lambda k, p: got.append(("state*", k, p)))  # a late subscriber
    bus.put("gsl/state/2", b"d")
    assert got == [
        ("belief*", "gsl/belief/1", b"a"),
        ("belief1", "gsl/belief/1", b"a"),
        ("all", "gsl/belief/1", b"a"),
        ("all", "gsl/state/2", b"b"),
        ("belief*", "gsl/belief/2", b"c"),
        ("all", "gsl/belief/2", b"c"),
        ("all", "gsl/state/2", b"d"),
        ("state*", "gsl/state/2", b"d"),
    ]


def test_a_get_is_answered_when_its_queryables_owner_replies_and_none_without_one():
    bus, asked, answers = Bus(), [], []
    bus.declare_queryable("gsl/recover/*", lambda k, p, answer: asked.append((k, p, answer)))
    bus.get("gsl/recover/2", b"req", answers.append)
    assert answers == [] and [(k, p) for k, p, _ in asked] == [("gsl/recover/2", b"req")]
    asked[0][2](b"reply")  # the owner's machine answers later, from its own turn
    bus.get("gsl/world/sense/0", b"q", answers.append)  # nobody serves it
    assert answers == [b"reply", None]


def test_liveliness_tokens_with_history():
    bus, seen = Bus(), []
    bus.declare_token("gsl/alive/0")
    bus.subscribe_liveliness("gsl/alive/*", lambda k, present: seen.append((k, present)))
    bus.declare_token("gsl/alive/1")
    bus.declare_token("gsl/alive/1")  # already there: nothing new
    bus.declare_token("gsl/alive/0", False)
    assert seen == [("gsl/alive/0", True), ("gsl/alive/1", True), ("gsl/alive/0", False)]


def test_shared_decodes_decode_one_payload_once_for_every_receiver():
    wire = Wire(FREE, 1.0, keys=Keys())
    shared = SharedDecodes(wire)
    payload = wire.encode(BeliefMessage(1, 3, 0.0, 0, np.zeros(3), LOG_B))
    key = wire.keys.belief(1)
    a, b = shared.decode(key, payload), shared.decode(key, payload)
    assert a is b and shared.last_stamp_ns == wire.last_stamp_ns
    assert shared.decode(key, bytes(bytearray(payload))) is not a  # other bytes (equal or not): decoded anew


def _recording(mission):
    """Wrap every robot's step: what it was handed (sender, seq) and what it published, per step."""
    log = {r.id: [] for r in mission.robots}
    for robot in mission.robots:
        step = robot.step

        def recorded(obs, inbox, alive=None, lost=(), _step=step, _id=robot.id):
            out = _step(obs, inbox, alive=alive, lost=lost)
            log[_id].append(([(m.sender, m.seq) for m in inbox], [(m.sender, m.seq) for m in out.outbox]))
            return out

        robot.step = recorded
    return log


@pytest.mark.parametrize("method", ["belief-sharing", "measurement-aggregation"])
def test_the_bus_delivers_in_tick_k_the_peers_messages_of_tick_k_minus_1_in_sender_seq_order(wind_cache_dir, method):
    config = MissionConfig(map="wind_tunnel", robots=3, method=method, seed=0, max_time_s=30.0)
    mission = build_mission(config, wind_cache_dir)
    log = _recording(mission)
    record, mission = run_mission(config, wind_cache_dir, mission=mission)
    steps = len(mission.trajectories[0]) - 1
    assert record["messages_dropped"] == 0 and steps == 150
    assert all(len(log[r]) == steps for r in log)  # every robot steps every tick once
    delivered = 0
    for r in log:
        for k, (inbox, _) in enumerate(log[r]):
            expected = sorted(m for p in log if p != r for m in (log[p][k - 1][1] if k else []))
            assert inbox == expected, (r, k)
            delivered += len(inbox)
    assert delivered > 100


def test_under_loss_each_robot_gets_its_peers_previous_tick_less_the_drops_then_its_recovered_replies(
    wind_cache_dir,
):
    config = MissionConfig(map="wind_tunnel", robots=3, seed=0, max_time_s=40.0, link_loss=0.3)
    mission = build_mission(config, wind_cache_dir)
    log = _recording(mission)
    record, mission = run_mission(config, wind_cache_dir, mission=mission)
    assert record["messages_dropped"] > 0 and record["recovery"]["replies"] > 0
    for r in log:
        for k, (inbox, _) in enumerate(log[r]):
            sent = sorted(m for p in log if p != r for m in (log[p][k - 1][1] if k else []))
            fresh = [m for m in inbox if m in sent]
            assert fresh == sorted(fresh)  # the tick's own messages first, in (sender, seq) order
            recovered = inbox[len(fresh) :]
            assert all(m not in sent for m in recovered), (r, k)  # then the replies, older shares
