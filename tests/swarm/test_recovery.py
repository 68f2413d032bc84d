"""Recovery of lost messages (swarm.recovery, docs/protocol.md §5.1): what a robot asks for and
when, what a peer serves, and the links a recovery exchange crosses."""

from __future__ import annotations

import numpy as np
import pytest
from test_robot import GRID, OCC, SENSOR, TABLE

from swarm import fusion, lockstep
from swarm.linkloss import parse_partitions
from swarm.methods import MEASUREMENT_AGGREGATION
from swarm.params import RobotParams
from swarm.recovery import History, RecoveryLinks, RecoveryRequest, recovery_rng
from swarm.robot import WAITING, Observation, Robot
from swarm.wire import BeliefMessage, LinkLossSpec, MeasurementsMessage, RecoverRequest, StateMessage, Wire

TEAM = (0, 1, 2)


def obs(t: float) -> Observation:
    """Parked at one spot, nothing sampled: only the clock moves."""
    return Observation(t, np.array([0.5, 1.0, 0.0]), np.zeros(0), np.zeros((0, 2)), np.zeros(0))


def belief(sender: int, iteration: int, t: float, n: int = 4) -> BeliefMessage:
    return BeliefMessage(sender, 10 + iteration, t, iteration, np.zeros(3), np.log(np.full(n, 1.0 / n)))


# ------------------------------------------------------------------------------- history
def test_a_peer_serves_only_what_it_published_before_the_requests_tick():
    h = History()
    h.record("belief", 2, 10.0, b"b2")
    h.record("belief", 3, 12.0, b"b3")
    assert h.lookup("belief", 2, before_s=10.0) is None  # published in the request's own tick
    assert h.lookup("belief", 2, before_s=10.2) == b"b2"
    assert h.lookup("belief", 2, before_s=20.0) == b"b2"  # exactly the iteration asked
    assert h.lookup("belief", 2, before_s=20.0, or_later=True) == b"b2"  # the iteration asked, when kept
    assert h.lookup("belief", 1, before_s=20.0) is None
    assert h.lookup("belief", 1, before_s=20.0, or_later=True) == b"b2"  # else the next one kept
    assert h.lookup("belief", 4, before_s=99.0, or_later=True) is None
    h.record("state", 1, 1.0, b"s")  # states are never served again
    assert len(h) == 2


def test_the_history_is_bounded_by_iterations():
    h = History(iterations=3)
    for i in range(10):
        h.record("meas", i, float(i), b"m%d" % i)
    assert len(h) == 3
    assert h.lookup("meas", 6, 99.0) is None and h.lookup("meas", 7, 99.0) == b"m7"


def test_serve_answers_an_iteration_without_a_batch_with_an_empty_batch():
    wire = Wire()
    h = History()
    h.record("belief", 1, 5.0, b"belief-1")
    h.record("meas", 2, 7.0, wire.encode(MeasurementsMessage(0, 3, 7.0, 2, np.ones((2, 2)), np.ones(2))))
    ask = lambda kind, i, t=9.0: lockstep.serve(h, wire, 0, RecoverRequest(1, 1, t, 0, kind, i))  # noqa: E731
    empty = wire.decode(wire.keys.meas(0), ask("meas", 1))
    assert empty.iteration == 1 and empty.values.size == 0  # it shared iteration 1 without readings
    assert wire.decode(wire.keys.meas(0), ask("meas", 2)).values.size == 2
    assert ask("meas", 3) is None  # not shared yet: nothing to answer, the asker tries again
    assert ask("meas", 2, t=7.0) is None  # published in the request's own tick
    assert ask("belief", 1) == b"belief-1"


# --------------------------------------------------------------------------------- links
def test_recovery_links_are_lossless_without_loss_and_seeded_with_it():
    clean = RecoveryLinks(LinkLossSpec(), 0, recovery_rng(3, 0))
    assert all(clean.exchange(1, t) == (True, True) for t in range(100))

    def draws(seed):
        links = RecoveryLinks(LinkLossSpec(default=0.3), 0, recovery_rng(seed, 0))
        return [links.exchange(p, 1.0) for p in (1, 2) * 200]

    a = draws(3)
    assert a == draws(3) and a != draws(4)
    asked = np.mean([x[0] for x in a])
    answered = np.mean([x[1] for x in a])
    assert 0.6 < asked < 0.8 and 0.4 < answered < 0.6  # 0.7 and 0.7²
    assert all(back <= reached for reached, back in a)  # no reply to a request that never arrived


def test_a_partition_cuts_recovery_both_ways_while_it_lasts():
    spec = LinkLossSpec(partitions=parse_partitions("1@30-90"))
    links = RecoveryLinks(spec, 0, recovery_rng(0, 0))
    assert links.exchange(1, 45.0) == (False, False)
    assert links.exchange(2, 45.0) == (True, True)
    assert links.exchange(1, 90.0) == (True, True)
    inside = RecoveryLinks(spec, 1, recovery_rng(0, 1))
    assert inside.exchange(0, 60.0) == (False, False)


# --------------------------------------------------------------------------------- robot
def waiting_robot(method: str = "belief-sharing", **params) -> Robot:
    """Robot 0 of three, which has shared iteration 0 and waits for its peers' beliefs."""
    robot = Robot(0, TEAM, RobotParams(**params), GRID, OCC, TABLE, SENSOR, np.random.default_rng(0), method=method)
    robot.step(obs(0.0), [])
    assert robot.phase == WAITING
    return robot


def asks(robot: Robot, t_end: float, lost_at: dict[float, list] | None = None) -> list[tuple[float, set]]:
    """Step the robot every 0.2 s up to ``t_end``: (time, {(peer, kind, iteration)}) of each step that asked."""
    out = []
    for k in range(1, int(round(t_end / 0.2)) + 1):
        t = round(0.2 * k, 1)
        reqs = robot.step(obs(t), [], lost=(lost_at or {}).get(t, [])).requests
        if reqs:
            out.append((t, {(r.peer, r.kind, r.iteration) for r in reqs}))
    return out


def test_a_dropped_belief_is_asked_for_at_once_then_with_doubling_back_off():
    robot = waiting_robot(recover_retry_s=0.5, recover_retry_max_s=2.0, recover_poll_s=100.0)
    dropped = belief(2, 0, 0.0, GRID.n_candidates)
    got = asks(robot, 12.0, {0.2: [dropped]})
    assert all(wants == {(2, "belief", 0)} for _, wants in got)  # robot 1's belief was not seen lost
    times = [t for t, _ in got]
    assert times[0] == 0.2  # the step that learns of the drop asks
    assert list(np.diff(times)[:3]) == pytest.approx([0.6, 1.0, 2.0])  # 0.5, 1, 2 s, on the 0.2 s ticks
    assert np.all(np.diff(times)[3:] == pytest.approx(2.0))  # the cap
    assert robot.recovery_requests == len(times)


def state(sender: int, seq: int, t: float, iteration: int, status: str = "searching") -> StateMessage:
    return StateMessage(sender, seq, t, iteration, np.zeros(3), np.zeros(2), status)


def test_a_waiting_robot_polls_only_for_a_belief_its_peer_says_it_published():
    """The safety net: a belief nobody saw lost is asked for every poll period once the peer's
    state says it exists (the peer moved past the iteration, or declared at it) — never from a
    peer still on its way, whose belief does not exist yet (issue 29)."""
    robot = waiting_robot(recover_poll_s=10.0)
    assert asks(robot, 31.0) == []  # no state: both peers may still be on their way
    robot = waiting_robot(recover_poll_s=10.0)
    robot.step(obs(0.2), [state(1, 20, 0.2, 1), state(2, 20, 0.2, 0)])  # 1 moved on, 2 still travels
    got = asks(robot, 31.0)
    assert [t for t, _ in got] == [10.0, 20.0, 30.0]  # waited recover_poll_s, then every period
    assert all(wants == {(1, "belief", 0)} for _, wants in got)
    # robot 2 declared at iteration 0, so it shared it; waited for since 0.2 s, it is asked at once
    out = robot.step(obs(31.2), [state(2, 21, 31.2, 0, "declared")])
    assert [(r.peer, r.iteration) for r in out.requests] == [(2, 0)]


def test_a_robot_asks_nothing_once_it_has_the_belief_or_with_recovery_off():
    robot = waiting_robot()
    dropped = [belief(p, 0, 0.0, GRID.n_candidates) for p in (1, 2)]
    assert {r.peer for r in robot.step(obs(0.2), [], lost=dropped).requests} == {1, 2}
    robot.step(obs(0.4), dropped[:1])  # robot 1's belief came back (a reply)
    later = asks(robot, 6.0)
    assert later and all(wants == {(2, "belief", 0)} for _, wants in later)
    off = waiting_robot(recovery=False)
    assert all(not off.step(obs(0.2 * k), [], lost=dropped).requests for k in range(1, 80))


def two_iterations() -> tuple[np.ndarray, np.ndarray, BeliefMessage, BeliefMessage, BeliefMessage]:
    """A flat and a peaked belief; robot 1's of iterations 0 (flat) and 1 (peaked), robot 2's of 0."""
    n = GRID.n_candidates
    flat = np.log(np.full(n, 1.0 / n))
    peaked = flat.copy()
    peaked[:5] -= 3.0
    return (
        flat,
        peaked,
        BeliefMessage(1, 11, 0.0, 0, np.zeros(3), flat),
        BeliefMessage(1, 12, 5.0, 1, np.zeros(3), peaked),
        BeliefMessage(2, 11, 0.0, 0, np.zeros(3), flat),
    )


def test_a_robot_fuses_its_peers_beliefs_of_its_own_iteration():
    """A peer that moved on shares a newer belief while this robot still waits for another; the
    robot fuses the peer's belief of the iteration it decides, as the rest of the team did."""
    robot = waiting_robot()
    old, new, b1_0, b1_1, b2_0 = two_iterations()
    robot.step(obs(0.2), [b1_0])
    robot.step(obs(5.2), [b1_1])
    robot.step(obs(5.4), [b2_0])
    first = robot.history[0]
    assert first.iteration == 0 and first.peers_used == (0, 1, 2)
    own = robot.method._own_share.log_belief  # its share of iteration 0: it has not shared since
    want, _ = fusion.fuse_with([own, old, old], robot.params.fusion, ())
    newer, _ = fusion.fuse_with([own, new, old], robot.params.fusion, ())
    assert not np.allclose(want, newer)
    assert np.allclose(first.fused_log_belief, want)


def test_measurement_aggregation_pools_a_recovered_batch_once():
    robot = waiting_robot(method=MEASUREMENT_AGGREGATION)
    peer = next(r for r in robot.team if r != robot.id)
    batch = MeasurementsMessage(peer, 5, 0.0, 0, np.full((3, 2), 0.5), np.array([1.0, 2.0, 3.0]))
    robot.step(obs(0.2), [batch])
    n = robot.method.estimator.n_samples
    assert n == 3
    robot.step(obs(0.4), [batch])  # the original arrived after all, and the copy too
    assert robot.method.estimator.n_samples == n


def test_recovery_times_are_checked():
    with pytest.raises(ValueError, match="recover"):
        RobotParams(recover_retry_s=0.0)
    with pytest.raises(ValueError, match="recover"):
        RobotParams(recover_retry_s=3.0, recover_retry_max_s=2.0)


def test_a_request_is_numbered_by_the_cores_count():
    msg = lockstep.request_message(2, 7, 12.5, RecoveryRequest(0, "belief", 3))
    assert (msg.sender, msg.seq, msg.t_sim, msg.peer, msg.kind, msg.iteration) == (2, 7, 12.5, 0, "belief", 3)


def test_with_recovery_a_robot_waits_for_the_belief_of_its_iteration_not_a_newer_one():
    """Robot 1's belief of iteration 0 was dropped and its belief of iteration 1 came: with
    recovery the robot asks for the one it lacks and decides on it; the paper's protocol takes
    the newer one at once."""
    flat, peaked, b1_0, b1_1, b2_0 = two_iterations()
    robot = waiting_robot()
    out = robot.step(obs(0.2), [b1_1, b2_0], lost=[b1_0])
    assert robot.phase == WAITING and [(r.peer, r.iteration) for r in out.requests] == [(1, 0)]
    robot.step(obs(0.4), [b1_0])  # the reply
    own = robot.method._own_share.log_belief
    want, _ = fusion.fuse_with([own, flat, flat], robot.params.fusion, ())
    assert robot.history and np.allclose(robot.history[0].fused_log_belief, want)
    paper = waiting_robot(recovery=False)
    paper.step(obs(0.2), [b1_1, b2_0], lost=[b1_0])
    newer, _ = fusion.fuse_with([paper.method._own_share.log_belief, peaked, flat], paper.params.fusion, ())
    assert paper.history and np.allclose(paper.history[0].fused_log_belief, newer)


def test_a_peer_that_declared_at_an_earlier_iteration_is_not_waited_for():
    n = GRID.n_candidates
    flat = np.log(np.full(n, 1.0 / n))
    robot = waiting_robot()
    robot.step(obs(0.2), [BeliefMessage(p, 11, 0.0, 0, np.zeros(3), flat) for p in (1, 2)])
    assert robot.iteration == 1 and robot.phase != WAITING
    robot.step(obs(61.0), [])  # the goal timeout: it shares where it is and waits at iteration 1
    assert robot.phase == WAITING
    declared = StateMessage(2, 30, 61.0, 0, np.zeros(3), np.zeros(2), "declared")
    robot.step(obs(61.2), [declared, BeliefMessage(1, 12, 61.0, 1, np.zeros(3), flat)])
    assert len(robot.history) == 2 and robot.share_timeouts == 0  # decided without robot 2's next belief
    assert not any(r.peer == 2 for r in robot.step(obs(75.0), []).requests)  # nor asked for it
