"""Delta beliefs in the core (docs/protocol.md §4.1): a receiver rebuilds a delta from its copy of
the reference, one that lacks it drops the delta as lost and recovery serves the whole belief,
and with deltas on every robot of a team still fuses the same numbers."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from swarm import lockstep
from swarm.recovery import History
from swarm.wire import BeliefMessage, RecoverRequest, make_delta, roundtrip_log_belief
from tools.batch import build_mission, run_mission
from tools.mission import MissionConfig, apply_overrides, mission_wire

DELTA = {"robot.belief_delta": True}


def _config(**kw) -> MissionConfig:
    return apply_overrides(MissionConfig(map="wind_tunnel", seed=100, **kw), DELTA)


@pytest.fixture(scope="module")
def parts(wind_cache_dir):
    """Robot 0's method, the mission's wire, and robot 1's reference (iteration 0) and delta (1)."""
    config = _config()
    mission = build_mission(config, wind_cache_dir)
    wire = mission_wire(config, mission.grid)
    method = mission.robots[0].method
    n = mission.grid.n_candidates
    rng = np.random.default_rng(29)
    exact0 = -np.abs(rng.normal(0.0, 3.0, n))
    ref = roundtrip_log_belief(exact0)
    exact1 = exact0 + 0.2 * np.sin(np.arange(n) / 7.0)
    delta, rebuilt = make_delta(exact1, ref)
    whole = BeliefMessage(1, 1, 0.0, 0, np.zeros(3), exact0, acks=((0, 0),))
    later = BeliefMessage(1, 5, 9.0, 1, np.zeros(3), exact1, ref=0, delta=delta, acks=((0, 0),))
    return method, wire, whole, later, rebuilt


def _through(wire, msg):
    return wire.decode(wire.keys.belief(msg.sender), wire.encode(msg))


def test_a_delta_without_its_reference_is_lost_and_with_it_is_rebuilt(parts):
    method, wire, whole, later, rebuilt = parts
    method._init_delta()
    inbox, lost, bad = method.resolve([_through(wire, later)])
    assert inbox == [] and [m.seq for m in lost] == [5] and bad == [] and method.delta_misses == 1
    # the reference first (lower seq, as deliver orders them), then the delta: rebuilt bit for bit
    inbox, lost, bad = method.resolve([_through(wire, whole), _through(wire, later)])
    assert lost == [] and bad == [] and [m.iteration for m in inbox] == [0, 1]
    assert np.array_equal(inbox[1].log_belief, rebuilt) and inbox[1].delta is None
    assert method._acked == {1: 0}  # robot 1 said it holds robot 0's iteration 0


def test_a_recovered_belief_is_fused_but_never_a_reference(parts):
    method, wire, whole, later, _ = parts
    method._init_delta()
    inbox, lost, _ = method.resolve([], [_through(wire, whole)])
    assert [m.iteration for m in inbox] == [0] and method._refs == {}
    _, lost, _ = method.resolve([_through(wire, later)])
    assert len(lost) == 1  # the recovered copy did not become the reference


def test_recovery_serves_the_whole_belief_of_a_delta(parts):
    _, wire, _, later, _ = parts
    payload = wire.encode(later)
    history = History()
    lockstep.record_share(history, later, lockstep.whole_payload(wire, later, payload))
    served = lockstep.serve(history, wire, 1, RecoverRequest(0, 1, 10.0, 1, "belief", 1))
    assert served is not None and served != payload
    got = wire.decode(wire.keys.belief(1), served)
    assert got.ref == -1 and got.delta is None and got.seq == later.seq
    assert np.array_equal(got.log_belief, roundtrip_log_belief(later.log_belief))
    assert lockstep.whole_payload(wire, replace(later, ref=-1, delta=None), payload) is payload


def test_a_malformed_delta_is_counted_malformed_not_fatal(parts):
    method, wire, whole, later, _ = parts
    method._init_delta()
    broken = replace(later, delta=replace(later.delta, levels=later.delta.levels[:-1]))  # not this grid
    inbox, lost, bad = method.resolve([_through(wire, whole), broken])
    assert [m.iteration for m in inbox] == [0] and lost == [] and [m.seq for m in bad] == [5]


def _fused_by_iteration(mission) -> list[dict[int, np.ndarray]]:
    return [{h.iteration: h.fused_log_belief for h in r.history} for r in mission.robots]


def test_with_deltas_every_robot_fuses_the_same_beliefs_and_fewer_bytes_go(wind_cache_dir):
    """Loss-free: deltas are sent, every receiver rebuilds what the sender fused (so the team's
    fused beliefs of each iteration are equal on every robot), within the KL bound, for fewer bytes."""
    record, mission = run_mission(_config(), cache_dir=wind_cache_dir)
    whole, _ = run_mission(MissionConfig(map="wind_tunnel", seed=100), cache_dir=wind_cache_dir)
    methods = [r.method for r in mission.robots]
    assert sum(len(m.delta_log) for m in methods) > 0 and sum(m.delta_misses for m in methods) == 0
    assert max(kl for m in methods for _, _, kl in m.delta_log) <= 8e-7
    fused = _fused_by_iteration(mission)
    common = set.intersection(*(set(f) for f in fused))
    assert len(common) >= 3
    for k in common:
        assert all(np.array_equal(f[k], fused[0][k]) for f in fused[1:])
    assert record["success"] and record["bytes_sent"]["belief"] < whole["bytes_sent"]["belief"]
    assert record["messages_malformed"] == 0


def test_a_lost_reference_falls_back_to_the_whole_belief(wind_cache_dir):
    """At 30 % loss a receiver misses references: it drops those deltas as lost, recovery fetches
    the whole belief, and the mission goes on (nothing malformed)."""
    record, mission = run_mission(_config(link_loss=0.3), cache_dir=wind_cache_dir)
    methods = [r.method for r in mission.robots]
    misses = sum(m.delta_misses for m in methods)
    assert misses > 0 and sum(len(m.delta_log) for m in methods) > 0
    assert record["recovery"]["replies"] >= misses
    assert record["success"] and record["messages_malformed"] == 0


def test_the_recorder_rebuilds_deltas_from_what_it_heard(parts):
    """swarm-record draws a delta belief as its robots rebuild it, and skips one whose reference
    it never heard (the raw message is still in the file) instead of failing."""
    from types import SimpleNamespace

    from tools.record_node import Recorder

    _, wire, whole, later, rebuilt = parts
    rec = SimpleNamespace(references={})
    assert Recorder._rebuilt(rec, _through(wire, later)) is None
    assert Recorder._rebuilt(rec, _through(wire, whole)).iteration == 0
    got = Recorder._rebuilt(rec, _through(wire, later))
    assert np.array_equal(got.log_belief, rebuilt) and sorted(rec.references[1]) == [0, 1]


def test_a_delta_goes_only_against_a_share_every_live_peer_acknowledged(parts):
    """Robot 0 (team 0, 1, 2) sends its belief whole until both peers acknowledged one of its
    shares it still keeps; then a delta against the oldest acknowledgment, whose rebuilt copy —
    what the peers rebuild — it fuses itself."""
    method, _, whole, later, rebuilt = parts
    method._init_delta()
    mine = replace(later, sender=0, ref=-1, delta=None)
    as_decoded = roundtrip_log_belief(mine.log_belief)

    def sent(acked: dict[int, int]):
        method._acked = acked
        return method._as_delta(mine, as_decoded)

    assert sent({}) == (mine, as_decoded)  # nobody acknowledged anything
    method._own_refs[0] = roundtrip_log_belief(whole.log_belief)
    assert sent({1: 0})[0].delta is None  # robot 2 has not acknowledged
    for acked in ({1: 0, 2: 0}, {1: 3, 2: 0}):
        msg, fused = sent(acked)
        assert msg.ref == 0 and msg.delta is not None and np.array_equal(fused, rebuilt)
        assert np.array_equal(msg.log_belief, mine.log_belief)  # the exact belief, for recovery
    assert sent({1: 7, 2: 7})[0].delta is None  # an iteration it does not keep
    method._own_refs[1] = as_decoded
    assert sent({1: 1, 2: 1})[0].delta is None  # not a delta against itself
